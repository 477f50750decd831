"""The default model's output design (SensorMergeNet) and the working size of camera frames."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from htmnet.inference import DepthCompleter, working_size
from htmnet.models.sensor_merge import SensorMergeNet, fill_holes, median_valid_depth


class Constant(nn.Module):
    """A stand-in network: the factor ``value`` everywhere (1 = the untrained HTMNet head)."""

    def __init__(self, value: float = 1.0) -> None:
        super().__init__()
        self.value = value
        self.seen = None

    def forward(self, rgb, depth, mask=None):
        self.seen = depth
        return torch.full_like(depth, self.value)


def test_median_of_the_valid_readings_per_map():
    depth = torch.tensor([[0.0, 2.0, 0.0, 4.0, 3.0], [0.0, 0.0, 0.0, 0.0, 0.0]]).view(2, 1, 1, 5)
    # map 0: readings 2, 3, 4 -> 3; map 1 has none -> 1
    assert median_valid_depth(depth).flatten().tolist() == [3.0, 1.0]
    even = torch.tensor([1.0, 0.0, 5.0, 2.0, 9.0]).view(1, 1, 1, 5)
    assert median_valid_depth(even).item() == 2.0  # lower median of 1, 2, 5, 9


def test_fill_holes_keeps_readings_and_fills_from_the_neighbours():
    depth = torch.full((1, 1, 8, 8), 2.0)
    depth[..., 2:5, 3:6] = 0
    filled = fill_holes(depth)
    assert torch.equal(filled, torch.full_like(depth, 2.0))
    ramp = torch.arange(16.0).repeat(16, 1).view(1, 1, 16, 16) + 1
    holed = ramp.clone()
    holed[..., 6:9, 6:9] = 0
    filled = fill_holes(holed)
    assert torch.equal(filled[holed > 0], ramp[holed > 0])
    hole = holed == 0
    # the fill is a local mean of the readings around the hole: within the hole's value span
    assert (filled[hole] >= 4).all() and (filled[hole] <= 12).all()
    assert torch.equal(fill_holes(torch.zeros(1, 1, 4, 4)), torch.zeros(1, 1, 4, 4))


def test_untrained_design_returns_the_filled_reading_and_is_scale_free():
    inner = Constant(1.0)
    net = SensorMergeNet(inner)
    depth = torch.rand(2, 1, 16, 20) + 0.5
    depth[:, :, 4:8, 5:9] = 0
    rgb = torch.rand(2, 3, 16, 20)
    out = net(rgb, depth)
    valid = depth > 0
    assert torch.equal(out[valid], depth[valid])
    assert (out[~valid] > 0.5).all()
    # the network sees depth over its per-map median: the same for the scene at 3x the range
    seen = inner.seen.clone()
    far = net(rgb, 3 * depth)
    assert torch.allclose(inner.seen, seen, atol=1e-6)
    assert torch.allclose(far, 3 * out, rtol=1e-5)


def test_readings_kept_only_where_the_completion_agrees_within_tolerance():
    net = SensorMergeNet(Constant(), tolerance_m=0.01, tolerance_rel=0.01)
    completed = torch.tensor([1.000, 1.000, 1.000, 1.000]).view(1, 1, 1, 4)
    reading = torch.tensor([1.015, 1.025, 0.0, 0.97]).view(1, 1, 1, 4)
    # tolerance 0.01 + 0.01 * reading: ~0.020 -> kept, 0.025 off -> completion, hole, 0.03 off
    merged = net.merge_reading(completed, reading).flatten().tolist()
    assert merged == pytest.approx([1.015, 1.0, 1.0, 1.0])


def test_a_factor_pulls_glass_read_through_forward():
    net = SensorMergeNet(Constant(0.9))
    depth = torch.full((1, 1, 8, 8), 1.0)
    out = net(torch.rand(1, 3, 8, 8), depth)
    assert torch.allclose(out, torch.full_like(out, 0.9))


@pytest.mark.parametrize(
    "frame, aspect, expected",
    [((720, 1280), "keep", (96, 176)), ((480, 640), "keep", (96, 128)), ((720, 1280), "stretch", (96, 128)),
     ((1080, 1920), "keep", (96, 176)), ((30, 40), "keep", (96, 128))],
)
def test_working_size_keeps_the_aspect_by_the_short_side(frame, aspect, expected):
    assert working_size(frame, (96, 128), aspect) == expected


def test_completer_returns_the_native_readings_where_they_are_trusted():
    completer = DepthCompleter(SensorMergeNet(Constant()), (48, 64), 0.1, 6.0, aspect="keep")
    rng = np.random.default_rng(0)
    # a 16:9 frame of a slanted wall from 0.5 m to 2.5 m (beyond the old 1.5 m range), 1 mm noise
    depth = np.tile(np.linspace(0.5, 2.5, 160, dtype=np.float32), (90, 1)) + rng.normal(0, 1e-3, (90, 160)).astype(np.float32)
    depth[30:50, 60:90] = 0
    rgb = rng.integers(0, 255, (90, 160, 3), dtype=np.uint8)
    out = completer.complete(rgb, depth)
    assert out.shape == (90, 160)
    read = depth > 0
    # the completion (the filled reading at 48x85 -> 48x80, resized back) agrees with the
    # readings, so they come back bit-exact at the native size; the hole is filled in between
    assert np.mean(out[read] == depth[read]) > 0.98
    hole = out[30:50, 60:90]
    assert (hole > depth[30:50, 59].min() - 0.05).all() and (hole < depth[30:50, 90].max() + 0.05).all()
