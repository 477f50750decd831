# A live Intel RealSense camera (D400 series, L515) through pyrealsense2: pip install -e ".[camera]".
# Depth is aligned to the colour image and scaled by the camera's own depth units; see the
# README ("A RealSense camera in the loop") and htmnet.infer.realsense.RealSenseCamera.
serial: null        # the camera's serial number (rs-enumerate-devices lists it); null = the first one connected
color_size: null    # [H, W] of the colour stream, e.g. [480, 640] or [720, 1280]; null = the camera's default
depth_size: null    # [H, W] of the depth stream, e.g. [480, 848] (D435) or [768, 1024] (L515); null = default
fps: 30             # frames per second of both streams
timeout_s: 5.0      # no frame for this long ends the run (camera unplugged)
