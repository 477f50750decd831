# Baseline: raw depth with holes and the object mask filled by OpenCV inpainting.
_target_: htmnet.models.InpaintBaseline
method: telea      # telea | navier_stokes
radius: 5          # inpainting neighbourhood, pixels
