"""Real-frame evaluation at native resolution (``eval.py native=true``)."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

import htmnet
from htmnet.app.real_eval import (
    PLASTIC_READ_BEHIND_M,
    best_select_output,
    evaluate_frames,
    format_runs_table,
    frame_figures,
    kept_bar_met,
    plastic_frames,
    read_as_plastic,
)
from htmnet.core.errors import UserInputError
from htmnet.data.io import read_exr_depth, read_mask, read_rgb
from tests.test_training import run


def test_frame_figures_by_hand():
    gt = np.array([[1.0, 2.0, 0.0], [1.0, 1.0, 1.0]], np.float32)
    mask = np.array([[True, True, True], [False, False, False]])
    raw = np.array([[0.0, 2.5, 1.0], [1.0, 0.0, 1.2]], np.float32)
    pred = np.array([[1.1, 1.8, 5.0], [1.0, 3.0, 1.1]], np.float32)
    figures = frame_figures(pred, gt, mask, raw)
    # on the mask with gt > 0: errors 0.1 and -0.2 (the third pixel has no ground truth)
    assert figures["rmse"] == pytest.approx(np.sqrt((0.01 + 0.04) / 2))
    assert figures["mae"] == pytest.approx(0.15)
    assert figures["rel"] == pytest.approx((0.1 / 1 + 0.2 / 2) / 2)
    # off the mask where the sensor read: pixels (1, 0) and (1, 2), errors 0 and 0.1
    assert figures["kept_rmse"] == pytest.approx(np.sqrt(0.01 / 2))
    # the same two readings against themselves: changed by 0 and -0.1 m, one of two within 1 cm
    assert figures["kept_change"] == pytest.approx(np.sqrt(0.01 / 2)) and figures["kept_1cm"] == 0.5
    near = frame_figures(np.where(mask, pred, raw + np.float32(0.009)), gt, mask, raw)
    assert near["kept_change"] == pytest.approx(0.009, rel=1e-4) and near["kept_1cm"] == 1.0
    assert frame_figures(np.where(mask, pred, raw + np.float32(0.011)), gt, mask, raw)["kept_1cm"] == 0.0
    empty = frame_figures(pred, gt, np.zeros_like(mask), raw)
    assert np.isnan(empty["rmse"]) and not np.isnan(empty["kept_rmse"])


def test_best_select_output_takes_the_nearer_of_reading_and_completion():
    # per pixel: the reading nearer (0.98 vs 0.5 at gt 1), the completion nearer (1.2 vs 0.5 at gt 0.6),
    # a tie (the reading), a hole (the completion), no ground truth (the reading, unjudged)
    gt = np.array([1.0, 0.6, 1.0, 1.0, 0.0], np.float32)
    raw = np.array([0.98, 1.2, 1.25, 0.0, 2.0], np.float32)
    completion = np.array([0.5, 0.5, 0.75, 0.9, 0.5], np.float32)
    assert best_select_output(completion, raw, gt).tolist() == pytest.approx([0.98, 0.5, 1.25, 0.9, 2.0])


def _two_object_frame():
    """A 96x128 frame: a table at 1 m read everywhere, two objects at 0.8 and 0.9 m whose readings
    are the table behind them, one pixel of the first without ground truth."""
    gt = np.ones((96, 128), np.float32)
    mask = np.zeros_like(gt, bool)
    mask[10:40, 10:50], mask[50:90, 70:120] = True, True
    gt[10:40, 10:50], gt[50:90, 70:120] = 0.8, 0.9
    gt[12, 12] = 0.0
    return np.ones_like(gt), gt, mask


def test_read_as_plastic_reads_each_object_a_few_centimetres_behind_with_holes():
    raw, gt, mask = _two_object_frame()
    plastic = read_as_plastic(raw, gt, mask, np.random.default_rng(0))
    assert plastic.dtype == np.float32 and plastic.shape == raw.shape
    assert np.array_equal(plastic[~mask], raw[~mask])  # off the objects: the frame's readings
    assert plastic[12, 12] == 0.0  # no ground truth, no reading
    low, high = PLASTIC_READ_BEHIND_M
    for piece in (np.s_[10:40, 10:50], np.s_[50:90, 70:120]):
        read = plastic[piece] > 0
        assert 0 < read.mean() < 1  # holes and readings on each piece
        behind = plastic[piece][read] - gt[piece][read]
        # 0.6-1.4 x a distance drawn in 0.5-3 cm, noise of at most 5 mm x 0.9^2 at 4 sigma and the millimetre
        assert behind.min() >= 0.6 * low - 0.02 and behind.max() <= 1.4 * high + 0.02
        assert 0.6 * low <= np.median(behind) <= 1.4 * high
        assert np.allclose(plastic[piece][read] * 1000, np.round(plastic[piece][read] * 1000), atol=1e-3)
    assert np.array_equal(plastic, read_as_plastic(raw, gt, mask, np.random.default_rng(0)))
    # one object over the whole frame: the share of holes follows the share drawn (12-60%), which
    # a smooth field's values, clustered round one half, undershoot
    whole = np.ones_like(mask)
    holes = [np.mean(read_as_plastic(raw, gt, whole, np.random.default_rng(seed)) == 0) for seed in range(20)]
    assert 0 < min(holes) and max(holes) < 0.65 and 0.1 < np.mean(holes) < 0.4
    assert not np.array_equal(plastic, read_as_plastic(raw, gt, mask, np.random.default_rng(1)))


def test_plastic_frames_redraw_the_stereo_frames_only_and_score_holes_filled():
    raw, gt, mask = _two_object_frame()
    rgb = np.zeros((*raw.shape, 3), np.uint8)
    frames = [("cleargrasp/a", rgb, raw, gt, mask), ("clearpose/b", rgb, raw, gt, mask)]
    plastic = plastic_frames(frames, seed=3)
    assert [frame[0] for frame in plastic] == ["cleargrasp/a+plastic"]
    assert np.array_equal(plastic[0][2], plastic_frames(frames, seed=3)[0][2])
    record = evaluate_frames(None, plastic, holes_filled=True)[0]["figures"]
    # the holes filled from readings 0.3-4.2 cm behind: far better than inpainting the table
    # into the whole mask (10-20 cm off), no better than the readings' own offset allows
    assert record["holes filled"]["mae"] < 0.05 < 0.1 < record["inpaint"]["mae"]
    assert record["holes filled"]["mae"] >= 0.6 * PLASTIC_READ_BEHIND_M[0] - 0.002
    assert record["holes filled"]["kept_1cm"] == 1.0


@pytest.mark.slow
def test_native_eval_on_the_real_cleargrasp_frames(smoke_checkpoint: Path, cleargrasp_sample: Path, tmp_path: Path):
    result = run("eval.py", "data=cleargrasp", f"data.root={cleargrasp_sample}", "data.split=real-val",
                 "data.val_split=real-val", f"ckpt_path={smoke_checkpoint}", "native=true", f"hydra.run.dir={tmp_path}")
    assert "| frame | method | RMSE | MAE | REL | kept RMSE | kept change | kept within 1 cm |" in result.stdout
    completer = htmnet.load(smoke_checkpoint)
    record = json.loads((tmp_path / "real_frames.json").read_text())
    assert [f["name"] for f in record["frames"]] == [f"real-val/d435/{n:09d}" for n in (80, 123, 130)]
    folder = cleargrasp_sample / "real-val" / "d435"
    for frame in record["frames"]:
        stem = folder / frame["name"].rsplit("/", 1)[1]
        raw = read_exr_depth(f"{stem}-transparent-depth-img.exr")
        gt = read_exr_depth(f"{stem}-opaque-depth-img.exr")
        mask = read_mask(f"{stem}-mask.png")
        assert frame["size"] == [720, 1280] == list(raw.shape)
        raw = np.where(np.isfinite(raw) & (raw > 0), raw, 0).astype(np.float32)
        gt = np.where(np.isfinite(gt) & (gt > 0), gt, 0)
        scored = mask & (gt > 0)
        holes = ((raw == 0) | mask).astype(np.uint8)
        inpainted = cv2.inpaint(raw * 1000, holes, 5, cv2.INPAINT_TELEA) / 1000
        inpainted = np.where(holes > 0, inpainted, raw)
        for method, pred in (("raw", raw), ("inpaint", inpainted)):
            error = (pred - gt)[scored].astype(np.float64)
            figures = frame["figures"][method]
            assert figures["rmse"] == pytest.approx(np.sqrt(np.mean(error**2)), rel=1e-5)
            assert figures["mae"] == pytest.approx(np.mean(np.abs(error)), rel=1e-5)
        kept = ~mask & (raw > 0) & (gt > 0)
        assert frame["figures"]["raw"]["kept_rmse"] == pytest.approx(np.sqrt(np.mean((raw - gt)[kept] ** 2)), rel=1e-5)
        # the kept readings: the valid readings off the objects, against themselves
        readings = ~mask & (raw > 0)
        for method in ("raw", "inpaint"):  # both return them untouched
            assert frame["figures"][method]["kept_change"] == 0.0 and frame["figures"][method]["kept_1cm"] == 1.0
        # the model's completion, as the API gives it, scored on the same pixels at the same (native) size
        change = (completer.complete(read_rgb(f"{stem}-transparent-rgb-img.jpg"), raw) - raw)[readings].astype(
            np.float64
        )
        model = frame["figures"]["model"]
        assert model["kept_change"] == pytest.approx(np.sqrt(np.mean(change**2)), rel=1e-4)
        assert model["kept_1cm"] == pytest.approx(np.mean(np.abs(change) <= 0.01), abs=1e-4)
        assert np.isfinite(model["rmse"]) and np.isfinite(model["kept_rmse"])
    means = record["mean"]
    assert means["raw"]["rmse"] == pytest.approx(np.mean([f["figures"]["raw"]["rmse"] for f in record["frames"]]))
    # ClearGrasp's raw depth on glass is mostly holes: inpainting beats it by far
    assert means["inpaint"]["rmse"] < 0.5 * means["raw"]["rmse"]


def _run_records(frames: dict[str, tuple[float, float, float, float]], raw_kept_rmse: float = 0.002) -> list[dict]:
    """Records as evaluate_frames writes them: per frame the model's (rmse, mae, kept_rmse, kept_1cm)."""
    return [
        {"name": name, "size": [4, 4], "figures": {
            "raw": {"rmse": 0.3, "mae": 0.2, "rel": 0.3, "kept_rmse": raw_kept_rmse, "kept_change": 0.0,
                    "kept_1cm": 1.0},
            "model": {"rmse": rmse, "mae": mae, "rel": 0.1, "kept_rmse": kept_rmse, "kept_change": 0.0,
                      "kept_1cm": kept},
        }}
        for name, (rmse, mae, kept_rmse, kept) in frames.items()
    ]


def test_kept_bar_needs_95_percent_kept_and_a_kept_rmse_within_1_cm_of_the_readings_on_every_frame():
    good = {"a": (0.05, 0.04, 0.011, 0.95), "b": (0.02, 0.01, 0.003, 0.99)}
    assert kept_bar_met(_run_records(good))  # 11 mm against the reading's 2 mm: 1 cm above it at most
    assert not kept_bar_met(_run_records({**good, "b": (0.02, 0.01, 0.003, 0.949)}))
    assert not kept_bar_met(_run_records({**good, "a": (0.05, 0.04, 0.0121, 0.99)}))
    assert kept_bar_met(_run_records({**good, "a": (0.05, 0.04, 0.0121, 0.99)}, raw_kept_rmse=0.003))


def test_runs_table_gives_each_run_its_means_and_the_mean_and_range_over_runs():
    runs = {
        "seed42": _run_records({"a": (0.050, 0.040, 0.005, 0.96), "b": (0.030, 0.020, 0.004, 0.99)}),
        "seed43": _run_records({"a": (0.060, 0.050, 0.005, 0.94), "b": (0.020, 0.010, 0.004, 0.98)}),
    }
    lines = format_runs_table(runs).splitlines()
    assert lines[0] == "| run | mean RMSE / MAE (mm) | a | b | least kept within 1 cm | kept bar |"
    assert lines[2] == "| seed42 | 40.0 / 30.0 | 0.0500 / 0.0400 | 0.0300 / 0.0200 | 96.0% | met |"
    assert lines[3] == "| seed43 | 40.0 / 30.0 | 0.0600 / 0.0500 | 0.0200 / 0.0100 | 94.0% | missed |"
    assert lines[4] == "| mean of 2 | 40.0 / 30.0 | 0.0550 / 0.0450 | 0.0250 / 0.0150 | 95.0% | |"
    assert lines[5] == "| least | 40.0 / 30.0 | 0.0500 / 0.0400 | 0.0200 / 0.0100 | 94.0% | |"
    assert lines[6] == "| largest | 40.0 / 30.0 | 0.0600 / 0.0500 | 0.0300 / 0.0200 | 96.0% | |"
    assert len(lines) == 7
    single = format_runs_table({"seed42": runs["seed42"]}).splitlines()
    assert single[-1].startswith("| mean of 1 | 40.0 / 30.0 |") and len(single) == 4
    with pytest.raises(UserInputError, match="seed44 was scored on other frames"):
        format_runs_table({**runs, "seed44": runs["seed42"][:1]})
