"""The trust's calibration: reliability bins, the expected calibration error and the diagram, by hand."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from htmnet.app.trust_calibration import format_reliability, frame_trust, reliability, reliability_diagram
from tests.test_sensor_merge import constant_trust_completer


def hand_case():
    trust = np.array([0.05, 0.15, 0.15, 0.95, 0.95, 0.95, 0.95, 1.0])
    right = np.array([False, True, False, True, True, True, False, True])
    return trust, right


def test_reliability_bins_by_hand():
    table = reliability(*hand_case(), bins=10)
    np.testing.assert_allclose(table.edges, np.linspace(0, 1, 11))
    assert table.count.tolist() == [1, 2, 0, 0, 0, 0, 0, 0, 0, 5]  # t = 1.0 falls in the last bin
    assert table.mean_trust[0] == pytest.approx(0.05) and table.share_right[0] == 0.0
    assert table.mean_trust[1] == pytest.approx(0.15) and table.share_right[1] == pytest.approx(0.5)
    assert table.mean_trust[9] == pytest.approx((4 * 0.95 + 1.0) / 5) and table.share_right[9] == pytest.approx(0.8)
    assert all(math.isnan(table.mean_trust[i]) and math.isnan(table.share_right[i]) for i in range(2, 9))
    # (1 |0 - 0.05| + 2 |0.5 - 0.15| + 5 |0.8 - 0.96|) / 8
    assert table.expected_calibration_error == pytest.approx((0.05 + 0.7 + 0.8) / 8)


def test_a_calibrated_trust_has_no_calibration_error_and_an_empty_one_is_nan():
    trust = np.repeat([0.25, 0.75], 4)
    right = np.array([True, False, False, False, True, True, True, False])  # 1 in 4 and 3 in 4 right
    assert reliability(trust, right, bins=2).expected_calibration_error == pytest.approx(0.0)
    assert math.isnan(reliability(np.zeros(0), np.zeros(0, bool)).expected_calibration_error)
    with pytest.raises(ValueError, match="trust has 2 values but right has 3"):
        reliability(np.zeros(2), np.zeros(3, bool))


def test_format_and_diagram(tmp_path):
    table = reliability(*hand_case(), bins=10)
    text = format_reliability("hand", table)
    assert text.splitlines()[0] == "hand: 8 judged readings, expected calibration error 0.194"
    assert text.splitlines()[3:] == ["| 0.0-0.1 | 1 | 0.050 | 0.000 |", "| 0.1-0.2 | 2 | 0.150 | 0.500 |",
                                     "| 0.9-1.0 | 5 | 0.960 | 0.800 |"]
    path = reliability_diagram({"hand": table, "again": table}, tmp_path / "figures" / "reliability.png", "title")
    image = cv2.imread(str(path))
    assert image is not None and image.shape[1] > image.shape[0] > 100  # two panels side by side
    assert sorted(p.name for p in path.parent.iterdir()) == ["reliability.png"]  # no temporary file left


def test_frame_trust_judges_the_readings_inside_the_range_with_ground_truth():
    completer = constant_trust_completer(2.0)  # trust sigmoid(2) = 0.881 everywhere
    gt = np.full((48, 64), 1.0, np.float32)
    raw = gt.copy()
    raw[:10, :10] += 0.03  # 100 readings 3 cm behind: wrong (tolerance 1 cm at 1 m)
    raw[10, :8] = 0  # 8 without a reading
    raw[11, :5] = 9.0  # 5 beyond the range: passed through with trust 1, not judged
    gt[12, :4] = 0  # 4 without ground truth
    trust, right, judged = frame_trust(completer, 0.01, np.zeros((48, 64, 3), np.uint8), raw, gt)
    assert judged.sum() == 48 * 64 - 8 - 5 - 4 and right[judged].sum() == judged.sum() - 100
    np.testing.assert_allclose(trust[judged], 1 / (1 + np.exp(-2.0)), rtol=1e-5)
    assert (trust[11, :5] == 1.0).all() and (trust[10, :8] == 0.0).all()
    table = reliability(trust[judged], right[judged])
    assert table.count[8] == judged.sum() and table.share_right[8] == pytest.approx(1 - 100 / judged.sum())
