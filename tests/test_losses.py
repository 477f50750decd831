"""surface_normals and DepthCompletionLoss (paper eq. 9) against planes and hand computations."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch

from htmnet.core.errors import ArgumentError, UserInputError
from htmnet.train.losses import (
    DepthCompletionLoss,
    away_from_holes,
    nearer_than_completion,
    surface_normals,
    trust_target,
)

NAN = float("nan")
FX, FY, CX, CY = 50.0, 40.0, 4.5, 3.5
HEIGHT, WIDTH = 8, 10


def intrinsics(batch: int = 1, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    matrix = torch.tensor([[FX, 0.0, CX], [0.0, FY, CY], [0.0, 0.0, 1.0]], dtype=dtype)
    return matrix.expand(batch, 3, 3).clone()


def plane_depth(a: float, b: float, c: float) -> torch.Tensor:
    """Depth (1, 1, H, W) of the plane Z = a X + b Y + c seen through ``intrinsics()``.

    With X = (u - cx) Z / fx and Y = (v - cy) Z / fy:
    Z = c / (1 - a (u - cx) / fx - b (v - cy) / fy).
    """
    v = torch.arange(HEIGHT, dtype=torch.float64)[:, None]
    u = torch.arange(WIDTH, dtype=torch.float64)[None, :]
    return (c / (1 - a * (u - CX) / FX - b * (v - CY) / FY))[None, None]


def plane_normal(a: float, b: float) -> torch.Tensor:
    """Unit normal of Z = a X + b Y + c facing away from the camera: (-a, -b, 1) / norm."""
    normal = torch.tensor([-a, -b, 1.0], dtype=torch.float64)
    return normal / normal.norm()


def test_normals_of_tilted_plane_equal_the_analytic_plane_normal():
    normals = surface_normals(plane_depth(0.3, -0.2, 1.0), intrinsics())
    assert normals.shape == (1, 3, HEIGHT, WIDTH)
    interior = normals[0, :, :-1, :-1]
    # The +1e-8 of the normalisation shortens the normal by 1e-8 / |cross|, here about 2e-5.
    length = interior.norm(dim=0)
    torch.testing.assert_close(length, torch.ones_like(length), rtol=0, atol=1e-4)
    expected = plane_normal(0.3, -0.2)[:, None, None].expand_as(interior)
    torch.testing.assert_close(interior / length, expected, rtol=0, atol=1e-12)
    assert normals[0, :, -1, :].abs().max() == 0 and normals[0, :, :, -1].abs().max() == 0


def test_normal_of_fronto_parallel_plane_is_plus_z_in_float32():
    normals = surface_normals(torch.full((2, 1, 4, 5), 0.8), intrinsics(2, torch.float32))
    assert normals.dtype == torch.float32
    torch.testing.assert_close(
        normals[:, :, :-1, :-1],
        torch.tensor([0.0, 0.0, 1.0])[None, :, None, None].expand(2, 3, 3, 4),
        rtol=0,
        atol=1e-4,
    )


def test_loss_is_zero_when_prediction_equals_ground_truth():
    depth = plane_depth(0.3, -0.2, 1.0)
    everywhere = torch.ones_like(depth, dtype=torch.bool)
    loss = DepthCompletionLoss(alpha=0.1, outside_weight=0.01)
    out = loss(depth, depth, everywhere, intrinsics())
    for key in ("loss", "mse", "smooth", "mse_all", "smooth_all"):
        assert abs(float(out[key])) < 1e-12, key


def test_smooth_term_is_one_minus_cosine_between_plane_normals():
    pred, gt = plane_depth(0.3, -0.2, 1.0), plane_depth(-0.4, 0.1, 1.0)
    mask = torch.zeros_like(gt, dtype=torch.bool)
    mask[..., 2:5, 3:7] = True
    out = DepthCompletionLoss()(pred, gt, mask, intrinsics())
    expected = 1 - float(plane_normal(0.3, -0.2) @ plane_normal(-0.4, 0.1))
    assert expected > 0.05
    assert float(out["smooth"]) == pytest.approx(expected, rel=1e-9)
    assert float(out["smooth_all"]) == pytest.approx(expected, rel=1e-9)


def test_mse_terms_and_total_match_hand_computation():
    # Valid gt: all but (0,2) (a hole, 0) and (1,1) (NaN) -> 7 pixels. The loss mask marks the
    # first row, but its hole (0,2) has no valid gt, so it trains (0,0) and (0,1) only.
    gt = torch.tensor([[1.0, 1.0, 0.0], [1.0, NAN, 1.0], [1.0, 1.0, 1.0]], dtype=torch.float64)
    pred = torch.tensor([[1.1, 0.8, 5.0], [1.3, 5.0, 1.0], [1.0, 1.0, 1.0]], dtype=torch.float64)
    mask = torch.zeros(3, 3, dtype=torch.bool)
    mask[0, :] = True
    # errors on the mask: 0.1, 0.2 -> mse = (0.01 + 0.04) / 2 = 0.025
    # errors on valid pixels: 0.1, 0.2, 0.3, 0, 0, 0, 0 -> mse_all = 0.14 / 7 = 0.02
    out = DepthCompletionLoss(alpha=0.0, outside_weight=0.01)(
        pred[None, None], gt[None, None], mask[None, None], intrinsics()
    )
    assert float(out["mse"]) == pytest.approx(0.025, rel=1e-9)
    assert float(out["mse_all"]) == pytest.approx(0.02, rel=1e-9)
    assert float(out["loss"]) == pytest.approx(0.025 + 0.01 * 0.02, rel=1e-9)


def test_normal_term_leaves_out_pixels_next_to_ground_truth_holes():
    # Two planes with different normals: every normal built from valid points has the error e.
    # A hole at (3, 4) spoils the gt normals at (3, 4), (3, 3) (u-difference into the hole) and
    # (2, 4) (v-difference); the dilated mask drops its whole 3 x 3 neighbourhood (TransCG / TODE
    # loss_mask_dilated), so both smooth terms are exactly e. With the raw mask they were not.
    pred, gt = plane_depth(0.3, -0.2, 1.0), plane_depth(-0.4, 0.1, 1.0)
    gt[..., 3, 4] = 0.0
    everywhere = torch.ones_like(gt, dtype=torch.bool)
    alpha, weight = 0.1, 0.5
    out = DepthCompletionLoss(alpha=alpha, outside_weight=weight)(pred, gt, everywhere, intrinsics())
    expected = 1 - float(plane_normal(0.3, -0.2) @ plane_normal(-0.4, 0.1))
    assert float(out["smooth"]) == pytest.approx(expected, rel=1e-9)
    assert float(out["smooth_all"]) == pytest.approx(expected, rel=1e-9)
    outside = out["mse_all"] + alpha * out["smooth_all"]
    total = out["mse"] + alpha * out["smooth"] + weight * outside
    assert float(out["loss"]) == pytest.approx(float(total), rel=1e-12)


def test_away_from_holes_equals_cv2_dilation_of_the_holes():
    generator = np.random.default_rng(4)
    valid = generator.random((3, 1, 17, 23)) > 0.08
    valid[0, 0, 0, :] = False  # holes on the border, whose dilation stops at the image edge
    expected = [~cv2.dilate((~v[0]).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) for v in valid]
    got = away_from_holes(torch.from_numpy(valid))
    np.testing.assert_array_equal(got[:, 0].numpy(), np.stack(expected))


def test_loss_mask_pixels_without_valid_gt_are_dropped_and_nan_gt_acts_as_a_hole():
    generator = torch.Generator().manual_seed(3)
    gt = torch.rand(2, 1, HEIGHT, WIDTH, generator=generator, dtype=torch.float64) + 0.5
    pred = torch.rand(2, 1, HEIGHT, WIDTH, generator=generator, dtype=torch.float64) + 0.5
    mask = torch.rand(2, 1, HEIGHT, WIDTH, generator=generator) > 0.5
    with_nan, with_hole = gt.clone(), gt.clone()
    with_nan[0, 0, 2, :] = NAN
    with_nan[1, 0, 3, 4] = float("inf")
    with_hole[0, 0, 2, :] = 0.0
    with_hole[1, 0, 3, 4] = 0.0
    loss = DepthCompletionLoss()
    nan_out = loss(pred, with_nan, mask, intrinsics(2))
    hole_out = loss(pred, with_hole, mask, intrinsics(2))
    for key in nan_out:
        assert torch.isfinite(nan_out[key]), key
        assert float(nan_out[key]) == float(hole_out[key]), key


def gradient_of(
    pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor, **loss_args
) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """The loss terms (detached) and the gradient of the total with respect to ``pred``."""
    pred = pred.clone().requires_grad_(True)
    out = DepthCompletionLoss(**loss_args)(pred, gt, mask, intrinsics(pred.shape[0], pred.dtype))
    out["loss"].backward()
    return {key: value.detach() for key, value in out.items()}, pred.grad


def test_empty_loss_mask_contributes_zero_with_finite_gradients():
    pred, gt = plane_depth(0.3, -0.2, 1.0), plane_depth(-0.4, 0.1, 1.2)
    empty = torch.zeros_like(gt, dtype=torch.bool)
    out, grad = gradient_of(pred, gt, empty, alpha=0.1, outside_weight=0.01)
    assert float(out["mse"]) == 0.0 and float(out["smooth"]) == 0.0
    assert float(out["mse_all"]) > 0 and float(out["smooth_all"]) > 0
    expected = 0.01 * (out["mse_all"] + 0.1 * out["smooth_all"])
    assert float(out["loss"]) == pytest.approx(float(expected), rel=1e-12)
    assert torch.isfinite(grad).all() and grad.abs().sum() > 0

    out, grad = gradient_of(pred, torch.zeros_like(gt), empty)  # nothing valid at all
    assert float(out["loss"]) == 0.0
    assert torch.isfinite(grad).all() and grad.abs().max() == 0


def test_zero_depth_and_zero_normals_give_finite_loss_and_gradients():
    gt = plane_depth(0.3, -0.2, 1.0)
    gt[..., 3:5, 4:7] = 0.0  # a hole in the ground truth
    mask = torch.ones_like(gt, dtype=torch.bool)
    out, grad = gradient_of(torch.zeros_like(gt), gt, mask)  # zero depth -> zero normals
    assert all(torch.isfinite(value) for value in out.values())
    assert float(out["smooth"]) == pytest.approx(1.0)  # cos(0, n*) = 0 everywhere
    assert torch.isfinite(grad).all() and grad.abs().sum() > 0

    pred = plane_depth(0.1, 0.1, 1.0)
    pred[..., 5, 5] = 0.0
    out, grad = gradient_of(pred.float(), gt.float(), mask)
    assert all(torch.isfinite(value) for value in out.values())
    assert torch.isfinite(grad).all()


def test_bad_inputs_raise_clear_errors():
    depth = torch.ones(1, 1, 4, 4)
    mask = torch.ones(1, 1, 4, 4, dtype=torch.bool)
    with pytest.raises(ValueError, match=r"depth must be \(B, 1, H, W\)"):
        surface_normals(torch.ones(1, 4, 4), intrinsics(1, torch.float32))
    with pytest.raises(ValueError, match=r"intrinsics must be \(B, 3, 3\)"):
        surface_normals(depth, intrinsics(2, torch.float32))
    loss = DepthCompletionLoss()
    with pytest.raises(ValueError, match="must have the same shape"):
        loss(depth, torch.ones(1, 1, 4, 5), mask, intrinsics(1, torch.float32))
    with pytest.raises(ValueError, match="loss_mask must be a bool tensor"):
        loss(depth, depth, mask.float(), intrinsics(1, torch.float32))
    with pytest.raises(ArgumentError, match="^DepthCompletionLoss: alpha, outside_weight, .* must be >= 0"):
        DepthCompletionLoss(alpha=-0.1)  # train.py names loss.alpha (test_config.py)


# ----------------------------------------------------------------------------- the trust term
def test_trust_target_is_one_within_the_sensor_noise_that_grows_with_depth_squared():
    # tolerance 1 cm at 1 m: 2.25 mm at 0.5 m... 4 cm at 2 m; at least 1 mm (0.25 m: 0.625 mm)
    gt = torch.tensor([1.0, 1.0, 1.0, 2.0, 2.0, 0.5, 0.25, 1.0, 0.0, 1.0], dtype=torch.float64)
    reading = torch.tensor([1.0, 1.009, 1.03, 2.03, 2.05, 0.503, 0.2509, 0.0, 1.0, NAN], dtype=torch.float64)
    valid = torch.isfinite(gt) & (gt >= 0.01)
    target, judged = trust_target(reading.view(1, 1, 1, -1), gt.view(1, 1, 1, -1), valid.view(1, 1, 1, -1), 0.01)
    # no reading (0, NaN) or no ground truth: not judged
    assert judged.flatten().tolist() == [True] * 7 + [False] * 3
    assert target.flatten().tolist() == [True, True, False, True, False, False, True, False, False, False]


def test_trust_term_is_the_weighted_cross_entropy_over_the_judged_readings():
    gt = torch.tensor([[1.0, 1.0, 1.0, 0.0]], dtype=torch.float64).view(1, 1, 1, 4)
    reading = torch.tensor([[1.0, 1.2, 0.0, 1.0]], dtype=torch.float64).view(1, 1, 1, 4)
    logit = torch.tensor([[2.0, 1.0, -3.0, 5.0]], dtype=torch.float64).view(1, 1, 1, 4)
    mask = torch.zeros_like(gt, dtype=torch.bool)
    base = DepthCompletionLoss(alpha=0.0, outside_weight=0.0)(gt, gt, mask, intrinsics())
    out = DepthCompletionLoss(alpha=0.0, outside_weight=0.0, trust_weight=0.5)(
        gt, gt, mask, intrinsics(), trust_logit=logit, reading=reading
    )
    # judged: pixels 0 (good: target 1) and 1 (20 cm off: target 0); BCE = log(1 + e^-2), log(1 + e^1)
    expected = (np.log1p(np.exp(-2.0)) + np.log1p(np.exp(1.0))) / 2
    assert float(out["trust"]) == pytest.approx(expected, rel=1e-9)
    assert float(out["loss"]) == pytest.approx(float(base["loss"]) + 0.5 * expected, rel=1e-9)
    assert "trust" not in base
    # its gradient raises the trust in the good reading and lowers it in the bad one
    logit.requires_grad_(True)
    DepthCompletionLoss(trust_weight=1.0)(gt, gt, mask, intrinsics(), trust_logit=logit, reading=reading)[
        "loss"
    ].backward()
    assert logit.grad[0, 0, 0, 0] < 0 < logit.grad[0, 0, 0, 1]
    assert logit.grad[0, 0, 0, 2:].abs().max() == 0


def test_nearer_rule_also_trusts_wrong_readings_the_completion_does_worse_than():
    # gt 1 m everywhere; readings 0 (right), 2 cm behind (wrong by the 1 cm tolerance), 2 cm behind, 20 cm
    # behind, none; completions 0.95 (5 cm short), 0.95, 1.01, 1.05, 1.0
    gt = torch.ones(1, 1, 1, 5, dtype=torch.float64)
    reading = torch.tensor([1.0, 1.02, 1.02, 1.2, 0.0], dtype=torch.float64).view(1, 1, 1, 5)
    completion = torch.tensor([0.95, 0.95, 1.01, 1.05, 1.0], dtype=torch.float64).view(1, 1, 1, 5)
    logit = torch.zeros(1, 1, 1, 5, dtype=torch.float64)  # BCE log 2 whatever the target
    logit[0, 0, 0, 1] = 3.0  # ... but here: log(1 + e^-3) against a target of 1, log(1 + e^3) against 0
    mask = torch.zeros_like(gt, dtype=torch.bool)
    assert nearer_than_completion(reading, completion, gt).flatten().tolist() == [True, True, False, False, False]
    terms = {rule: float(DepthCompletionLoss(alpha=0.0, outside_weight=0.0, trust_weight=1.0, trust_rule=rule)(
        gt, gt, mask, intrinsics(), trust_logit=logit, reading=reading, completion=completion)["trust"])
        for rule in ("tolerance", "nearer")}
    # judged: the four readings; the nearer rule calls the second good (2 cm off, the completion 5 cm)
    assert terms["tolerance"] == pytest.approx((3 * np.log(2) + np.log1p(np.exp(3.0))) / 4, rel=1e-9)
    assert terms["nearer"] == pytest.approx((3 * np.log(2) + np.log1p(np.exp(-3.0))) / 4, rel=1e-9)
    with pytest.raises(UserInputError, match="trust_rule='nearer' needs the completion"):
        DepthCompletionLoss(trust_weight=1.0, trust_rule="nearer")(gt, gt, mask, intrinsics(), trust_logit=logit,
                                                                   reading=reading)
    with pytest.raises(ArgumentError, match=r"^DepthCompletionLoss: trust_rule must be one of tolerance, nearer, "
                                            r"got 'closer'"):
        DepthCompletionLoss(trust_rule="closer")


def test_trust_term_refuses_a_trust_without_its_reading():
    depth = torch.ones(1, 1, 4, 4)
    mask = torch.ones(1, 1, 4, 4, dtype=torch.bool)
    with pytest.raises(UserInputError, match="trust_logit .* and reading None must both be given"):
        DepthCompletionLoss()(depth, depth, mask, intrinsics(1, torch.float32), trust_logit=depth)
    with pytest.raises(ArgumentError, match=r"^DepthCompletionLoss: .*\btrust_weight\b"):  # train.py: loss.trust_weight
        DepthCompletionLoss(trust_weight=-1.0)


def test_completion_term_scores_the_completion_where_the_blend_returns_a_reading():
    # pixels: object + reading, object + no reading, off the object + reading
    gt = torch.tensor([1.0, 1.0, 1.0], dtype=torch.float64).view(1, 1, 1, 3)
    reading = torch.tensor([1.1, 0.0, 1.0], dtype=torch.float64).view(1, 1, 1, 3)
    completion = torch.tensor([0.9, 1.3, 1.5], dtype=torch.float64).view(1, 1, 1, 3)
    mask = torch.tensor([True, True, False]).view(1, 1, 1, 3)
    logit = torch.zeros_like(gt)
    parts = dict(trust_logit=logit, reading=reading)
    loss = DepthCompletionLoss(alpha=0.0, outside_weight=0.0, trust_weight=0.0, completion_weight=2.0)
    base = loss(gt, gt, mask, intrinsics(1), **parts)
    out = loss(gt, gt, mask, intrinsics(1), **parts, completion=completion)
    # only pixel 0 is scored: (0.9 - 1.0)^2
    assert float(out["completion"]) == pytest.approx(0.01, rel=1e-9)
    assert float(out["loss"]) == pytest.approx(float(base["loss"]) + 2.0 * 0.01, rel=1e-9)
    assert "completion" not in base
    with pytest.raises(UserInputError, match="completion .* must have the shape of pred"):
        loss(gt, gt, mask, intrinsics(1), **parts, completion=completion[..., :2])
    with pytest.raises(ArgumentError, match=r"^DepthCompletionLoss: .*\bcompletion_weight\b"):
        DepthCompletionLoss(completion_weight=-1.0)  # train.py names loss.completion_weight (test_config.py)


def test_completion_outside_term_scores_the_completion_off_the_objects_where_there_is_a_reading():
    # pixels: object + reading, off + reading (twice), off + no reading, off + reading but no ground truth
    gt = torch.tensor([1.0, 1.0, 2.0, 1.0, 0.0], dtype=torch.float64).view(1, 1, 1, 5)
    reading = torch.tensor([1.1, 1.0, 2.0, 0.0, 2.0], dtype=torch.float64).view(1, 1, 1, 5)
    completion = torch.tensor([0.9, 1.3, 1.5, 7.0, 7.0], dtype=torch.float64).view(1, 1, 1, 5)
    mask = torch.tensor([True, False, False, False, False]).view(1, 1, 1, 5)
    parts = dict(trust_logit=torch.zeros_like(gt), reading=reading, completion=completion)
    weights = dict(alpha=0.0, outside_weight=0.0, trust_weight=0.0, completion_weight=1.0)
    base = DepthCompletionLoss(**weights)(gt, gt, mask, intrinsics(1), **parts)
    out = DepthCompletionLoss(**weights, completion_outside_weight=0.5)(gt, gt, mask, intrinsics(1), **parts)
    # pixels 1 and 2 only: (0.3^2 + 0.5^2) / 2; the object pixel is the completion term's
    assert float(out["completion_outside"]) == pytest.approx(0.17, rel=1e-9)
    assert float(out["loss"]) == pytest.approx(float(base["loss"]) + 0.5 * 0.17, rel=1e-9)
    assert float(out["completion"]) == pytest.approx(0.01, rel=1e-9)
    assert "completion_outside" not in base
    with pytest.raises(ArgumentError, match=r"^DepthCompletionLoss: .*\bcompletion_outside_weight\b"):
        DepthCompletionLoss(completion_outside_weight=-1.0)


def test_completion_outline_term_scores_the_read_pixels_within_the_band_round_the_objects():
    # pixel 0 is an object; with outline_px=3 the band is pixels 1-3, and pixel 3 has no reading
    gt = torch.tensor([1.0, 1.0, 1.0, 1.0, 1.0, 1.0], dtype=torch.float64).view(1, 1, 1, 6)
    reading = torch.tensor([1.1, 1.0, 1.0, 0.0, 1.0, 1.0], dtype=torch.float64).view(1, 1, 1, 6)
    completion = torch.tensor([0.9, 1.3, 1.1, 7.0, 1.5, 1.2], dtype=torch.float64).view(1, 1, 1, 6)
    mask = torch.tensor([True, False, False, False, False, False]).view(1, 1, 1, 6)
    parts = dict(trust_logit=torch.zeros_like(gt), reading=reading, completion=completion)
    weights = dict(alpha=0.0, outside_weight=0.0, trust_weight=0.0, completion_weight=1.0,
                   completion_outside_weight=0.5)
    base = DepthCompletionLoss(**weights)(gt, gt, mask, intrinsics(1), **parts)
    band = dict(weights, completion_outline_weight=2.0)
    out = DepthCompletionLoss(**band, outline_px=3)(gt, gt, mask, intrinsics(1), **parts)
    # pixels 1 and 2 only: (0.3^2 + 0.1^2) / 2; pixel 4 (0.5 off) lies beyond the band
    assert float(out["completion_outline"]) == pytest.approx(0.05, rel=1e-9)
    assert float(out["loss"]) == pytest.approx(float(base["loss"]) + 2.0 * 0.05, rel=1e-9)
    # the term over all pixels off the objects is unchanged: pixels 1, 2, 4, 5
    assert float(out["completion_outside"]) == pytest.approx((0.09 + 0.01 + 0.25 + 0.04) / 4, rel=1e-9)
    assert "completion_outline" not in base
    narrow = DepthCompletionLoss(**band, outline_px=1)(gt, gt, mask, intrinsics(1), **parts)
    assert float(narrow["completion_outline"]) == pytest.approx(0.09, rel=1e-9)
    with pytest.raises(ArgumentError, match=r"^DepthCompletionLoss: .*\bcompletion_outline_weight\b"):
        DepthCompletionLoss(completion_outline_weight=-1.0)
    with pytest.raises(ArgumentError, match=r"^DepthCompletionLoss: outline_px must be a whole number of pixels >= 1, "
                                            r"got 0$"):
        DepthCompletionLoss(outline_px=0)
