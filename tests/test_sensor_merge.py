"""The default model's output design (SensorMergeNet) and the working size of camera frames."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from htmnet.app.real_eval import evaluate_frames
from htmnet.core.errors import ArgumentError, UserInputError
from htmnet.data.preprocess import valid_depth, working_size
from htmnet.infer.completer import DepthCompleter, blend_reading, select_reading
from htmnet.models.sensor_merge import (
    MergedDepth,
    SensorMergeNet,
    far_readings,
    far_readings_of_frame,
    fill_holes,
    gated_trust_logit,
    median_valid_depth,
    output_depth,
    valid_depth_quantile,
)
from htmnet.train.losses import DepthCompletionLoss
from htmnet.train.module import DepthCompletionModule


class Constant(nn.Module):
    """A stand-in network: the factor ``value`` everywhere (1 = the untrained HTMNet head); its
    ``head`` layer receives the features the trust head reads (here: whether a reading exists,
    and a per-pixel ``cue`` the test sets)."""

    def __init__(self, value: float = 1.0) -> None:
        super().__init__()
        self.value = value
        self.seen = None
        self.cue = None
        self.head = nn.Identity()

    def forward(self, rgb, depth, mask=None):
        self.seen = depth
        cue = torch.zeros_like(depth) if self.cue is None else self.cue
        self.head(torch.cat([(depth > 0).float(), cue], dim=1))
        return torch.full_like(depth, self.value)


def merge_net(value: float = 1.0, object_gate: bool = False, **settings) -> SensorMergeNet:
    return SensorMergeNet(Constant(value), feature_layer="head", feature_channels=2, object_gate=object_gate,
                          **settings)


def gated_net(reading_logit: float, object_weights: tuple[float, float], object_bias: float) -> SensorMergeNet:
    """``merge_net(0.9, object_gate=True)`` whose reading head says ``sigmoid(reading_logit)`` everywhere and
    whose object head's logit is ``w0 * has_reading + w1 * cue + object_bias`` (centre taps only)."""
    net = merge_net(0.9, object_gate=True)
    with torch.no_grad():
        net.confidence.weight.zero_()
        net.confidence.bias.fill_(reading_logit)
        net.object_head.weight.zero_()
        net.object_head.weight[0, :, 1, 1] = torch.tensor(object_weights)
        net.object_head.bias.fill_(object_bias)
    return net


def test_a_feature_layer_the_network_lacks_is_named_by_its_argument():
    # train.py names the key model.feature_layer (test_config.py)
    with pytest.raises(ArgumentError, match=r"^SensorMergeNet: feature_layer='neck' is not a layer of Constant"):
        SensorMergeNet(Constant(), feature_layer="neck", feature_channels=2)


def constant_trust_completer(logit: float) -> DepthCompleter:
    """A 48x64 completer (aspect kept, 0.1-6 m) of ``merge_net(1.0)`` whose trust is ``sigmoid(logit)`` everywhere."""
    net = merge_net(1.0)
    with torch.no_grad():
        net.confidence.weight.zero_()
        net.confidence.bias.fill_(logit)
    return DepthCompleter(net, (48, 64), 0.1, 6.0, aspect="keep")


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
    net = merge_net(1.0)
    inner = net.net
    depth = torch.rand(2, 1, 16, 20) + 0.5
    depth[:, :, 4:8, 5:9] = 0
    rgb = torch.rand(2, 3, 16, 20)
    out = net(rgb, depth).depth
    valid = depth > 0
    # factor 1: the completion is the reading itself, so any trust blends it with itself
    assert torch.allclose(out[valid], depth[valid], atol=1e-6)
    assert (out[~valid] > 0.5).all()
    # the network sees depth over its per-map median: the same for the scene at 3x the range
    seen = inner.seen.clone()
    far = net(rgb, 3 * depth).depth
    assert torch.allclose(inner.seen, seen, atol=1e-6)
    assert torch.allclose(far, 3 * out, rtol=1e-5)


def test_merge_blends_the_reading_by_its_trust_and_fills_holes_with_the_completion():
    completed = torch.tensor([2.0, 2.0, 2.0]).view(1, 1, 1, 3)
    trust = torch.tensor([0.75, 0.0, 0.9]).view(1, 1, 1, 3)
    reading = torch.tensor([1.0, 1.0, 0.0]).view(1, 1, 1, 3)
    assert SensorMergeNet.merge_reading(completed, trust, reading).flatten().tolist() == pytest.approx([1.25, 2.0, 2.0])


def test_select_returns_the_reading_where_it_is_more_likely_right_and_training_always_blends():
    completed = torch.tensor([2.0, 2.0, 2.0, 2.0]).view(1, 1, 1, 4)
    trust = torch.tensor([0.75, 0.5, 0.9, 0.2]).view(1, 1, 1, 4)
    reading = torch.tensor([1.0, 1.0, 0.0, 1.0]).view(1, 1, 1, 4)
    assert SensorMergeNet.select_reading(completed, trust, reading).flatten().tolist() == [1.0, 2.0, 2.0, 2.0]
    net = merge_net(1.0)
    net.merge = "select"
    assert net.eval().merged(completed, trust, reading).flatten().tolist() == [1.0, 2.0, 2.0, 2.0]
    assert net.train().merged(completed, trust, reading).flatten().tolist() == pytest.approx([1.25, 1.5, 2.0, 1.8])


def test_an_unknown_merge_rule_is_refused_by_name():
    with pytest.raises(ArgumentError, match="merge must be one of blend, select, got 'mean'"):
        SensorMergeNet(Constant(1.0), feature_layer="head", feature_channels=2, merge="mean")
    with pytest.raises(ArgumentError, match="merge must be one of blend, select"):
        DepthCompleter(merge_net(1.0), (48, 64), 0.1, 6.0, merge="median")


def test_depth_loss_alone_teaches_trust_in_good_readings_and_distrust_in_glass():
    torch.manual_seed(0)
    net = merge_net(1.0)
    gt = torch.full((4, 1, 8, 8), 1.0)
    glass = torch.zeros_like(gt, dtype=torch.bool)
    glass[..., 2:6, 2:6] = True
    raw = torch.where(glass, gt + 0.2, gt)  # the sensor reads the table 20 cm behind the glass
    net.net.cue = glass.float()  # what the network's features would tell about the glass
    net.net.value = 1.0
    optimiser = torch.optim.Adam(net.confidence.parameters(), lr=0.1)
    for _ in range(100):
        optimiser.zero_grad()
        # a completion right on the glass and 5 cm off elsewhere
        completed, trust = net.completion_and_trust(torch.rand(4, 3, 8, 8), raw)
        completed = torch.where(glass, gt, completed + 0.05)
        loss = ((net.merge_reading(completed, trust, raw) - gt) ** 2).mean()
        loss.backward()
        optimiser.step()
    _, trust = net.completion_and_trust(torch.rand(4, 3, 8, 8), raw)
    # the 3x3 trust head sees the glass cue one pixel beyond the glass: judged off that ring
    near = torch.zeros_like(glass)
    near[..., 1:7, 1:7] = True
    assert (trust[~near] > 0.9).all() and (trust[glass] < 0.1).all()


def test_trust_term_teaches_full_trust_where_the_depth_loss_gives_no_signal():
    # ground truth built from the readings off the glass (as ClearPose's, data.gt_from_readings)
    # and a completion that agrees with them there: the blend's error does not depend on the
    # trust, so the depth loss alone leaves it where it starts; the trust term takes it to 1
    gt = torch.full((4, 1, 8, 8), 1.0)
    glass = torch.zeros_like(gt, dtype=torch.bool)
    glass[..., 2:6, 2:6] = True
    raw = torch.where(glass, gt + 0.2, gt)
    loss = DepthCompletionLoss(alpha=0.0, outside_weight=1.0, trust_weight=1.0)
    everywhere = torch.ones_like(glass)
    intrinsics = torch.eye(3).expand(4, 3, 3)
    trusts = {}
    for weight in (0.0, 1.0):
        torch.manual_seed(0)
        net = merge_net(1.0)
        net.net.cue = glass.float()
        loss.trust_weight = weight
        optimiser = torch.optim.Adam(net.confidence.parameters(), lr=0.2)
        for _ in range(40):
            optimiser.zero_grad()
            out = net(torch.rand(4, 3, 8, 8), raw)
            pred = torch.where(glass, gt, out.depth)  # the completion is right on the glass
            loss(pred, gt, everywhere, intrinsics, trust_logit=out.trust_logit, reading=raw)["loss"].backward()
            optimiser.step()
        trusts[weight] = net.completion_and_trust(torch.rand(4, 3, 8, 8), raw)[1]
    near = torch.zeros_like(glass)
    near[..., 1:7, 1:7] = True
    assert trusts[0.0][~near].max() < 0.9
    assert (trusts[1.0][~near] > 0.99).all() and (trusts[1.0][glass] < 0.1).all()


def test_forward_returns_the_blend_with_the_completion_and_trust_logits_the_loss_needs():
    net = merge_net(0.9)
    depth = torch.rand(2, 1, 8, 8) + 0.5
    depth[0, 0, 0, 0] = 0  # a hole: the completion there
    rgb = torch.rand(2, 3, 8, 8)
    out = net(rgb, depth)
    assert isinstance(out, MergedDepth)
    completed, trust = net.completion_and_trust(rgb, depth)
    assert torch.allclose(torch.sigmoid(out.trust_logit), trust)
    assert torch.allclose(out.completion, completed)
    assert torch.allclose(out.depth, torch.where(depth > 0, trust * depth + (1 - trust) * completed, completed))
    assert torch.isclose(out.depth[0, 0, 0, 0], completed[0, 0, 0, 0])
    assert output_depth(out) is out.depth and output_depth(depth) is depth
    assert not any(isinstance(value, torch.Tensor) for value in vars(net).values())  # no state kept between calls


def test_training_step_adds_the_trust_term_of_a_sensor_merge_network():
    torch.manual_seed(0)
    net = merge_net(1.0)
    module = DepthCompletionModule(net, DepthCompletionLoss(alpha=0.0, outside_weight=0.0, trust_weight=0.5))
    depth = torch.full((1, 1, 8, 8), 1.0)
    depth[..., :4] = 1.5  # half the readings 50 cm off the ground truth
    batch = {"rgb": torch.rand(1, 3, 8, 8), "depth": depth, "depth_gt": torch.ones(1, 1, 8, 8),
             "mask": torch.zeros(1, 1, 8, 8, dtype=torch.bool), "loss_mask": torch.zeros(1, 1, 8, 8, dtype=torch.bool),
             "intrinsics": torch.eye(3)[None]}
    parts = module._loss(module._predict(batch), batch)
    with torch.no_grad():
        logit = torch.logit(net.completion_and_trust(batch["rgb"], depth)[1])
    expected = torch.nn.functional.binary_cross_entropy_with_logits(logit, (depth == 1.0).float())
    assert float(parts["trust"]) == pytest.approx(float(expected), rel=1e-5)
    assert float(parts["loss"].detach()) == pytest.approx(0.5 * float(expected), rel=1e-5)



def test_training_step_scores_the_completion_under_the_readings_on_the_mask():
    # a completion of 0.9 everywhere (factor 0.9 on readings of 1.0); the object's ground truth
    # 0.8: the completion term is (0.9 - 0.8)^2 over the object pixels, whatever the trust
    net = merge_net(0.9)
    module = DepthCompletionModule(net, DepthCompletionLoss(alpha=0.0, outside_weight=0.0, trust_weight=0.0,
                                                            completion_weight=1.0))
    depth = torch.full((1, 1, 8, 8), 1.0)
    mask = torch.zeros(1, 1, 8, 8, dtype=torch.bool)
    mask[..., 2:6, 2:6] = True
    batch = {"rgb": torch.rand(1, 3, 8, 8), "depth": depth, "depth_gt": torch.where(mask, 0.8, 1.0),
             "mask": mask, "loss_mask": mask, "intrinsics": torch.eye(3)[None]}
    parts = module._loss(module._predict(batch), batch)
    assert float(parts["completion"]) == pytest.approx(0.01, rel=1e-5)


def test_a_factor_pulls_glass_read_through_forward():
    net = merge_net(0.9)
    depth = torch.full((1, 1, 8, 8), 1.0)
    completed, trust = net.completion_and_trust(torch.rand(1, 3, 8, 8), depth)
    assert torch.allclose(completed, torch.full_like(completed, 0.9))
    assert torch.allclose(net(torch.rand(1, 3, 8, 8), depth).depth, trust * 1.0 + (1 - trust) * 0.9)


@pytest.mark.parametrize("numpy_merge, network_merge", [(blend_reading, SensorMergeNet.merge_reading),
                                                        (select_reading, SensorMergeNet.select_reading)])
def test_numpy_merges_are_the_networks_bit_for_bit(numpy_merge, network_merge):
    # the completer merges at native resolution in numpy, in place; catches another order of the
    # float32 operations (e.g. completed + trust * (depth - completed), a few ulp apart), a merge
    # where the trust was zeroed for want of a reading, or >= 0.5 for > 0.5
    rng = np.random.default_rng(5)
    completed = rng.uniform(0.2, 3.0, (64, 96)).astype(np.float32)
    depth = rng.uniform(0.2, 3.0, (64, 96)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.3] = 0
    trust = np.where(depth > 0, rng.random(depth.shape, dtype=np.float32), np.float32(0))
    trust[:2] = np.where(depth[:2] > 0, np.float32(0.5), np.float32(0))
    expected = network_merge(torch.from_numpy(completed), torch.from_numpy(trust), torch.from_numpy(depth)).numpy()
    merged = numpy_merge(completed.copy(), trust, depth)
    assert merged.dtype == np.float32 and merged.tobytes() == expected.tobytes()
    assert not np.array_equal(merged, completed)  # the readings were merged in


@pytest.mark.parametrize("logit, kept", [(1.5, True), (-1.5, False)])
def test_completer_select_keeps_trusted_readings_exactly_and_overrides_the_networks_rule(logit, kept):
    blend = constant_trust_completer(logit)
    assert blend.merge == "blend"  # the network's own rule
    select = DepthCompleter(blend.net, (48, 64), 0.1, 6.0, aspect="keep", merge="select")
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.5, 2.0, (90, 160)).astype(np.float32)
    depth[rng.random(depth.shape) < 0.2] = 0
    rgb = rng.integers(0, 255, (90, 160, 3), dtype=np.uint8)
    blended, selected = blend.complete(rgb, depth, return_trust=True), select.complete(rgb, depth, return_trust=True)
    completion = constant_trust_completer(-40.0).complete(rgb, depth)  # trust 4e-18: the blend is the completion
    read = depth > 0
    assert selected.trust.tobytes() == blended.trust.tobytes()  # the trust is the same map
    expected = np.where(read, depth, completion) if kept else completion
    assert selected.depth.tobytes() == expected.tobytes()
    assert not np.array_equal(blended.depth, expected)  # the blend is neither


@pytest.mark.parametrize("size_hw", [(90, 160), (48, 64)])  # resized back, and the network's own size
def test_completer_output_is_the_networks_merge_at_native_resolution_bit_for_bit(size_hw):
    # the reference is the network's torch merge on the resized maps, as the completer did before it
    # blended in place; catches a trust not zeroed where the reading is a hole or outside the range,
    # an out-of-range reading not passed through (or its trust not 1), or the in-place steps writing
    # into the frame's own depth
    completer = constant_trust_completer(1.5)
    rng = np.random.default_rng(2)
    depth = rng.uniform(0.3, 3.0, size_hw).astype(np.float32)
    depth[rng.random(size_hw) < 0.2] = 0  # holes
    depth[: size_hw[0] // 6] = 8.0  # beyond the trained 6 m
    depth[-3:, :5] = 0.05  # nearer than the trained 0.1 m
    rgb = rng.integers(0, 255, size_hw + (3,), dtype=np.uint8)
    given = depth.copy()
    done = completer.complete(rgb, depth, return_trust=True)
    np.testing.assert_array_equal(depth, given)
    with torch.inference_mode():
        rgb_t, depth_t, _ = completer.network_inputs([rgb], [depth])
        completion, trust = completer.net.completion_and_trust(rgb_t, depth_t)
    native = [(rgb, depth, None)]
    completion, trust = completer._to_native(completion, native)[0], completer._to_native(trust, native)[0]
    reading = np.where(valid_depth(depth, 0.1, 6.0), depth, np.float32(0))
    trust = np.where(reading > 0, trust, np.float32(0))
    expected = SensorMergeNet.merge_reading(torch.from_numpy(completion.copy()), torch.from_numpy(trust),
                                            torch.from_numpy(reading)).numpy()
    passed = (depth > 0) & ~valid_depth(depth, 0.1, 6.0)
    expected, trust = np.where(passed, depth, expected), np.where(passed, np.float32(1), trust)
    assert done.depth.tobytes() == expected.tobytes() and done.trust.tobytes() == trust.tobytes()
    assert done.completion.tobytes() == np.where(passed, depth, completion).tobytes()  # before the merge
    assert (done.depth[: size_hw[0] // 6] == 8.0).all() and (done.trust[: size_hw[0] // 6] == 1.0).all()


@pytest.mark.parametrize("as_tensor", [False, True])
@pytest.mark.parametrize("depth_range", [(0.1, 2.0), (0.0, 2.0), (0.1, float("inf"))])
def test_valid_depth_is_the_same_with_a_positive_finite_range(as_tensor, depth_range):
    # the two-comparison path (min > 0, max finite) against the four comparisons; catches > for >=
    # (the range's ends are valid) or a NaN / Inf / 0 / negative reading let through
    values = np.array([np.nan, np.inf, -np.inf, 0.0, -0.0, -1.0, 0.05, 0.1, 1.0, 2.0, 2.5, 1e30], np.float32)
    depth = torch.from_numpy(values) if as_tensor else values
    low, high = depth_range
    general = (depth > 0) & (depth < float("inf")) & (depth >= low) & (depth <= high)
    found = valid_depth(depth, low, high)
    assert np.asarray(found).tolist() == np.asarray(general).tolist()
    assert np.asarray(found).tolist()[6:11] == [low == 0.0, True, True, True, high == float("inf")]


@pytest.mark.parametrize(
    "frame, aspect, expected",
    [((720, 1280), "keep", (96, 176)), ((480, 640), "keep", (96, 128)), ((720, 1280), "stretch", (96, 128)),
     ((1080, 1920), "keep", (96, 176)), ((30, 40), "keep", (96, 128))],
)
def test_working_size_keeps_the_aspect_by_the_short_side(frame, aspect, expected):
    assert working_size(frame, (96, 128), aspect) == expected


def test_completer_blends_at_native_resolution():
    completer = constant_trust_completer(4.0)  # trust 0.98 everywhere
    rng = np.random.default_rng(0)
    # a 16:9 frame of a slanted wall from 0.5 m to 2.5 m (beyond the old 1.5 m range), 1 mm noise
    depth = np.tile(np.linspace(0.5, 2.5, 160, dtype=np.float32), (90, 1)) + rng.normal(0, 1e-3, (90, 160)).astype(
        np.float32
    )
    depth[30:50, 60:90] = 0
    rgb = rng.integers(0, 255, (90, 160, 3), dtype=np.uint8)
    out = completer.complete(rgb, depth)
    assert out.shape == (90, 160)
    read = depth > 0
    # the completion (the filled reading at 48x80, resized back) is within ~1 cm of the
    # readings; blended with trust 0.98 the native readings come back within a millimetre
    assert np.abs(out[read] - depth[read]).max() < 1e-3
    hole = out[30:50, 60:90]
    assert (hole > depth[30:50, 59].min() - 0.05).all() and (hole < depth[30:50, 90].max() + 0.05).all()


def test_real_frames_script_reports_the_trust_on_wrong_and_right_object_readings():
    from scripts.real_frames import trust_line

    completer = constant_trust_completer(2.0)  # trust sigmoid(2) = 0.881 everywhere
    gt = np.full((48, 64), 1.0, dtype=np.float32)
    mask = np.zeros((48, 64), dtype=bool)
    mask[10:20, 10:30] = True  # 200 object pixels: 150 read 3 cm behind, 50 right, 10 of the rest without a reading
    raw = gt.copy()
    raw[10:20, 10:25] += 0.03
    raw[0, :10] = 0
    line = trust_line(completer, 0.01, "frame", np.zeros((48, 64, 3), np.uint8), raw, gt, mask)
    assert line == ("frame: trust t on the object readings wrong 0.881 (150 px), right 0.881 (50 px), "
                    "off the objects 0.881 (2862 px)")
    plain = DepthCompleter(Constant(1.0), (48, 64), 0.1, 6.0, aspect="keep")
    assert trust_line(plain, 0.01, "frame", np.zeros((48, 64, 3), np.uint8), raw, gt, mask) is None


def test_split_rows_are_the_completion_alone_and_a_perfect_trusts_output():
    # a completion of 0.9 x the (filled) reading, a trust of 0.881 everywhere; catches a "completion" row
    # that is the merged output, a best select that keeps a reading farther from the truth than the completion
    completer = DepthCompleter(merge_net(0.9), (48, 64), 0.1, 6.0, aspect="keep")
    with torch.no_grad():
        completer.net.confidence.weight.zero_()
        completer.net.confidence.bias.fill_(2.0)
    gt = np.full((48, 64), 1.0, dtype=np.float32)
    mask = np.zeros((48, 64), dtype=bool)
    mask[10:20, 10:30] = True  # 200 object pixels: 100 read 3 cm behind, 50 read 20 cm behind, 50 right
    raw = gt.copy()
    raw[10:20, 10:20] += 0.03
    raw[10:20, 20:25] += 0.2
    frame = ("frame", np.zeros((48, 64, 3), np.uint8), raw, gt, mask)
    figures = evaluate_frames(completer, [frame], split=True)[0]["figures"]
    assert list(figures) == ["raw", "inpaint", "model", "completion", "best select"]
    # the completion alone: 0.9 x 1.03, 0.9 x 1.2 and 0.9 x 1 (errors -0.073, +0.08, -0.1)
    expected = np.sqrt((100 * 0.073**2 + 50 * 0.08**2 + 50 * 0.1**2) / 200)
    assert figures["completion"]["rmse"] == pytest.approx(expected, rel=1e-4)
    assert figures["completion"]["kept_change"] == pytest.approx(0.1, rel=1e-4)
    # best select: the 3 cm readings (nearer than -0.073), the completion on the 20 cm ones, the right readings
    assert figures["best select"]["rmse"] == pytest.approx(np.sqrt((100 * 0.03**2 + 50 * 0.08**2) / 200), rel=1e-4)
    assert figures["best select"]["kept_change"] == 0.0 and figures["best select"]["kept_1cm"] == 1.0
    plain = DepthCompleter(Constant(1.0), (48, 64), 0.1, 6.0, aspect="keep")
    assert list(evaluate_frames(plain, [frame], split=True)[0]["figures"]) == ["raw", "inpaint", "model"]


def test_real_frames_script_reports_the_object_probability_on_and_off_the_objects():
    from scripts.real_frames import object_line

    # object logit +2 where the frame has a reading, -2 in its holes (biases cancel): p = 0.881 / 0.119
    net = gated_net(0.0, (4.0, 0.0), -2.0)
    completer = DepthCompleter(net, (48, 64), 0.1, 6.0, aspect="keep")
    raw = np.full((48, 64), 1.0, dtype=np.float32)
    raw[:, 32:] = 0  # the right half has no reading
    mask = np.zeros((48, 64), dtype=bool)
    mask[:, :32] = True  # the object mask is the read half
    line = object_line(completer, "frame", np.zeros((48, 64, 3), np.uint8), raw, mask)
    assert line == "frame: object probability p on the objects 0.881 (100.0% > 0.5), off 0.119 (0.0% > 0.5)"
    assert object_line(constant_trust_completer(2.0), "frame", np.zeros((48, 64, 3), np.uint8), raw, mask) is None


def test_gated_trust_logit_is_the_logit_of_one_less_the_object_share_of_doubt():
    reading, objects = torch.meshgrid(torch.linspace(-30, 30, 61, dtype=torch.float64),
                                      torch.linspace(-30, 30, 61, dtype=torch.float64), indexing="ij")
    gated = gated_trust_logit(reading, objects)
    expected = 1 - torch.sigmoid(objects) * (1 - torch.sigmoid(reading))
    assert torch.isfinite(gated).all()
    assert torch.allclose(torch.sigmoid(gated), expected.clamp(min=1e-6), rtol=1e-5, atol=1e-9)
    # hand values: an object pixel (p = 0.5) whose reading head says 0.5 -> 1 - 0.25 = 0.75
    assert torch.sigmoid(gated_trust_logit(torch.tensor(0.0), torch.tensor(0.0))).item() == pytest.approx(0.75)
    assert gated_trust_logit(torch.tensor(-30.0), torch.tensor(30.0)).item() == pytest.approx(-13.8155, abs=1e-3)


def test_the_object_gate_keeps_readings_off_the_objects_whatever_the_reading_head_says():
    # the reading head distrusts every reading (t_o = 0.018); the object head says object where the
    # cue is set (logit +12) and background elsewhere (-12): off the object the output is the
    # reading to within 1e-5 of it, on the object it is t_o * reading + (1 - t_o) * completion
    net = gated_net(-4.0, (0.0, 24.0), -12.0)
    cue = torch.zeros(1, 1, 8, 8)
    cue[..., 2:5, 2:5] = 1.0
    net.net.cue = cue
    depth = torch.full((1, 1, 8, 8), 2.0)
    out = net(torch.rand(1, 3, 8, 8), depth)
    on = cue.bool()
    t_o = torch.sigmoid(torch.tensor(-4.0))
    assert (out.depth[~on] - 2.0).abs().max() < 1e-5
    assert torch.allclose(out.depth[on], t_o * 2.0 + (1 - t_o) * 1.8, atol=1e-5)
    assert torch.allclose(out.object_logit[on], torch.tensor(12.0)) and torch.allclose(out.object_logit[~on],
                                                                                        torch.tensor(-12.0))
    trust = net.completion_and_trust(torch.rand(1, 3, 8, 8), depth)[1]
    assert torch.allclose(trust[on], t_o, atol=1e-5) and (trust[~on] > 1 - 1e-5).all()
    assert merge_net(0.9).object_head is None and net(torch.rand(1, 3, 8, 8), depth).object_logit is not None


def test_training_step_adds_the_object_term_against_the_object_mask():
    net = gated_net(0.0, (0.0, 0.0), 1.0)  # object logit 1 everywhere
    module = DepthCompletionModule(net, DepthCompletionLoss(alpha=0.0, outside_weight=0.0, trust_weight=0.0,
                                                            object_weight=0.5))
    mask = torch.zeros(1, 1, 8, 8, dtype=torch.bool)
    mask[..., :2, :] = True  # a quarter of the pixels are object
    batch = {"rgb": torch.rand(1, 3, 8, 8), "depth": torch.ones(1, 1, 8, 8), "depth_gt": torch.ones(1, 1, 8, 8),
             "mask": mask, "loss_mask": mask, "intrinsics": torch.eye(3)[None]}
    parts = module._loss(module._predict(batch), batch)
    # by hand: -log sigmoid(1) on the object quarter, -log(1 - sigmoid(1)) on the rest
    expected = 0.25 * np.log1p(np.exp(-1.0)) + 0.75 * np.log1p(np.exp(1.0))
    assert float(parts["object"]) == pytest.approx(expected, rel=1e-6)
    # alpha, outside, trust and completion weights are 0: the total is the mask's depth mse + 0.5 x the object term
    assert float(parts["loss"].detach()) == pytest.approx(float(parts["mse"]) + 0.5 * expected, rel=1e-6)
    assert float(parts["mse"]) > 0.001  # the blend of readings 1 and the completion 0.9 at trust ~0.8 is off gt 1


def test_the_object_term_needs_the_object_mask():
    loss = DepthCompletionLoss(object_weight=1.0)
    x = torch.ones(1, 1, 4, 4)
    with pytest.raises(UserInputError, match="object_logit .* and object_mask None must both be given"):
        loss(x, x, x.bool(), torch.eye(3)[None], trust_logit=x, reading=x, object_logit=x)


def test_quantile_and_far_readings_of_the_valid_readings_by_hand():
    # map 1: readings 1, 2, 3, 4 (and holes): lower quartile rank floor(3 / 4) = 0 -> 1, median rank 1 -> 2;
    # map 2: readings 2 .. 9: quartile rank floor(7 / 4) = 1 -> 3; map 3: no reading -> 1
    depth = torch.tensor([[1.0, 0.0, 4.0, 2.0, 0.0, 3.0, 0.0, 0.0],
                          [9.0, 8.0, 7.0, 6.0, 5.0, 4.0, 3.0, 2.0],
                          [0.0] * 8]).view(3, 1, 2, 4)
    assert valid_depth_quantile(depth, 0.25).flatten().tolist() == [1.0, 3.0, 1.0]
    assert valid_depth_quantile(depth, 0.5).flatten().tolist() == median_valid_depth(depth).flatten().tolist()
    far = far_readings(depth, 2.5)  # beyond 2.5 and 7.5
    assert far.view(3, 8).tolist() == [[False, False, True, False, False, True, False, False],
                                       [True, True, False, False, False, False, False, False], [False] * 8]
    rng = np.random.default_rng(0)
    for _ in range(5):  # the completer's numpy rule is the network's
        frame = np.where(rng.random((37, 53)) < 0.3, 0, rng.uniform(0.2, 9.0, (37, 53))).astype(np.float32)
        expected = far_readings(torch.from_numpy(frame)[None, None], 3.0)[0, 0].numpy()
        assert np.array_equal(far_readings_of_frame(frame, 3.0), expected) and expected.any()
    assert not far_readings_of_frame(np.zeros((4, 4), np.float32), 3.0).any()


def _table_and_wall(wall_m: float) -> torch.Tensor:
    """(1, 1, 12, 16): a table at 0.6-0.7 m with two holes, its top quarter a wall at ``wall_m``."""
    depth = torch.linspace(0.6, 0.7, 12).view(1, 1, 12, 1).repeat(1, 1, 1, 16)
    depth[..., :3, :] = wall_m
    depth[..., 8, 4:6] = 0.0
    return depth


@pytest.mark.parametrize("merge", ["blend", "select"])
def test_far_readings_are_returned_as_they_are_and_never_reach_the_network_outside_training(merge):
    # catches the wall reaching the network (its scale and input), the wall's output not exactly its
    # reading, the cut applied in training, or far_ratio=None still cutting
    net = merge_net(0.9, far_ratio=4.0, merge=merge).eval()  # the cut: 4 x 0.6 m = 2.4 m
    rgb = torch.zeros(1, 3, 12, 16)
    depth = _table_and_wall(5.0)
    wall = depth > 1.0
    with torch.no_grad():
        out = net(rgb, depth)
        seen = net.net.seen.clone()
        hidden = net(rgb, torch.where(wall, torch.zeros_like(depth), depth))
    assert (seen[wall] == 0).all()  # a hole to the network
    table = (depth > 0) & ~wall
    assert seen[table].median().item() == pytest.approx(1.0, abs=0.05)  # the scale is the table's
    assert torch.equal(out.depth[wall], depth[wall])
    assert torch.equal(out.depth[~wall], hidden.depth[~wall])  # the rest as if the wall were a hole
    assert not torch.equal(out.depth[wall], hidden.depth[wall])
    net.train()
    net(rgb, depth)
    assert torch.equal(net.net.seen[wall] > 0, torch.ones_like(seen[wall], dtype=torch.bool))  # training: every reading
    open_net = merge_net(0.9, far_ratio=None).eval()
    with torch.no_grad():
        open_net(rgb, depth)
    assert (open_net.net.seen[wall] > 0).all()
    near = merge_net(0.9, far_ratio=4.0).eval()
    with torch.no_grad():
        near(rgb, _table_and_wall(2.0))  # within 4 x the table's depth: seen
    assert (near.net.seen[_table_and_wall(2.0) > 1.0] > 0).all()


@pytest.mark.parametrize("far_ratio", [1.0, 0.5, -3, True, "4"])
def test_a_far_ratio_that_is_not_a_number_above_one_is_refused_by_name(far_ratio):
    with pytest.raises(ArgumentError, match="far_ratio"):
        merge_net(far_ratio=far_ratio)


def test_completer_passes_far_readings_through_at_native_resolution():
    # a 48x64 frame at a 12x16 working size: the wall's pixels come back exactly (bilinear trust at
    # the wall's edge would blend them), the rest exactly as for the frame with the wall as a hole
    completer = DepthCompleter(merge_net(0.9, far_ratio=4.0), image_size=(12, 16), depth_min=0.1, depth_max=6.0)
    assert completer.far_ratio == 4.0
    depth = torch.nn.functional.interpolate(_table_and_wall(5.0), size=(48, 64), mode="nearest")[0, 0].numpy()
    rgb = np.zeros((48, 64, 3), np.uint8)
    wall = depth > 1.0
    done = completer.complete(rgb, depth, return_trust=True)
    hidden = completer.complete(rgb, np.where(wall, np.float32(0), depth), return_trust=True)
    np.testing.assert_array_equal(done.depth[wall], depth[wall])
    assert (done.trust[wall] == 1.0).all() and np.array_equal(done.completion[wall], depth[wall])
    np.testing.assert_array_equal(done.depth[~wall], hidden.depth[~wall])
    assert DepthCompleter(merge_net(0.9, far_ratio=None), image_size=(12, 16), depth_min=0.1,
                          depth_max=6.0).far_ratio is None
