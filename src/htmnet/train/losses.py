"""The training loss of the paper (eq. 9): depth MSE plus a surface-normal smoothness term.

``L = L_mse + alpha * L_smooth`` where ``L_mse`` is the mean of ``(d - d*)^2`` and ``L_smooth``
the mean of ``1 - cos(n, n*)``, ``cos`` of the angle between the surface normals of the
predicted and ground-truth depth maps. Both means run over the loss mask (object pixels with
valid ground truth). As in TDCNet, and as the paper's "Limits" section describes (a reduced
weight, not none, for the other regions), the same two terms over all pixels with valid ground
truth are added with weight ``outside_weight``.

Valid ground truth is the official zero mask (``gt >= 0.01`` m, TransCG / TODE / TDCNet
``utils/data_preparation.py``). The normal term runs on masks *dilated away from the holes*, as
their ``smooth_loss`` does (``loss_mask_dilated`` / ``zero_mask_dilated``: the hole mask
``gt < 0.01`` dilated by a 3 x 3 kernel with ``cv2.dilate``): a normal next to a hole is built
from a forward difference across the hole's border and is not trained on.

A network that blends the sensor's reading back by a learned trust (the default job's
:class:`htmnet.models.SensorMergeNet`) adds its trust logits; ``trust_weight`` x a binary
cross-entropy then supervises the trust directly (:func:`trust_target`): 1 where the reading
lies within the sensor's noise of the ground truth, 0 where it is wrong (glass read through,
flying pixels); with ``trust_rule="nearer"`` also 1 where a wrong reading still lies nearer the
ground truth than the completion (:func:`nearer_than_completion`), which is what the ``select``
merge should keep. Its completion before the blend adds ``completion_weight`` x its squared error
over the object pixels that have a reading: there the blend shows the completion only in
proportion to ``1 - t``, and a completion never taught to correct the glass readings gives the
trust no reason to leave them. A network whose trust is gated by where the objects are
(``SensorMergeNet(object_gate=True)``) adds its object logits; ``object_weight`` x a binary
cross-entropy against the sample's object mask (``mask``, over every pixel) trains that gate.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from htmnet.core.autocast import autocast_off
from htmnet.core.errors import ArgumentError, UserInputError
from htmnet.train.metrics import GT_MIN_VALID

NORMAL_EPS = 1e-8
HOLE_DILATION = 3
"""Side of the square kernel the holes are dilated by for the normal term (``DILATION_KERNEL``)."""
DEPTH_UNIT = 0.001
"""Metres; the finest step a RealSense depth map resolves (D4xx: 1 mm units), the trust tolerance's floor."""
TRUST_RULES = ("tolerance", "nearer")
"""``DepthCompletionLoss(trust_rule=...)``: which readings the trust term calls good."""


def surface_normals(depth: torch.Tensor, intrinsics: torch.Tensor) -> torch.Tensor:
    """Unit surface normals ``(B, 3, H, W)`` of depth maps ``(B, 1, H, W)`` in metres.

    Each pixel ``(u, v)`` is back-projected with the pinhole matrix ``K`` ``(B, 3, 3)`` to
    ``X = ((u - cx) z / fx, (v - cy) z / fy, z)``; the tangents are the forward differences of
    ``X`` along ``u`` and ``v`` (zero in the last column and last row), and the normal is
    ``cross(dX/du, dX/dv) / (|cross| + 1e-8)``. It points away from the camera (``+z`` for a
    fronto-parallel plane). Where a tangent is zero (last row / column, constant zero depth)
    the normal is the zero vector.
    """
    if depth.ndim != 4 or depth.shape[1] != 1:
        raise UserInputError(f"surface_normals: depth must be (B, 1, H, W), got {tuple(depth.shape)}")
    if intrinsics.shape != (depth.shape[0], 3, 3):
        raise UserInputError(
            f"surface_normals: intrinsics must be (B, 3, 3) = ({depth.shape[0]}, 3, 3) for a depth "
            f"batch {tuple(depth.shape)}, got {tuple(intrinsics.shape)}"
        )
    _, _, height, width = depth.shape
    intrinsics = intrinsics.to(depth.dtype)
    fx, fy = intrinsics[:, 0, 0, None, None], intrinsics[:, 1, 1, None, None]
    cx, cy = intrinsics[:, 0, 2, None, None], intrinsics[:, 1, 2, None, None]
    u = torch.arange(width, dtype=depth.dtype, device=depth.device).view(1, 1, width)
    v = torch.arange(height, dtype=depth.dtype, device=depth.device).view(1, height, 1)
    z = depth[:, 0]
    points = torch.stack(((u - cx) * z / fx, (v - cy) * z / fy, z), dim=1)
    tangent_u = F.pad(points[..., :, 1:] - points[..., :, :-1], (0, 1, 0, 0))
    tangent_v = F.pad(points[..., 1:, :] - points[..., :-1, :], (0, 0, 0, 1))
    normals = torch.linalg.cross(tangent_u, tangent_v, dim=1)
    return normals / (torch.linalg.vector_norm(normals, dim=1, keepdim=True) + NORMAL_EPS)


class DepthCompletionLoss(nn.Module):
    """Paper eq. 9 on the loss mask, plus ``outside_weight`` x the same terms on all valid pixels.

    Args:
        alpha: weight of the normal smoothness term (the paper does not give it; TODE / TDCNet
            use 0.1, TransCG 0.001).
        outside_weight: weight of the terms over all pixels with valid ground truth (TDCNet 0.01;
            0 trains on the loss mask alone).
        trust_weight: weight of the trust term (binary cross-entropy of the network's trust in
            the reading against :func:`trust_target`); 0, or a network without a trust, leaves it out.
        trust_tolerance: metres at 1 m depth: a reading within ``trust_tolerance * z^2`` (at
            least :data:`DEPTH_UNIT`) of the ground truth ``z`` is a good one. Stereo and
            time-of-flight noise grow with depth squared; 0.01 is about 2 sigma of the
            noisiest D4xx (5 mm at 1 m).
        trust_rule: which readings the trust term calls good: ``"tolerance"``, those within
            the tolerance (:func:`trust_target`); ``"nearer"``, also those farther off that still
            lie nearer the ground truth than the network's completion (detached), the readings a
            ``select`` merge should keep (:func:`nearer_than_completion`; needs the completion).
        completion_weight: weight of the completion's own squared error over the object
            pixels with a reading (a network that blends readings back; 0 leaves it out).
        completion_outside_weight: weight of the completion's squared error over the pixels
            off the objects that have a reading and valid ground truth (with
            ``completion_weight``'s network). There the blend returns the reading, so without
            this term nothing trains the completion and it drifts (decimetres from the table and
            walls on real frames); with it the completion agrees with the scene's good readings:
            where a select merge falls back to it off the objects it keeps them, and the low glass
            it corrects is not pulled by an untrained surround. The residual design makes the
            term cheap to meet: the correction ``g = 1`` returns the reading.
        completion_outline_weight: weight of the same squared error over the read pixels off the
            objects within ``outline_px`` of one (the outline band), a mean of its own: those pixels
            are a few percent of the pixels off the objects, so the term above hardly sees them, and
            there a completion blurred across the outline lies at the object's depth instead of the
            surface's behind it. A select merge whose object gate fires a few pixels beyond the
            outline then hands good readings to it (docs/real-frames-round3.md, section 21).
        outline_px: the outline band's width in pixels at the working size (the object mask
            dilated by it, the mask itself left out), ``>= 1``.
        object_weight: weight of the object gate's term (binary cross-entropy of the network's
            object probability against the object mask, over all pixels); 0, or a network
            without an object gate, leaves it out.

    Valid ground truth is finite and ``>= 0.01`` m; NaN, Inf and holes are left out of every
    term, and the smoothness terms also leave out the pixels within one pixel of a hole
    (:func:`away_from_holes`).
    Each term is a mean over the batch's selected pixels, computed as the masked sum divided
    by ``max(count, 1)``: a batch whose mask selects nothing contributes exactly 0, with zero
    (finite) gradients. The smoothness terms leave out the last row and column, where the
    forward difference does not exist and both normals are zero by construction (the term there
    would be a constant 1 with no gradient). The cosine is ``F.cosine_similarity`` (eps 1e-8), so
    the slight shortening of the normals by their +1e-8 does not bias it and a zero normal gives
    a cosine of 0. The prediction is not checked for NaN here (that would synchronise the device
    every step); a NaN prediction gives a NaN loss.

    Every term is computed in fp32 (fp64 inputs stay fp64) with autocast off, whatever the dtype of
    the prediction (bf16 or fp16 under mixed precision): the loss of a low-precision prediction is
    the fp32 loss of the same values. In bf16 the pixel grid of the back-projection (``arange(320)``: 289
    distinct values) and the normals' differences of a few micrometres are lost, and in fp16
    :data:`NORMAL_EPS` rounds to 0 (NaN normals where a tangent vanishes).
    """

    def __init__(
        self,
        alpha: float = 0.1,
        outside_weight: float = 0.01,
        trust_weight: float = 0.0,
        trust_tolerance: float = 0.01,
        completion_weight: float = 0.0,
        object_weight: float = 0.0,
        trust_rule: str = "tolerance",
        completion_outside_weight: float = 0.0,
        completion_outline_weight: float = 0.0,
        outline_px: int = 4,
    ) -> None:
        super().__init__()
        if trust_rule not in TRUST_RULES:
            raise ArgumentError(f"DepthCompletionLoss: {{trust_rule}} must be one of {', '.join(TRUST_RULES)}, "
                                f"got {trust_rule!r}", "trust_rule")
        weights = {"alpha": alpha, "outside_weight": outside_weight, "trust_weight": trust_weight,
                   "trust_tolerance": trust_tolerance, "completion_weight": completion_weight,
                   "object_weight": object_weight, "completion_outside_weight": completion_outside_weight,
                   "completion_outline_weight": completion_outline_weight}
        if min(weights.values()) < 0:
            names, values = [f"{{{name}}}" for name in weights], [str(value) for value in weights.values()]
            raise ArgumentError(
                f"DepthCompletionLoss: {', '.join(names[:-1])} and {names[-1]} must be >= 0, got "
                f"{', '.join(values[:-1])} and {values[-1]}",
                *weights,
            )
        self.alpha = float(alpha)
        self.outside_weight = float(outside_weight)
        self.trust_weight = float(trust_weight)
        self.trust_tolerance = float(trust_tolerance)
        self.completion_weight = float(completion_weight)
        self.object_weight = float(object_weight)
        self.trust_rule = trust_rule
        self.completion_outside_weight = float(completion_outside_weight)
        if int(outline_px) != outline_px or outline_px < 1:
            raise ArgumentError(f"DepthCompletionLoss: {{outline_px}} must be a whole number of pixels >= 1, "
                                f"got {outline_px!r}", "outline_px")
        self.completion_outline_weight = float(completion_outline_weight)
        self.outline_px = int(outline_px)

    def forward(
        self,
        pred: torch.Tensor,
        gt: torch.Tensor,
        loss_mask: torch.Tensor,
        intrinsics: torch.Tensor,
        trust_logit: torch.Tensor | None = None,
        reading: torch.Tensor | None = None,
        completion: torch.Tensor | None = None,
        object_logit: torch.Tensor | None = None,
        object_mask: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """Loss of predicted depth ``pred`` against ``gt`` (both ``(B, 1, H, W)``, metres).

        Args:
            loss_mask: bool ``(B, 1, H, W)``, the pixels trained with full weight (the sample's
                ``loss_mask``; pixels without valid ground truth are dropped from it here too).
            intrinsics: ``(B, 3, 3)`` pinhole matrices for the ``(H, W)`` of the maps.
            trust_logit, reading: the network's trust in the reading before its sigmoid and the
                raw depth it was given (metres, 0 = none), both ``(B, 1, H, W)``; with them
                the trust term is added.
            completion: the network's completion before the blend ``(B, 1, H, W)``, with
                ``trust_logit`` and ``reading``; with it the completion term is added.
            object_logit, object_mask: the network's object probability before its sigmoid and
                the sample's object mask (bool), both ``(B, 1, H, W)``; with them the object
                term is added.

        Returns:
            ``loss`` (the differentiable total) and the detached parts ``mse``, ``smooth`` (on
            the loss mask) and ``mse_all``, ``smooth_all`` (on all valid pixels), ``trust``
            when a trust was given, ``completion`` when a completion was and ``object`` when
            an object logit was.
        """
        if pred.ndim != 4 or pred.shape[1] != 1:
            raise UserInputError(
                f"DepthCompletionLoss: pred must be (B, 1, H, W), got {tuple(pred.shape)}"
            )
        if gt.shape != pred.shape or loss_mask.shape != pred.shape:
            raise UserInputError(
                f"DepthCompletionLoss: pred {tuple(pred.shape)}, gt {tuple(gt.shape)} and "
                f"loss_mask {tuple(loss_mask.shape)} must have the same shape"
            )
        if loss_mask.dtype != torch.bool:
            raise UserInputError(
                f"DepthCompletionLoss: loss_mask must be a bool tensor, got {loss_mask.dtype}"
            )
        if object_logit is not None and (object_mask is None or object_logit.shape != pred.shape
                                         or object_mask.shape != pred.shape):
            raise UserInputError(
                f"DepthCompletionLoss: object_logit {tuple(object_logit.shape)} and object_mask "
                f"{None if object_mask is None else tuple(object_mask.shape)} must both be given, of the shape of "
                f"pred {tuple(pred.shape)}"
            )
        with autocast_off(pred.device):
            return self._terms(*(None if t is None else t.to(torch.promote_types(t.dtype, torch.float32))
                                 for t in (pred, gt, intrinsics, trust_logit, reading, completion, object_logit)),
                               loss_mask=loss_mask, object_mask=object_mask)

    def _terms(
        self, pred, gt, intrinsics, trust_logit, reading, completion, object_logit, loss_mask, object_mask
    ) -> dict[str, torch.Tensor]:
        """:meth:`forward`'s terms, every input already in fp32 (or fp64) and autocast off."""
        valid = torch.isfinite(gt) & (gt >= GT_MIN_VALID)
        gt = torch.where(valid, gt, 0.0)
        object_pixels = loss_mask & valid
        has_normal = torch.zeros_like(valid)
        has_normal[..., :-1, :-1] = True
        normal_valid = away_from_holes(valid) & has_normal

        squared_error = (pred - gt).square()
        pred_normals = surface_normals(pred, intrinsics)
        gt_normals = surface_normals(gt, intrinsics)
        cosine = F.cosine_similarity(pred_normals, gt_normals, dim=1, eps=NORMAL_EPS)
        normal_error = 1.0 - cosine.unsqueeze(1)

        mse = _masked_mean(squared_error, object_pixels)
        smooth = _masked_mean(normal_error, object_pixels & normal_valid)
        mse_all = _masked_mean(squared_error, valid)
        smooth_all = _masked_mean(normal_error, normal_valid)
        loss = mse + self.alpha * smooth + self.outside_weight * (mse_all + self.alpha * smooth_all)
        parts = {
            "mse": mse.detach(),
            "smooth": smooth.detach(),
            "mse_all": mse_all.detach(),
            "smooth_all": smooth_all.detach(),
        }
        if trust_logit is not None:
            if reading is None or trust_logit.shape != pred.shape or reading.shape != pred.shape:
                raise UserInputError(
                    f"DepthCompletionLoss: trust_logit {None if trust_logit is None else tuple(trust_logit.shape)} "
                    f"and reading {None if reading is None else tuple(reading.shape)} must both be given, of the "
                    f"shape of pred {tuple(pred.shape)}"
                )
            target, judged = trust_target(reading, gt, valid, self.trust_tolerance)
            if self.trust_rule == "nearer":
                if completion is None:
                    raise UserInputError("DepthCompletionLoss: trust_rule='nearer' needs the completion")
                target = target | (judged & nearer_than_completion(reading, completion, gt))
            bce = F.binary_cross_entropy_with_logits(trust_logit, target.to(trust_logit.dtype), reduction="none")
            trust = _masked_mean(bce, judged)
            loss = loss + self.trust_weight * trust
            parts["trust"] = trust.detach()
            if completion is not None:
                if completion.shape != pred.shape:
                    raise UserInputError(f"DepthCompletionLoss: completion {tuple(completion.shape)} must have the "
                                         f"shape of pred {tuple(pred.shape)}")
                has_reading = torch.isfinite(reading) & (reading > 0)
                hidden = object_pixels & has_reading
                completion_mse = _masked_mean((completion - gt).square(), hidden)
                loss = loss + self.completion_weight * completion_mse
                parts["completion"] = completion_mse.detach()
                if self.completion_outside_weight > 0:
                    read_off_objects = valid & ~loss_mask & has_reading
                    completion_outside = _masked_mean((completion - gt).square(), read_off_objects)
                    loss = loss + self.completion_outside_weight * completion_outside
                    parts["completion_outside"] = completion_outside.detach()
                if self.completion_outline_weight > 0:
                    outline = valid & ~loss_mask & has_reading & dilate(loss_mask, self.outline_px)
                    completion_outline = _masked_mean((completion - gt).square(), outline)
                    loss = loss + self.completion_outline_weight * completion_outline
                    parts["completion_outline"] = completion_outline.detach()
        if object_logit is not None:
            objects = F.binary_cross_entropy_with_logits(object_logit, object_mask.to(object_logit.dtype))
            loss = loss + self.object_weight * objects
            parts["object"] = objects.detach()
        return {"loss": loss, **parts}


def trust_target(
    reading: torch.Tensor, gt: torch.Tensor, valid: torch.Tensor, tolerance: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """The trust a reading deserves: ``(target, judged)``, both bool ``(B, 1, H, W)``.

    ``judged``: pixels with a reading (finite, > 0) and valid ground truth; ``target``: those
    whose reading lies within ``max(tolerance * gt^2, DEPTH_UNIT)`` metres of the ground truth
    (the sensor's noise, which grows with depth squared). A glass pixel read through to the
    table behind, or a flying pixel at an edge, is judged and not a target.
    """
    has_reading = torch.isfinite(reading) & (reading > 0)
    judged = has_reading & valid
    allowed = (tolerance * gt.square()).clamp(min=DEPTH_UNIT)
    target = judged & ((torch.where(has_reading, reading, 0.0) - gt).abs() <= allowed)
    return target, judged


def nearer_than_completion(reading: torch.Tensor, completion: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """Bool ``(B, 1, H, W)``: where the reading lies strictly nearer ``gt`` than the ``completion``
    (detached: the completion is a fixed reference for the trust, not pulled away from the truth).
    Where there is no reading the comparison means nothing; callers keep it to the judged pixels."""
    return (reading - gt).abs() < (completion.detach() - gt).abs()


def away_from_holes(valid: torch.Tensor) -> torch.Tensor:
    """``valid`` (bool ``(B, 1, H, W)``) less every pixel whose 3 x 3 neighbourhood holds a hole.

    The official ``zero_mask_dilated``: ``not cv2.dilate(hole, ones((3, 3)))``. Outside the image
    counts as no hole (OpenCV's dilation border), which max-pooling's implicit ``-inf`` padding
    reproduces.
    """
    return ~dilate(~valid, HOLE_DILATION // 2)


def dilate(mask: torch.Tensor, width: int) -> torch.Tensor:
    """``mask`` (bool ``(B, 1, H, W)``) grown by ``width`` pixels: every pixel with a ``True`` one in
    its ``(2 width + 1)``-square neighbourhood (max-pooling; outside the image counts as ``False``)."""
    return F.max_pool2d(mask.to(torch.float32), 2 * width + 1, stride=1, padding=width) > 0


def _masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``values`` over the pixels of ``mask`` in the whole batch; 0 when it is empty."""
    return torch.where(mask, values, 0.0).sum() / mask.sum().clamp(min=1)
