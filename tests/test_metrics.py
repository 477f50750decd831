"""DepthMetrics against hand computations, OpenCV's nearest resize and real ClearGrasp frames."""
from __future__ import annotations

import math

import cv2
import numpy as np
import OpenEXR
import pytest
import torch

from htmnet.core.errors import UserInputError
from htmnet.train.metrics import DepthMetrics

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


@pytest.mark.parametrize("protocol", ["tdcnet", "transcg"])
def test_relative_error_and_ratio_divide_by_gt_plus_1e8(protocol):
    # gt 0.01 m (the smallest valid value), pred 0.03: |e| / gt = 2, slightly less with gt + 1e-8.
    # pred 0.010500001 passes delta_1.05 only because the ratio divides by gt + 1e-8.
    gt = torch.full((1, 144, 256), 0.01, dtype=torch.float64)
    mask = torch.ones(1, 144, 256, dtype=torch.bool)
    metric = DepthMetrics(protocol, depth_min=0.0)
    metric.update(3 * gt, gt, mask)
    assert float(metric.compute()["rel"]) == pytest.approx(0.02 / (0.01 + 1e-8), rel=1e-7)
    assert float(metric.compute()["rel"]) != pytest.approx(2.0, rel=1e-7)
    metric = DepthMetrics(protocol, depth_min=0.0)
    metric.update(torch.full_like(gt, 0.010500001), gt, mask)
    assert float(metric.compute()["delta_1.05"]) == 100.0


# One 2x3 image with ground-truth holes, everything masked, depth range [0, 10] m (ClearGrasp's):
#   gt   1.0   0.0 (hole)   0.5          pred 1.04  0.7  0.45
#   gt   0.005 (< 0.01)  NaN   2.0       pred 0.3   0.5  2.6
# M_b = {(0,0) e 0.04 rel 0.04 ratio 1.04; (0,2) e 0.05 rel 0.1 ratio 1.111; (1,2) e 0.6 rel 0.3
# ratio 1.3}: the hole and the 5 mm reading are left out (before the fix REL was inf).
HOLES_GT = torch.tensor([[1.0, 0.0, 0.5], [0.005, NAN, 2.0]], dtype=torch.float64)
HOLES_PRED = torch.tensor([[1.04, 0.7, 0.45], [0.3, 0.5, 2.6]], dtype=torch.float64)


@pytest.mark.parametrize("protocol", ["tdcnet", "transcg"])
def test_ground_truth_holes_are_never_evaluated_whatever_depth_min(protocol):
    metric = DepthMetrics(protocol, depth_min=0.0, depth_max=10.0)
    metric.update(batch(HOLES_PRED), batch(HOLES_GT), batch(torch.ones(2, 3, dtype=torch.bool)))
    got = figures(metric)
    # tdcnet: the nearest resize to 144x256 copies input column 0 to 86 output columns and
    # columns 1, 2 to 85 each, every row to 72 rows.
    weights = np.array([1, 1, 1]) if protocol == "transcg" else np.array([72 * 86, 72 * 85, 72 * 85])
    errors, rels = np.array([0.04, 0.05, 0.6]), np.array([0.04, 0.1, 0.3])
    assert got["num_pixels"] == weights.sum()
    assert got["mae"] == pytest.approx(np.average(errors, weights=weights), rel=1e-6)
    assert got["rmse"] == pytest.approx(math.sqrt(np.average(errors**2, weights=weights)), rel=1e-6)
    assert got["rel"] == pytest.approx(np.average(rels, weights=weights), rel=1e-6)
    assert got["delta_1.05"] == pytest.approx(100 * weights[0] / weights.sum(), rel=1e-6)
    assert got["delta_1.10"] == pytest.approx(100 * weights[0] / weights.sum(), rel=1e-6)
    assert got["delta_1.25"] == pytest.approx(100 * weights[:2].sum() / weights.sum(), rel=1e-6)


def official_masked_metrics(pred: np.ndarray, gt: np.ndarray, gt_mask: np.ndarray, eps: float) -> dict:
    """TransCG / TDCNet ``utils/metrics.py`` written out independently: zero mask gt >= 0.01
    (``data_preparation.py``), ``mask = gt_mask & zero_mask``, ratios over gt + 1e-8, per-image
    sums over the count (+ ``eps``: 1e-8 in TDCNet, none in TransCG), the mean over images."""
    valid = gt_mask & (gt >= 0.01)
    count = valid.sum(axis=(1, 2)) + eps
    error = np.abs(pred - gt)
    ratio = np.maximum(pred / (gt + 1e-8), gt / pred)
    out = {
        "rmse": np.sqrt((error**2 * valid).sum(axis=(1, 2)) / count).mean(),
        "mae": (error * valid).sum(axis=(1, 2)).__truediv__(count).mean(),
        "rel": ((error / (gt + 1e-8)) * valid).sum(axis=(1, 2)).__truediv__(count).mean(),
    }
    for t in (1.05, 1.10, 1.25):
        out[f"delta_{t:.2f}"] = 100 * (((ratio < t) & valid).sum(axis=(1, 2)) / count).mean()
    return out


@pytest.mark.parametrize("protocol", ["tdcnet", "transcg"])
def test_random_batch_with_holes_matches_the_official_code(protocol):
    generator = np.random.default_rng(3)
    gt = generator.uniform(0.3, 1.5, (4, 240, 320))
    gt[generator.random(gt.shape) < 0.15] = 0.0  # 15% holes
    pred = gt * (1 + 0.08 * generator.standard_normal(gt.shape)) + 0.5 * (gt == 0)
    mask = generator.random(gt.shape) > 0.3
    metric = DepthMetrics(protocol, depth_min=0.0, depth_max=10.0)
    metric.update(torch.from_numpy(pred), torch.from_numpy(gt), torch.from_numpy(mask))
    got = figures(metric)
    if protocol == "tdcnet":
        def resize(x):
            return np.stack([cv2.resize(im, (256, 144), interpolation=cv2.INTER_NEAREST) for im in x])

        pred, gt, mask = resize(pred), resize(gt), resize(mask.astype(np.uint8)) > 0
    expected = official_masked_metrics(pred, gt, mask, 1e-8 if protocol == "tdcnet" else 0.0)
    for key, value in expected.items():
        assert got[key] == pytest.approx(value, rel=1e-5), key
    assert got["delta_1.25"] > 95.0  # with the 15% holes counted as failures it would be about 84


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
    with pytest.raises(UserInputError, match="no image had an evaluated pixel"):
        metric.compute()
    metric.update(batch(nan_pred), batch(HAND_GT), batch(HAND_MASK))
    with pytest.raises(ValueError, match=r"prediction of 1 image\(s\) contains NaN"):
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


@pytest.mark.parametrize("protocol", ["tdcnet", "transcg"])
def test_raw_depth_of_real_cleargrasp_frames_with_cleargrasp_range(cleargrasp_sample, protocol):
    # data=cleargrasp evaluates with depth_min 0: the raw D435 depth has holes (0) on the glass and
    # the ground truth has holes (0 or NaN). REL must stay finite and the figures must equal the
    # official formula computed here independently in numpy.
    folder = cleargrasp_sample / "real-val" / "d435"
    stems = sorted(path.name[: -len("mask.png")] for path in folder.glob("*-mask.png"))
    assert len(stems) >= 2

    def read_depth(stem: str, suffix: str) -> np.ndarray:
        return OpenEXR.File(str(folder / (stem + suffix))).channels()["RGB"].pixels[..., 0].astype(np.float64)

    raw = np.stack([read_depth(stem, "transparent-depth-img.exr") for stem in stems])
    gt = np.stack([read_depth(stem, "opaque-depth-img.exr") for stem in stems])
    mask = np.stack([cv2.imread(str(folder / (stem + "mask.png")), cv2.IMREAD_GRAYSCALE) > 0 for stem in stems])
    assert ((gt < 0.01) & mask).any(), "the real frames are expected to hold ground-truth holes on the mask"
    metric = DepthMetrics(protocol, depth_min=0.0, depth_max=10.0)
    metric.update(torch.from_numpy(raw), torch.from_numpy(gt), torch.from_numpy(mask))
    got = figures(metric)
    assert math.isfinite(got["rel"]) and got["num_images"] == len(stems)
    gt = np.nan_to_num(gt, nan=0.0)
    if protocol == "tdcnet":
        def resize(x):
            return np.stack([cv2.resize(im, (256, 144), interpolation=cv2.INTER_NEAREST) for im in x])

        raw, gt, mask = resize(raw), resize(gt), resize(mask.astype(np.uint8)) > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        expected = official_masked_metrics(raw, gt, mask, 1e-8 if protocol == "tdcnet" else 0.0)
    for key, value in expected.items():
        assert got[key] == pytest.approx(value, rel=1e-5), key
