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

import numpy as np
import torch

from htmnet.data.preprocess import map_tensor

SAMPLE_KEYS = ("rgb", "depth", "depth_gt", "mask", "loss_mask", "intrinsics", "name")


def build_sample(
    rgb: torch.Tensor,
    depth: np.ndarray,
    depth_gt: np.ndarray,
    mask: np.ndarray,
    loss_mask: np.ndarray,
    intrinsics: np.ndarray,
    name: str,
) -> dict:
    """The sample dict, keys in :data:`SAMPLE_KEYS` order, from the maps at the working size.

    Args:
        rgb: ``(3, H, W)`` float32 tensor in [0, 1] (:func:`htmnet.data.preprocess.rgb_tensor`).
        depth, depth_gt: ``(H, W)`` metres, 0 = no reading / invalid.
        mask, loss_mask: ``(H, W)`` bool.
        intrinsics: ``(3, 3)`` camera matrix for ``(H, W)`` (stored as float32).
        name: identifier of the frame.
    """
    return {
        "rgb": rgb,
        "depth": map_tensor(depth.astype(np.float32, copy=False)),
        "depth_gt": map_tensor(depth_gt.astype(np.float32, copy=False)),
        "mask": map_tensor(mask),
        "loss_mask": map_tensor(loss_mask),
        "intrinsics": torch.from_numpy(np.array(intrinsics, dtype=np.float32)),
        "name": name,
    }
