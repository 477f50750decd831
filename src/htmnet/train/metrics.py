"""The six depth-completion metrics of the paper (Sec. "Experimental", paragraph "Metrics").

The paper evaluates RMSE, REL, MAE and the threshold accuracy delta_t, the percentage of pixels
with ``max(d / d*, d* / d) < t`` for ``t`` in {1.05, 1.10, 1.25}, where ``d`` is the predicted
and ``d*`` the ground-truth depth. For one image ``b`` and its set ``M_b`` of evaluated pixels::

    RMSE_b    = sqrt(mean over M_b of (d - d*)^2)          metres
    MAE_b     = mean over M_b of |d - d*|                   metres
    REL_b     = mean over M_b of |d - d*| / d*
    delta_t,b = 100 * fraction of M_b with max(d / d*, d* / d) < t

The dataset figure is the mean over images of the per-image figures, as in every code base of
the lineage. The pooled per-pixel figures (every evaluated pixel of every image weighted alike)
are reported as well, under keys prefixed ``pooled_``.

Which pixels form ``M_b`` is a named protocol:

``tdcnet`` (TDCNet / TODE code, which HTMNet builds on)
    Prediction, ground truth and mask are first resized to 256 x 144 (width x height) with
    ``torch.nn.functional.interpolate(mode="nearest")``: output pixel ``(i, j)`` copies input
    pixel ``(floor(i * H_in / 144), floor(j * W_in / 256))``. This is the convention of OpenCV's
    ``cv2.INTER_NEAREST`` (not ``INTER_NEAREST_EXACT`` / torch ``"nearest-exact"``, which sample
    at pixel centres). Then ``M_b = mask & valid``; the per-image pixel counts carry +1e-8.
``transcg`` (official TransCG code, used for DFNet's numbers)
    At the resolution given, ``M_b = mask & valid``; the pixel counts carry nothing.

In both, ``d / d*`` and ``|d - d*| / d*`` divide by ``d* + 1e-8`` (``epsilon`` of both codes'
``Metrics``), and ``d* / d`` by ``d``.

Valid ground truth, in both: ``d*`` finite, ``d* >= 0.01`` m and inside
``[depth_min, depth_max]``. The 0.01 m floor is the official "zero mask" of TransCG's, TODE's and
TDCNet's ``utils/data_preparation.py`` (``np.where(depth_gt < 0.01, invalid, valid)``, in metres
with their ``depth_norm: 1.0``); TDCNet's ``MetricsRecorder.evaluate_batch`` also ands
``gt > 0`` after the resize. A hole in the ground truth (0) is therefore never evaluated, whatever
``depth_min`` is: with ``depth_min = 0`` (the ClearGrasp and STD configs) it would otherwise give
an infinite REL and pull the deltas down.

Images whose ``M_b`` is empty are skipped (not counted with a neutral value, as the official
TransCG code ends up doing) and counted under ``skipped``. A non-positive prediction never passes
a threshold: its ratio is undefined, and the plain formula would pass a negative one.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torchmetrics import Metric

from htmnet.core.errors import UserInputError

PROTOCOLS = ("tdcnet", "transcg")
THRESHOLDS = (1.05, 1.10, 1.25)
TDCNET_SIZE = (144, 256)
"""Evaluation size ``(H, W)`` of the ``tdcnet`` protocol (256 x 144, width x height)."""
EPS = 1e-8
GT_MIN_VALID = 0.01
"""Ground truth below this (metres) is a hole, whatever ``depth_min`` is (the official zero mask)."""

_DELTA_KEYS = tuple(f"delta_{t:.2f}" for t in THRESHOLDS)


class NoEvaluatedPixelsError(UserInputError):
    """No image of the metric's batches had an evaluated pixel (a validation epoch skips its figures then)."""


class DepthMetrics(Metric):
    """RMSE, REL, MAE and delta_{1.05, 1.10, 1.25} of predicted depth on the object mask.

    Every state is a sum (per-image figures, pixel sums, counts) reduced with ``"sum"``, so
    metrics updated on different processes or on parts of a dataset add up exactly.

    Args:
        protocol: ``"tdcnet"`` (resize to 256 x 144 with nearest, then evaluate) or
            ``"transcg"`` (evaluate at the resolution given); see the module docstring.
        depth_min, depth_max: ground truth inside ``[depth_min, depth_max]`` (metres) is valid;
            ground truth below :data:`GT_MIN_VALID` never is.

    :meth:`compute` returns 0-dim tensors: ``rmse``, ``rel``, ``mae``, ``delta_1.05``,
    ``delta_1.10``, ``delta_1.25`` (means over images; deltas in percent), the same figures
    pooled over pixels under ``pooled_rmse`` etc., ``num_images`` (images evaluated, the
    denominator of the means), ``skipped`` (images with an empty ``M_b``) and ``num_pixels``
    (pixels evaluated over all images).
    """

    is_differentiable = False
    higher_is_better = None
    full_state_update = False

    def __init__(
        self,
        protocol: str = "tdcnet",
        depth_min: float = 0.3,
        depth_max: float = 1.5,
        **kwargs,
    ) -> None:
        super().__init__(**kwargs)
        if protocol not in PROTOCOLS:
            raise UserInputError(
                f"DepthMetrics: unknown protocol {protocol!r}; use one of {', '.join(PROTOCOLS)}"
            )
        if not 0.0 <= depth_min < depth_max:
            raise UserInputError(
                f"DepthMetrics: need 0 <= depth_min < depth_max, got depth_min={depth_min}, "
                f"depth_max={depth_max}"
            )
        self.protocol = protocol
        self.depth_min = float(depth_min)
        self.depth_max = float(depth_max)
        self.gt_min = max(self.depth_min, GT_MIN_VALID)
        self.count_eps = EPS if protocol == "tdcnet" else 0.0

        def add_sum(name: str, shape: tuple[int, ...], dtype: torch.dtype) -> None:
            self.add_state(name, default=torch.zeros(shape, dtype=dtype), dist_reduce_fx="sum")

        add_sum("image_rmse_sum", (), torch.float64)
        add_sum("image_rel_sum", (), torch.float64)
        add_sum("image_mae_sum", (), torch.float64)
        add_sum("image_delta_sum", (len(THRESHOLDS),), torch.float64)
        add_sum("num_images", (), torch.int64)
        add_sum("skipped", (), torch.int64)
        add_sum("pixel_squared_error_sum", (), torch.float64)
        add_sum("pixel_abs_error_sum", (), torch.float64)
        add_sum("pixel_rel_error_sum", (), torch.float64)
        add_sum("pixel_delta_count", (len(THRESHOLDS),), torch.int64)
        add_sum("num_pixels", (), torch.int64)
        add_sum("non_finite_images", (), torch.int64)

    def update(self, pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor) -> None:
        """Add a batch: ``pred`` and ``gt`` depth (metres) and the bool object ``mask``, each
        ``(B, 1, H, W)`` or ``(B, H, W)``.

        Any dtype is evaluated in fp64. A non-finite prediction is counted, not checked here (that
        would wait for the device at every batch): :meth:`compute` refuses to report figures then."""
        pred, gt, mask = _check_batch(pred, gt, mask)
        pred, gt = pred.double(), gt.double()
        self.non_finite_images += (~torch.isfinite(pred)).flatten(1).any(dim=1).sum()
        if self.protocol == "tdcnet":
            resized = F.interpolate(
                torch.stack((pred, gt, mask.double()), dim=1), size=TDCNET_SIZE, mode="nearest"
            )
            pred, gt, mask = resized[:, 0], resized[:, 1], resized[:, 2] > 0.5

        evaluated = mask & torch.isfinite(gt) & (gt >= self.gt_min) & (gt <= self.depth_max)
        # Outside M_b both maps become 1: the errors there are 0, and holes, NaN and zeros
        # never reach a division.
        gt = torch.where(evaluated, gt, 1.0)
        pred = torch.where(evaluated, pred, 1.0)

        abs_error = (pred - gt).abs()
        squared_error = abs_error.square()
        rel_error = abs_error / (gt + EPS)
        ratio = torch.maximum(pred / (gt + EPS), gt / pred)
        thresholds = torch.tensor(THRESHOLDS, dtype=ratio.dtype, device=ratio.device)
        passed = (ratio.unsqueeze(-1) < thresholds) & (evaluated & (pred > 0)).unsqueeze(-1)

        count = evaluated.sum(dim=(1, 2))
        has_pixels = count > 0
        squared_sum = squared_error.sum(dim=(1, 2))
        abs_sum = abs_error.sum(dim=(1, 2))
        rel_sum = rel_error.sum(dim=(1, 2))
        delta_count = passed.sum(dim=(1, 2))

        # An empty image gives 0 / 1 = 0 here, and torch.where keeps it out of the sums below.
        denominator = count.clamp(min=1).double() + self.count_eps
        image_rmse = (squared_sum / denominator).sqrt()
        image_rel = rel_sum / denominator
        image_mae = abs_sum / denominator
        image_delta = 100.0 * delta_count.double() / denominator.unsqueeze(-1)
        self.image_rmse_sum += torch.where(has_pixels, image_rmse, 0.0).sum()
        self.image_rel_sum += torch.where(has_pixels, image_rel, 0.0).sum()
        self.image_mae_sum += torch.where(has_pixels, image_mae, 0.0).sum()
        self.image_delta_sum += torch.where(has_pixels.unsqueeze(-1), image_delta, 0.0).sum(dim=0)
        self.num_images += has_pixels.sum()
        self.skipped += (~has_pixels).sum()

        self.pixel_squared_error_sum += squared_sum.sum()
        self.pixel_abs_error_sum += abs_sum.sum()
        self.pixel_rel_error_sum += rel_sum.sum()
        self.pixel_delta_count += delta_count.sum(dim=0)
        self.num_pixels += count.sum()

    def compute(self) -> dict[str, torch.Tensor]:
        """The per-image means, the pooled figures and the counts (see the class docstring)."""
        if self.non_finite_images > 0:
            raise UserInputError(
                f"DepthMetrics: the prediction of {int(self.non_finite_images)} image(s) contains NaN or Inf "
                "values; fix the model output (metrics are not computed on non-finite predictions)"
            )
        if self.num_images == 0:
            raise NoEvaluatedPixelsError(
                f"DepthMetrics.compute: no image had an evaluated pixel ({int(self.skipped)} "
                f"skipped): check that the masks select pixels with ground truth inside "
                f"[{self.gt_min}, {self.depth_max}] m (depth_min / depth_max)"
            )
        images = self.num_images.double()
        pixels = self.num_pixels.double()
        figures = {
            "rmse": self.image_rmse_sum / images,
            "rel": self.image_rel_sum / images,
            "mae": self.image_mae_sum / images,
            **dict(zip(_DELTA_KEYS, self.image_delta_sum / images)),
            "pooled_rmse": (self.pixel_squared_error_sum / pixels).sqrt(),
            "pooled_rel": self.pixel_rel_error_sum / pixels,
            "pooled_mae": self.pixel_abs_error_sum / pixels,
            **{
                f"pooled_{key}": value
                for key, value in zip(_DELTA_KEYS, 100.0 * self.pixel_delta_count.double() / pixels)
            },
        }
        return {
            **{key: value.float() for key, value in figures.items()},
            "num_images": self.num_images.clone(),
            "skipped": self.skipped.clone(),
            "num_pixels": self.num_pixels.clone(),
        }


def _check_batch(
    pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Return the three maps as ``(B, H, W)`` after checking shapes, dtypes and the prediction."""

    def as_bhw(name: str, x: torch.Tensor) -> torch.Tensor:
        if x.ndim == 4 and x.shape[1] == 1:
            return x[:, 0]
        if x.ndim == 3:
            return x
        raise UserInputError(
            f"DepthMetrics.update: {name} must have shape (B, 1, H, W) or (B, H, W), "
            f"got {tuple(x.shape)}"
        )

    pred, gt, mask = as_bhw("pred", pred), as_bhw("gt", gt), as_bhw("mask", mask)
    if not pred.shape == gt.shape == mask.shape:
        raise UserInputError(
            f"DepthMetrics.update: pred {tuple(pred.shape)}, gt {tuple(gt.shape)} and mask "
            f"{tuple(mask.shape)} must have the same batch and image size"
        )
    if mask.dtype != torch.bool:
        raise UserInputError(
            f"DepthMetrics.update: mask must be a bool tensor, got {mask.dtype}; pass e.g. mask > 0"
        )
    if not (pred.is_floating_point() and gt.is_floating_point()):
        raise UserInputError(
            f"DepthMetrics.update: pred and gt must be floating-point depth in metres, got "
            f"{pred.dtype} and {gt.dtype}"
        )
    return pred, gt, mask
