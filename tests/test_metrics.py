"""DepthMetrics against hand computations, OpenCV's nearest resize and real ClearGrasp frames."""
from __future__ import annotations

import math

import cv2
import numpy as np
import OpenEXR
import pytest
import torch

from htmnet.errors import UserInputError
from htmnet.metrics import DepthMetrics

NAN = float("nan")

# One 3x3 image. Masked: (0,0), (0,1), (1,1) (gt 2.0 above depth_max) and (1,2) (gt NaN), so
# M_b = {(0,0), (0,1)}. Unmasked pixels carry large errors that must not count.
#   (0,0): gt 1.0, pred 1.04 -> |e| 0.04, e^2 0.0016, rel 0.04, ratio d/d*  = 1.04
#   (0,1): gt 0.5, pred 0.45 -> |e| 0.05, e^2 0.0025, rel 0.10, ratio d*/d = 1.111
HAND_GT = torch.tensor([[1.0, 0.5, 0.8], [1.2, 2.0, NAN], [0.9, 1.0, 1.1]])
HAND_PRED = torch.tensor([[1.04, 0.45, 0.1], [0.1, 0.1, 0.1], [0.1, 0.1, 0.1]])
HAND_MASK = torch.tensor([[True, True, False], [False, True, True], [False, False, False]])


def batch(*maps: torch.Tensor) -> torch.Tensor:
    """Stack (H, W) maps into a (B, 1, H, W) batch."""
    return torch.stack(maps)[:, None]


def figures(metric: DepthMetrics) -> dict[str, float]:
    return {key: float(value) for key, value in metric.compute().items()}


def test_transcg_matches_hand_computation_on_3x3():
    metric = DepthMetrics("transcg")
    metric.update(batch(HAND_PRED), batch(HAND_GT), batch(HAND_MASK))
    got = figures(metric)
    assert got["rmse"] == pytest.approx(math.sqrt((0.0016 + 0.0025) / 2), rel=1e-6)
    assert got["mae"] == pytest.approx((0.04 + 0.05) / 2, rel=1e-6)
    assert got["rel"] == pytest.approx((0.04 + 0.10) / 2, rel=1e-6)
    assert got["delta_1.05"] == pytest.approx(50.0)
    assert got["delta_1.10"] == pytest.approx(50.0)
    assert got["delta_1.25"] == pytest.approx(100.0)
    assert (got["num_images"], got["skipped"], got["num_pixels"]) == (1, 0, 2)


def test_tdcnet_matches_hand_computation_with_nearest_resize():
    # Nearest resize 3x3 -> 144x256 (torch "nearest" == cv2.INTER_NEAREST): output (i, j) reads
    # input (floor(i * 3 / 144), floor(j * 3 / 256)). Every input row fills 48 output rows;
    # input column 0 fills output columns 0..85 (86), column 1 fills 86..170 (85). So pixel
    # (0,0) is 48 * 86 = 4128 evaluated pixels and (0,1) is 48 * 85 = 4080.
    w_a, w_b = 48 * 86, 48 * 85
    n = w_a + w_b
    metric = DepthMetrics("tdcnet")
    metric.update(batch(HAND_PRED), batch(HAND_GT), batch(HAND_MASK))
    got = figures(metric)
    assert got["num_pixels"] == n == 8208
    assert got["rmse"] == pytest.approx(math.sqrt((w_a * 0.0016 + w_b * 0.0025) / n), rel=1e-6)
    assert got["mae"] == pytest.approx((w_a * 0.04 + w_b * 0.05) / n, rel=1e-6)
    assert got["rel"] == pytest.approx((w_a * 0.04 + w_b * 0.10) / n, rel=1e-6)
    assert got["delta_1.05"] == pytest.approx(100.0 * w_a / n, rel=1e-6)
    assert got["delta_1.10"] == pytest.approx(100.0 * w_a / n, rel=1e-6)
    assert got["delta_1.25"] == pytest.approx(100.0, rel=1e-6)
    assert got["mae"] != pytest.approx(0.045, rel=1e-6)  # the resize weighted the two pixels


def test_tdcnet_equals_transcg_on_inputs_resized_by_cv2_inter_nearest():
    generator = torch.Generator().manual_seed(1)
    gt = torch.rand(2, 240, 320, generator=generator) * 1.4 + 0.2
    pred = gt + 0.1 * torch.randn(2, 240, 320, generator=generator)
    mask = torch.rand(2, 240, 320, generator=generator) > 0.4

    def cv2_nearest(x: torch.Tensor) -> torch.Tensor:
        resized = [cv2.resize(im, (256, 144), interpolation=cv2.INTER_NEAREST) for im in x.numpy()]
        return torch.from_numpy(np.stack(resized))

    tdcnet = DepthMetrics("tdcnet")
    tdcnet.update(pred, gt, mask)
    transcg = DepthMetrics("transcg")
    transcg.update(cv2_nearest(pred), cv2_nearest(gt), cv2_nearest(mask.to(torch.uint8)) > 0)
    got, expected = figures(tdcnet), figures(transcg)
    assert got.keys() == expected.keys()
    for key in expected:
        assert got[key] == pytest.approx(expected[key], rel=1e-6), key


def test_per_image_mean_differs_from_pooled_mean():
    # Image 1: one pixel, gt 1.0, pred 1.2 (error 0.2, ratio 1.2).
    # Image 2: three pixels, gt 1.0, pred 1.02 (error 0.02, ratio 1.02).
    gt = torch.ones(2, 3, 3)
    pred = torch.full((2, 3, 3), 1.2)
    pred[1] = 1.02
    mask = torch.zeros(2, 3, 3, dtype=torch.bool)
    mask[0, 0, 0] = True
    mask[1, 0, :] = True
    metric = DepthMetrics("transcg")
    metric.update(pred, gt, mask)
    got = figures(metric)
    assert got["rmse"] == pytest.approx((0.2 + 0.02) / 2, rel=1e-6)
    assert got["pooled_rmse"] == pytest.approx(math.sqrt((0.04 + 3 * 0.0004) / 4), rel=1e-6)
    assert got["mae"] == pytest.approx(0.11, rel=1e-6)
    assert got["pooled_mae"] == pytest.approx((0.2 + 3 * 0.02) / 4, rel=1e-6)
    assert got["rel"] == pytest.approx(0.11, rel=1e-6)
    assert got["pooled_rel"] == pytest.approx(0.065, rel=1e-6)
    assert got["delta_1.05"] == pytest.approx(50.0)
    assert got["pooled_delta_1.05"] == pytest.approx(75.0)
    assert got["delta_1.25"] == got["pooled_delta_1.25"] == pytest.approx(100.0)


def test_images_with_empty_evaluated_set_are_skipped_and_counted():
    empty = torch.zeros(3, 3, dtype=torch.bool)
    invalid_gt = torch.full((3, 3), 0.1)  # masked, but below depth_min everywhere
    metric = DepthMetrics("transcg")
    metric.update(
        batch(HAND_PRED, HAND_PRED, HAND_PRED),
        batch(HAND_GT, HAND_GT, invalid_gt),
        batch(HAND_MASK, empty, torch.ones(3, 3, dtype=torch.bool)),
    )
    got = figures(metric)
    assert (got["num_images"], got["skipped"], got["num_pixels"]) == (1, 2, 2)
    assert got["mae"] == pytest.approx(0.045, rel=1e-6)
    assert got["delta_1.25"] == pytest.approx(100.0)


@pytest.mark.parametrize("protocol", ["tdcnet", "transcg"])
def test_valid_depth_range_is_inclusive_and_excludes_non_finite(protocol):
    # Errors 1, 2, 4, 8, 16, 32 mm: the MAE tells exactly which pixels counted. float64, so that
    # the gt 0.30 equals depth_min exactly (float32 0.3 lies above it).
    gt = torch.tensor([[0.29, 0.30, 1.50], [1.51, float("inf"), 0.0]], dtype=torch.float64)
    errors = torch.tensor([[1.0, 2.0, 4.0], [8.0, 16.0, 32.0]], dtype=torch.float64) * 1e-3
    metric = DepthMetrics(protocol, depth_min=0.3, depth_max=1.5)
    pred = torch.where(torch.isfinite(gt), gt, 1.0) + errors
    metric.update(batch(pred), batch(gt), batch(torch.ones_like(gt, dtype=torch.bool)))
    assert float(metric.compute()["mae"]) == pytest.approx((0.002 + 0.004) / 2, rel=1e-5)


def test_tdcnet_divides_by_gt_plus_1e8_and_transcg_by_gt():
    # With depth_min = 0 a ground truth of 1e-8 m is valid: tdcnet divides by 2e-8, transcg by 1e-8.
    gt = torch.full((1, 144, 256), 1e-8, dtype=torch.float64)
    pred = 3 * gt
    mask = torch.ones(1, 144, 256, dtype=torch.bool)
    tdcnet, transcg = DepthMetrics("tdcnet", depth_min=0.0), DepthMetrics("transcg", depth_min=0.0)
    tdcnet.update(pred, gt, mask)
    transcg.update(pred, gt, mask)
    assert float(tdcnet.compute()["rel"]) == pytest.approx(1.0, rel=1e-6)
    assert float(transcg.compute()["rel"]) == pytest.approx(2.0, rel=1e-6)


def test_non_positive_prediction_never_passes_a_threshold():
    gt = torch.ones(1, 1, 2)
    pred = torch.tensor([[[-1.0, 0.0]]])
    metric = DepthMetrics("transcg")
    metric.update(pred, gt, torch.ones(1, 1, 2, dtype=torch.bool))
    got = figures(metric)
    assert got["delta_1.25"] == 0.0
    assert got["mae"] == pytest.approx(1.5)


def test_merged_halves_equal_one_metric_on_everything():
    generator = torch.Generator().manual_seed(2)
    gt = torch.rand(6, 1, 20, 30, generator=generator) * 1.3 + 0.25
    pred = gt * (1 + 0.2 * torch.randn(6, 1, 20, 30, generator=generator))
    mask = torch.rand(6, 1, 20, 30, generator=generator) > 0.7
    mask[4] = False  # one skipped image, on the second half
    whole = DepthMetrics("tdcnet")
    whole.update(pred, gt, mask)
    first, second = DepthMetrics("tdcnet"), DepthMetrics("tdcnet")
    first.update(pred[:3], gt[:3], mask[:3])
    second.update(pred[3:], gt[3:], mask[3:])
    first.merge_state(second)
    expected, got = whole.compute(), first.compute()
    assert int(got["skipped"]) == 1 and int(got["num_images"]) == 5
    for key in expected:
        torch.testing.assert_close(got[key], expected[key], rtol=1e-6, atol=0)


def test_channel_dimension_is_optional():
    with_channel, without = DepthMetrics("transcg"), DepthMetrics("transcg")
    with_channel.update(batch(HAND_PRED), batch(HAND_GT), batch(HAND_MASK))
    without.update(HAND_PRED[None], HAND_GT[None], HAND_MASK[None])
    assert figures(with_channel) == figures(without)


def test_bad_arguments_raise_clear_errors():
    with pytest.raises(UserInputError, match="unknown protocol 'nyu'.*tdcnet, transcg"):
        DepthMetrics("nyu")
    with pytest.raises(UserInputError, match="depth_min < depth_max"):
        DepthMetrics(depth_min=1.5, depth_max=0.3)
    metric = DepthMetrics("transcg")
    with pytest.raises(ValueError, match="same batch and image size"):
        metric.update(batch(HAND_PRED), batch(HAND_GT), torch.ones(1, 1, 3, 4, dtype=torch.bool))
    with pytest.raises(ValueError, match=r"\(B, 1, H, W\) or \(B, H, W\)"):
        metric.update(HAND_PRED, HAND_GT, HAND_MASK)
    with pytest.raises(ValueError, match="mask must be a bool tensor"):
        metric.update(batch(HAND_PRED), batch(HAND_GT), batch(HAND_MASK.float()))
    nan_pred = HAND_PRED.clone()
    nan_pred[2, 2] = NAN
    with pytest.raises(ValueError, match="prediction contains NaN"):
        metric.update(batch(nan_pred), batch(HAND_GT), batch(HAND_MASK))
    with pytest.raises(UserInputError, match="no image had an evaluated pixel"):
        metric.compute()


def test_raw_depth_of_real_cleargrasp_frame_has_real_error(cleargrasp_sample):
    stem = cleargrasp_sample / "real-val" / "d435" / "000000080-"

    def read_depth(suffix: str) -> torch.Tensor:
        depth = OpenEXR.File(str(stem) + suffix).channels()["RGB"].pixels[..., 0]
        return torch.from_numpy(depth.astype(np.float32))[None, None]

    raw = read_depth("transparent-depth-img.exr")
    gt = read_depth("opaque-depth-img.exr")
    mask_png = cv2.imread(str(stem) + "mask.png", cv2.IMREAD_GRAYSCALE)  # 0 / 255
    mask = torch.from_numpy(mask_png > 0)[None, None]
    assert raw.shape == gt.shape == mask.shape == (1, 1, 720, 1280)
    for protocol in ("tdcnet", "transcg"):
        metric = DepthMetrics(protocol)
        metric.update(raw, gt, mask)
        got = figures(metric)
        assert got["num_images"] == 1 and got["skipped"] == 0
        assert 0.1 < got["rmse"] < 1.0
        assert 5.0 < got["delta_1.05"] < 50.0
        assert got["delta_1.05"] < got["delta_1.10"] < got["delta_1.25"] < 90.0
        perfect = DepthMetrics(protocol)
        perfect.update(torch.nan_to_num(gt, nan=1.0), gt, mask)
        assert figures(perfect)["rmse"] == 0.0
        assert figures(perfect)["delta_1.05"] == pytest.approx(100.0)
