"""The default model's output design (SensorMergeNet) and the working size of camera frames."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from htmnet.data.preprocess import working_size
from htmnet.infer.completer import DepthCompleter
from htmnet.core.errors import UserInputError
from htmnet.models.sensor_merge import SensorMergeNet, disagreement, fill_holes, median_valid_depth, mixture_logit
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


def merge_net(value: float = 1.0) -> SensorMergeNet:
    return SensorMergeNet(Constant(value), feature_layer="head", feature_channels=2)


class GlassStages(nn.Identity):
    """The stand-in's multi-scale layer: returns the maps it is given (as HTMNet's fusion does)."""

    def forward(self, maps):
        return maps


class ConstantWithStages(Constant):
    """:class:`Constant` whose ``stages`` layer returns two maps at half and quarter size, the
    first a downsampled ``glass`` map the test sets (what the RGB-D encoder would tell)."""

    def __init__(self, value: float = 1.0) -> None:
        super().__init__(value)
        self.stages = GlassStages()
        self.glass = None

    def forward(self, rgb, depth, mask=None):
        glass = torch.zeros_like(depth) if self.glass is None else self.glass
        self.stages([torch.nn.functional.avg_pool2d(glass, 2), torch.zeros(depth.shape[0], 3, *(n // 4 for n in depth.shape[-2:]))])
        return super().forward(rgb, depth, mask)


def glass_net(value: float = 1.0, disagreement_input: bool = False) -> SensorMergeNet:
    return SensorMergeNet(ConstantWithStages(value), feature_layer="head", feature_channels=2, glass_layer="stages",
                          glass_channels=[1, 3], glass_width=4, disagreement_input=disagreement_input)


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
    out = net(rgb, depth)
    valid = depth > 0
    # factor 1: the completion is the reading itself, so any trust blends it with itself
    assert torch.allclose(out[valid], depth[valid], atol=1e-6)
    assert (out[~valid] > 0.5).all()
    # the network sees depth over its per-map median: the same for the scene at 3x the range
    seen = inner.seen.clone()
    far = net(rgb, 3 * depth)
    assert torch.allclose(inner.seen, seen, atol=1e-6)
    assert torch.allclose(far, 3 * out, rtol=1e-5)


def test_merge_blends_the_reading_by_its_trust_and_fills_holes_with_the_completion():
    completed = torch.tensor([2.0, 2.0, 2.0]).view(1, 1, 1, 3)
    trust = torch.tensor([0.75, 0.0, 0.9]).view(1, 1, 1, 3)
    reading = torch.tensor([1.0, 1.0, 0.0]).view(1, 1, 1, 3)
    assert SensorMergeNet.merge_reading(completed, trust, reading).flatten().tolist() == pytest.approx([1.25, 2.0, 2.0])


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
            pred = net(torch.rand(4, 3, 8, 8), raw)
            pred = torch.where(glass, gt, pred)  # the completion is right on the glass
            loss(pred, gt, everywhere, intrinsics, trust_logit=net.take_trust_logit(), reading=raw)["loss"].backward()
            optimiser.step()
        trusts[weight] = net.completion_and_trust(torch.rand(4, 3, 8, 8), raw)[1]
    near = torch.zeros_like(glass)
    near[..., 1:7, 1:7] = True
    assert trusts[0.0][~near].max() < 0.9
    assert (trusts[1.0][~near] > 0.99).all() and (trusts[1.0][glass] < 0.1).all()


def test_forward_keeps_its_trust_logits_for_the_loss_once():
    net = merge_net(0.9)
    depth = torch.rand(2, 1, 8, 8) + 0.5
    rgb = torch.rand(2, 3, 8, 8)
    out = net(rgb, depth)
    logit = net.take_trust_logit()
    completed, trust = net.completion_and_trust(rgb, depth)
    assert torch.allclose(torch.sigmoid(logit), trust)
    assert torch.allclose(out, trust * depth + (1 - trust) * completed)
    assert net.take_trust_logit() is None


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
    assert net.take_completion() is None  # taken once by the loss


def test_a_factor_pulls_glass_read_through_forward():
    net = merge_net(0.9)
    depth = torch.full((1, 1, 8, 8), 1.0)
    completed, trust = net.completion_and_trust(torch.rand(1, 3, 8, 8), depth)
    assert torch.allclose(completed, torch.full_like(completed, 0.9))
    assert torch.allclose(net(torch.rand(1, 3, 8, 8), depth), trust * 1.0 + (1 - trust) * 0.9)


@pytest.mark.parametrize(
    "frame, aspect, expected",
    [((720, 1280), "keep", (96, 176)), ((480, 640), "keep", (96, 128)), ((720, 1280), "stretch", (96, 128)),
     ((1080, 1920), "keep", (96, 176)), ((30, 40), "keep", (96, 128))],
)
def test_working_size_keeps_the_aspect_by_the_short_side(frame, aspect, expected):
    assert working_size(frame, (96, 128), aspect) == expected


def test_completer_blends_at_native_resolution():
    net = merge_net(1.0)
    with torch.no_grad():  # trust 0.98 everywhere
        net.confidence.weight.zero_()
        net.confidence.bias.fill_(4.0)
    completer = DepthCompleter(net, (48, 64), 0.1, 6.0, aspect="keep")
    rng = np.random.default_rng(0)
    # a 16:9 frame of a slanted wall from 0.5 m to 2.5 m (beyond the old 1.5 m range), 1 mm noise
    depth = np.tile(np.linspace(0.5, 2.5, 160, dtype=np.float32), (90, 1)) + rng.normal(0, 1e-3, (90, 160)).astype(np.float32)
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


def test_mixture_logit_is_the_logit_of_the_glass_weighted_trusts():
    glass = torch.tensor([0.0, 2.0, -3.0, 40.0, -40.0])
    scene = torch.tensor([1.0, 3.0, 0.5, 30.0, 30.0])
    on_glass = torch.tensor([-2.0, -1.0, 4.0, -30.0, 30.0])
    p, expected = torch.sigmoid(glass), (1 - torch.sigmoid(glass)) * torch.sigmoid(scene) + torch.sigmoid(glass) * torch.sigmoid(on_glass)
    logit = mixture_logit(glass, scene, on_glass)
    assert torch.allclose(torch.sigmoid(logit), expected, atol=1e-6)
    # p = 1/2, trusts sigmoid(1) and sigmoid(-2): t = (0.7311 + 0.1192) / 2
    assert float(torch.sigmoid(logit[0])) == pytest.approx(0.42513, abs=1e-5)
    # where t rounds to 0 or 1 in float32 the logit stays finite: about -30 and +30
    assert logit[3:].tolist() == pytest.approx([-30.0, 30.0], abs=1e-3)


def test_glass_head_reads_the_glass_layer_and_the_features_and_splits_the_trust_in_two():
    net = glass_net()
    assert net.confidence.weight.shape == (2, 2, 3, 3)  # off-glass and on-glass trust
    assert [tuple(c.weight.shape) for c in net.glass_projections] == [(4, 1, 1, 1), (4, 3, 1, 1)]
    assert net.glass.weight.shape == (1, 2 + 4, 3, 3)  # the features and the projected maps
    depth = torch.rand(2, 1, 8, 12) + 0.5
    out = net(torch.rand(2, 3, 8, 12), depth)
    logit, glass_logit = net.take_trust_logit(), net.take_glass_logit()
    assert out.shape == logit.shape == glass_logit.shape == (2, 1, 8, 12)
    assert net.take_glass_logit() is None  # taken once by the loss
    # the trust is the mixture of the two trust channels by the glass probability
    with torch.no_grad():
        net(torch.rand(2, 3, 8, 12), depth)
        features = torch.cat([(depth > 0).float(), torch.zeros_like(depth)], dim=1)
        two = net.confidence(features)
        assert torch.allclose(net.take_trust_logit(), mixture_logit(net.take_glass_logit(), two[:, :1], two[:, 1:]), atol=1e-6)
    with pytest.raises(UserInputError, match="model.glass_layer='nope' is not a layer"):
        SensorMergeNet(ConstantWithStages(), feature_layer="head", feature_channels=2, glass_layer="nope", glass_channels=[1])
    with pytest.raises(UserInputError, match="needs model.glass_channels"):
        SensorMergeNet(ConstantWithStages(), feature_layer="head", feature_channels=2, glass_layer="stages")
    wrong = SensorMergeNet(ConstantWithStages(), feature_layer="head", feature_channels=2, glass_layer="stages", glass_channels=[1])
    with pytest.raises(UserInputError, match="returns 2 maps, model.glass_channels names 1"):
        wrong(torch.rand(1, 3, 8, 8), depth[:1, :, :8, :8])


def test_a_network_without_a_glass_head_has_the_parameters_of_checkpoints_before_it():
    # a stored config without the glass keys builds this design, so its state dict loads as it is
    names = {name: tuple(p.shape) for name, p in merge_net().named_parameters()}
    assert names == {"confidence.weight": (1, 2, 3, 3), "confidence.bias": (1,)}
    assert merge_net().take_glass_logit() is None


def test_glass_head_teaches_distrust_on_glass_the_features_do_not_show():
    # the trust head's features show only where a reading exists, the glass layer shows the glass;
    # the sensor reads the table 20 cm behind it. One trust cannot tell the glass readings from
    # the others; the glass head, supervised by the object mask, hands them to a trust of their own
    gt = torch.full((4, 1, 16, 16), 1.0)
    glass = torch.zeros_like(gt, dtype=torch.bool)
    glass[..., 6:10, 6:10] = True
    raw = torch.where(glass, gt + 0.2, gt)
    loss = DepthCompletionLoss(alpha=0.0, outside_weight=1.0, trust_weight=1.0, glass_weight=1.0)
    intrinsics = torch.eye(3).expand(4, 3, 3)
    trusts = {}
    for name, make in (("one trust", merge_net), ("glass head", glass_net)):
        torch.manual_seed(1)  # (with seed 0 the four ReLU projections of this tiny head die in training, p stays flat)
        net = make(1.0)
        net.net.glass = glass.float()
        heads = [p for n, p in net.named_parameters() if not n.startswith("net.")]
        optimiser = torch.optim.Adam(heads, lr=0.1)
        for _ in range(60):
            optimiser.zero_grad()
            pred = net(torch.rand(4, 3, 16, 16), raw)
            parts = loss(pred, gt, glass, intrinsics, trust_logit=net.take_trust_logit(), reading=raw,
                         glass_logit=net.take_glass_logit(), glass_mask=glass)
            parts["loss"].backward()
            optimiser.step()
        with torch.no_grad():
            trusts[name] = net.completion_and_trust(torch.rand(4, 3, 16, 16), raw)[1]
    inner = torch.zeros_like(glass)
    inner[..., 7:9, 7:9] = True  # the glass map at half size blurs its border when upsampled
    far = torch.zeros_like(glass)
    far[..., 1:15, 1:15] = True  # off the image's border (the convolutions' zero padding shows there)
    far[..., 3:13, 3:13] = False
    one, split = trusts["one trust"], trusts["glass head"]
    # one trust: the same features on and off the glass give the same trust
    assert torch.allclose(one[inner], one[far].mean().expand(16), atol=1e-6)
    assert (split[far] > 0.9).all() and (split[inner] < 0.1).all()


def test_disagreement_is_the_completions_departure_from_the_reading_in_percent_of_the_median():
    completion = torch.tensor([0.97, 1.0, 1.5, 0.5, 1.2]).view(1, 1, 1, 5)
    reading = torch.tensor([1.0, 0.0, 1.0, 1.0, 1.19]).view(1, 1, 1, 5)
    # units of 1% of the median reading, clipped to +-10; 0 where there is no reading
    assert disagreement(completion, reading).flatten().tolist() == pytest.approx([-3.0, 0.0, 10.0, -10.0, 1.0], abs=1e-4)


def test_disagreement_input_is_one_more_channel_of_both_heads_padded_to_the_features():
    net = glass_net(0.97, disagreement_input=True)
    assert net.confidence.weight.shape == (2, 3, 3, 3) and net.glass.weight.shape == (1, 3 + 4, 3, 3)
    with torch.no_grad():
        net.confidence.weight.zero_()
        net.confidence.bias.zero_()
        net.confidence.weight[:, 2, 1, 1] = 1.0  # each trust logit = the disagreement at its pixel
    depth = torch.full((1, 1, 8, 12), 2.0)
    _, trust = net.completion_and_trust(torch.rand(1, 3, 8, 12), depth)
    # the completion is 3% in front of every reading: logit -3 in both trusts, whatever the glass
    assert torch.allclose(trust, torch.sigmoid(torch.tensor(-3.0)).expand_as(trust), atol=1e-5)


def test_real_frames_script_reports_the_trust_on_wrong_and_right_object_readings():
    from scripts.real_frames import trust_line

    net = merge_net(1.0)
    with torch.no_grad():  # trust sigmoid(2) = 0.881 everywhere
        net.confidence.weight.zero_()
        net.confidence.bias.fill_(2.0)
    completer = DepthCompleter(net, (48, 64), 0.1, 6.0, aspect="keep")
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
