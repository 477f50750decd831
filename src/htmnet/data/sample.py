"""The common sample every htmnet dataset returns, and the checks it must pass.

One sample is a dict of tensors (a batch stacks them along a new first axis):

=============  ==============  ========  ==============================================
key            shape           dtype     meaning
=============  ==============  ========  ==============================================
``rgb``        (3, H, W)       float32   colour image in [0, 1] (RGB / 255, no normalisation)
``depth``      (1, H, W)       float32   raw sensor depth in metres, 0 = no reading
``depth_gt``   (1, H, W)       float32   ground-truth depth in metres, 0 = invalid
``mask``       (1, H, W)       bool      transparent / reflective object pixels (metrics)
``loss_mask``  (1, H, W)       bool      pixels trained with full weight (object AND valid
                                         ground truth; TransCG isolated scenes: valid gt)
``intrinsics`` (3, 3)          float32   pinhole camera matrix rescaled to (H, W)
``name``       str                       identifier of the frame (file stem, scene/view...)
=============  ==============  ========  ==============================================

Depth outside ``[depth_min, depth_max]``, NaN and Inf become 0 in both depth maps.
"""
from __future__ import annotations

SAMPLE_KEYS = ("rgb", "depth", "depth_gt", "mask", "loss_mask", "intrinsics", "name")
