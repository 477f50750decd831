"""HTMNet's modules: composition of every variant, shapes, parameter counts, MSFM, baselines."""
from __future__ import annotations

import os
import subprocess
import sys
from functools import partial

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from htmnet.core.errors import ArgumentError, UserInputError
from htmnet.models import (
    BottleneckFusion,
    BottleneckFusionModule,
    DualBranchEncoder,
    FusionDecoder,
    HTMNet,
    InpaintBaseline,
    LayerwiseFusion,
    MultiScaleFusionModule,
    RawDepthBaseline,
    TransMambaBlock,
    transmamba_block,
)
from htmnet.models.decoder import UpsampleBlock
from htmnet.models.fusion import layerwise_placement
from htmnet.models.msfm import interleave_channels
from htmnet.models.variants import DECODERS, Variant
from htmnet.models.variants import VARIANTS as PAPER_VARIANTS
from tests.helpers import REPO_ROOT

VARIANTS = [  # (fusion, bfm.depth or None where the fusion has no blocks, decoder)
    (PAPER_VARIANTS[name].fusion, PAPER_VARIANTS[name].num_blocks or None, decoder)
    for name in ("no_fusion", "bf2", "bf4", "bf6", "lwf4", "lwf6")
    for decoder in DECODERS
]


def n_params(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def transmamba_block_params(c: int, mlp_ratio: float = 4.0, n: int = 16, d_conv: int = 4, e: int = 2) -> int:
    """Hand count of one TransMambaBlock of width c (eq. 4-6)."""
    mha = (c * 3 * c + 3 * c) + (c * c + c)  # qkv with bias, output projection
    d, r, hidden = e * c, -(-c // 16), int(c * mlp_ratio)
    mamba = c * 2 * d + (d * d_conv + d) + d * (r + 2 * n) + (r * d + d) + d * n + d + d * c
    mlp = (c * hidden + hidden) + (hidden * c + c)
    return mha + mamba + mlp + 2 * (2 * c)  # + two LayerNorms


def msfm_params(c: int, reduction: int = 8) -> int:
    """Hand count of one MSFM of width c (eq. 7-8), biases everywhere."""
    spatial = 2 * 7 * 7 + 1
    channel = (c * (c // reduction) + c // reduction) + (c // reduction * c + c)
    depthwise = (2 * 3 * 3 * c + c) + (2 * 7 * 7 * c + c)  # 2C -> C, groups C: two inputs per output
    projections = 2 * (c * c + c)
    return spatial + channel + depthwise + projections


def upsample_block_params(c_in: int, c_out: int) -> int:
    refine = 2 * (9 * c_in * c_in + c_in + 2 * c_in)  # conv with bias + BN, twice
    return refine + (4 * c_in * c_out + c_out) + 2 * c_out


@pytest.mark.parametrize(
    "fusion,depth,decoder", VARIANTS, ids=[f"{f}{'' if d is None else d}-{c}" for f, d, c in VARIANTS]
)
@pytest.mark.slow
def test_every_variant_composes_and_trains_one_step(fusion, depth, decoder):
    overrides = ["model=htmnet", f"fusion={fusion}", f"decoder={decoder}", "data.image_size=[32,48]"]
    if depth is not None:
        overrides.append(f"bfm.depth={depth}")
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        net = instantiate(compose(config_name="train", overrides=overrides).model)
    assert isinstance(net, HTMNet)
    if fusion == "bottleneck":
        assert len(net.fusion.bottleneck.blocks) == depth
    if fusion == "layerwise":
        assert [len(stage.blocks) for stage in net.fusion.stages] == {4: [1, 1, 1, 1], 6: [1, 1, 2, 2]}[depth]
    assert (net.decoder.msfm is not None) == (decoder == "msfm")
    rgb, depth_map = torch.rand(2, 3, 32, 48), torch.rand(2, 1, 32, 48) + 0.3
    out = net(rgb, depth_map)
    assert out.shape == (2, 1, 32, 48)
    assert (out >= 0).all()
    (out - depth_map).square().mean().backward()
    unused = [name for name, p in net.named_parameters() if p.grad is None]
    assert not unused, f"parameters outside the graph: {unused[:5]}"


@pytest.fixture(scope="module")
def bottleneck_net() -> HTMNet:
    encoder = DualBranchEncoder(img_size=(240, 320))
    return HTMNet(encoder, BottleneckFusion(encoder.channels, num_blocks=4), FusionDecoder()).eval()


def test_paper_size_feature_shapes(bottleneck_net):
    rgb, depth = torch.rand(1, 3, 240, 320), torch.rand(1, 1, 240, 320)
    with torch.no_grad():
        rgbd_features, depth_features = bottleneck_net.encoder(rgb, depth)
        expected = [(1, 24, 120, 160), (1, 48, 60, 80), (1, 96, 30, 40), (1, 192, 15, 20)]
        assert [tuple(f.shape) for f in rgbd_features] == expected
        assert [tuple(f.shape) for f in depth_features] == expected
        fused = bottleneck_net.fusion(rgbd_features, depth_features)
        assert [tuple(f.shape) for f in fused] == expected
        out = bottleneck_net.decoder(fused)
    assert out.shape == (1, 1, 240, 320) and (out >= 0).all()
    assert bottleneck_net.encoder.reductions == (2, 4, 8, 16)
    assert bottleneck_net.encoder.channels == (24, 48, 96, 192)


@pytest.fixture(scope="module")
def narrow_net() -> HTMNet:
    """The same architecture at a third of the widths: the size handling at a fraction of the cost."""
    channels = (8, 16, 32, 64)
    encoder = DualBranchEncoder(img_size=(240, 320), channels=channels, swin_num_heads=(1, 2, 4, 8))
    fusion = BottleneckFusion(channels, num_blocks=1, block=partial(transmamba_block, head_dim=16))
    return HTMNet(encoder, fusion, FusionDecoder(channels, up_channels=(32, 32, 32, 16))).eval()


@pytest.mark.parametrize("size", [(224, 288), (480, 640), (120, 160), (64, 80), (50, 70)])
def test_any_input_size_gives_output_at_input_size(narrow_net, size):
    with torch.no_grad():
        out = narrow_net(torch.rand(1, 3, *size), torch.rand(1, 1, *size))
    assert out.shape == (1, 1, *size)
    assert (out >= 0).all() and torch.isfinite(out).all()


def test_paper_model_runs_at_224x288(bottleneck_net):
    with torch.no_grad():
        out = bottleneck_net(torch.rand(1, 3, 224, 288), torch.rand(1, 1, 224, 288))
    assert out.shape == (1, 1, 224, 288) and (out >= 0).all()


def test_mask_is_ignored(narrow_net):
    rgb, depth = torch.rand(1, 3, 48, 64), torch.rand(1, 1, 48, 64)
    with torch.no_grad():
        torch.testing.assert_close(narrow_net(rgb, depth, torch.ones(1, 1, 48, 64)), narrow_net(rgb, depth))


def test_bfm_block_parameter_count_by_hand():
    block = TransMambaBlock(192, num_heads=8)
    assert n_params(block.attn) == 148_224  # 192*576 + 576 + 192*192 + 192
    assert n_params(block.mamba) == 251_520
    assert n_params(block.mlp) == 295_872
    assert n_params(block) == transmamba_block_params(192) == 696_384
    assert n_params(TransMambaBlock(48, num_heads=6)) == transmamba_block_params(48)


def test_fusion_and_decoder_parameter_counts_by_hand():
    channels = (24, 48, 96, 192)
    for depth in (2, 4, 6):
        assert n_params(BottleneckFusion(channels, num_blocks=depth)) == depth * transmamba_block_params(192)
    assert n_params(LayerwiseFusion(channels)) == sum(transmamba_block_params(c) for c in channels)
    assert n_params(MultiScaleFusionModule(48, 24)) == msfm_params(48)
    assert n_params(UpsampleBlock(224, 128)) == upsample_block_params(224, 128)
    up_path = (
        upsample_block_params(192, 128) + upsample_block_params(128 + 96, 128)
        + upsample_block_params(128 + 48, 128) + upsample_block_params(128 + 24, 64)
    )
    head = (9 * 64 * 64 + 64) + 2 * 64 + (9 * 64 + 1)
    assert n_params(FusionDecoder(use_msfm=False)) == up_path + head
    assert n_params(FusionDecoder()) == up_path + head + msfm_params(48) + msfm_params(96) + msfm_params(192)


def test_bottleneck_fusion_module_sums_then_mixes_tokens():
    module = BottleneckFusionModule(16, num_blocks=1, block=partial(TransMambaBlock, num_heads=2)).eval()
    rgbd, depth = torch.randn(2, 16, 3, 5), torch.randn(2, 16, 3, 5)
    out = module(rgbd, depth)
    assert out.shape == (2, 16, 3, 5)
    torch.testing.assert_close(out, module(rgbd + depth, torch.zeros_like(depth)))  # eq. 3: only the sum matters
    tokens = (rgbd + depth).flatten(2).transpose(1, 2)
    torch.testing.assert_close(out, module.blocks(tokens).transpose(1, 2).reshape(2, 16, 3, 5))


def test_transmamba_block_follows_eq_4_to_6():
    block = TransMambaBlock(16, num_heads=2, mamba_residual=False).eval()
    x = torch.randn(2, 7, 16)
    after_attention = block.norm1(x + block.attn(x))
    mixed = block.mamba(after_attention)
    torch.testing.assert_close(block(x), block.norm2(mixed + block.mlp(mixed)))
    block.mamba_residual = True
    mixed = block.mamba(after_attention) + after_attention
    torch.testing.assert_close(block(x), block.norm2(mixed + block.mlp(mixed)))


def test_channel_shuffle_interleaves_by_hand():
    first = torch.tensor([1.0, 2.0, 3.0]).view(1, 3, 1, 1)
    second = torch.tensor([10.0, 20.0, 30.0]).view(1, 3, 1, 1)
    assert interleave_channels(first, second).flatten().tolist() == [1.0, 10.0, 2.0, 20.0, 3.0, 30.0]


def make_msfm_previous() -> torch.Tensor:
    # F_(i-1): 2 channels of 4x4; channel 1 = channel 0 + 100.
    base = torch.arange(16.0).view(4, 4)
    return torch.stack([base, base + 100]).unsqueeze(0)


# AAP to 2x2 averages each 2x2 block; CR tiles the two channels to four: [p0, p1, p0, p1].
PREV_POOLED = torch.tensor([[2.5, 4.5], [10.5, 12.5]])
PREV_EXPECTED = torch.stack([PREV_POOLED, PREV_POOLED + 100, PREV_POOLED, PREV_POOLED + 100]).unsqueeze(0)


def identity_1x1(conv: torch.nn.Conv2d) -> None:
    with torch.no_grad():
        conv.weight.copy_(torch.eye(conv.out_channels).view_as(conv.weight))
        conv.bias.zero_()


def set_weight_convs(msfm: MultiScaleFusionModule, conv3_weight: torch.Tensor, conv3_bias: float) -> None:
    with torch.no_grad():
        msfm.weight_conv3.weight.copy_(conv3_weight)
        msfm.weight_conv3.bias.fill_(conv3_bias)
        msfm.weight_conv7.weight.zero_()
        msfm.weight_conv7.bias.zero_()


def test_msfm_shape_and_weighting_by_hand():
    msfm = MultiScaleFusionModule(4, 2, reduction=2)
    current = torch.randn(1, 4, 2, 2)
    assert msfm(current, make_msfm_previous()).shape == (1, 4, 2, 2)
    assert MultiScaleFusionModule(48, 24)(torch.randn(2, 48, 15, 20), torch.randn(2, 24, 30, 40)).shape == (
        2,
        48,
        15,
        20,
    )
    identity_1x1(msfm.current_proj)
    identity_1x1(msfm.previous_proj)
    zero = torch.zeros_like(msfm.weight_conv3.weight)
    set_weight_convs(msfm, zero, 30.0)  # W = sigmoid(30) ~ 1: the output is F_i
    torch.testing.assert_close(msfm(current, make_msfm_previous()), current, atol=1e-6, rtol=0)
    set_weight_convs(msfm, zero, -30.0)  # W ~ 0: the output is CR(AAP(F_(i-1)))
    torch.testing.assert_close(msfm(current, make_msfm_previous()), PREV_EXPECTED, atol=1e-4, rtol=0)


def test_msfm_channel_shuffle_pairs_attention_with_its_channel():
    # Output channel c of the 3x3 depth-wise conv sees the pair (attention_c, X_c) of the shuffle.
    # Pick X_c alone (second input of the pair, kernel centre): W = sigmoid(X) with X = F_i + F^.
    msfm = MultiScaleFusionModule(4, 2, reduction=2)
    identity_1x1(msfm.current_proj)
    with torch.no_grad():
        msfm.previous_proj.weight.zero_()
        msfm.previous_proj.bias.zero_()
    pick_second = torch.zeros_like(msfm.weight_conv3.weight)  # (C, 2, 3, 3)
    pick_second[:, 1, 1, 1] = 1.0
    set_weight_convs(msfm, pick_second, 0.0)
    current = torch.randn(1, 4, 2, 2)
    expected = torch.sigmoid(current + PREV_EXPECTED) * current
    torch.testing.assert_close(msfm(current, make_msfm_previous()), expected)


def test_decoder_without_msfm_feeds_encoder_maps_directly():
    features = [torch.randn(1, c, 16 // s, 16 // s) for c, s in zip((24, 48, 96, 192), (1, 2, 4, 8))]
    plain = FusionDecoder(use_msfm=False).eval()
    assert plain.msfm is None
    out = plain(features)
    assert out.shape == (1, 1, 32, 32) and (out >= 0).all()


def test_bad_configurations_fail_with_clear_errors():
    # the components name their arguments; train.py names the config keys (test_config.py)
    with pytest.raises(ArgumentError, match=r"^DualBranchEncoder: channels must be \(c, 2c, 4c, 8c\)"):
        DualBranchEncoder(channels=(24, 48, 96, 100))
    with pytest.raises(UserInputError, match=r"num_blocks must be >= 1"):  # train.py says bfm.depth (test_config.py)
        LayerwiseFusion((24, 48, 96, 192), num_blocks=0)
    with pytest.raises(ArgumentError, match=r"^block.head_dim=16 must divide every fused width \(here 24\)"):
        LayerwiseFusion((24, 48, 96, 192), block=partial(transmamba_block, head_dim=16))
    with pytest.raises(UserInputError, match="must divide dim"):
        TransMambaBlock(20, num_heads=8)
    with pytest.raises(UserInputError, match="num_blocks must be >= 1"):  # train.py says bfm.depth
        BottleneckFusionModule(16, num_blocks=0)
    with pytest.raises(ArgumentError, match=r"^MultiScaleFusionModule: need 1 <= msfm_reduction <= channels=48"):
        FusionDecoder(msfm_reduction=100)  # the decoder's name for the MSFM's reduction
    with pytest.raises(UserInputError, match="multiple of prev_channels"):
        MultiScaleFusionModule(48, 20)
    with pytest.raises(UserInputError, match="stage 4"):
        BottleneckFusion((24, 48, 96, 192), num_blocks=1)(
            [torch.zeros(1, c, 2, 2) for c in (24, 48, 96, 192)],
            [torch.zeros(1, c, 2, 2) for c in (24, 48, 96, 64)],
        )


def hole_depth(shape=(2, 1, 24, 32)) -> torch.Tensor:
    depth = torch.ones(shape)
    depth[:, :, 8:14, 10:18] = 0.0
    return depth


def test_raw_depth_baseline_returns_the_input():
    baseline = RawDepthBaseline()
    depth = hole_depth()
    torch.testing.assert_close(baseline(torch.rand(2, 3, 24, 32), depth), depth)
    assert n_params(baseline) == 0


@pytest.mark.parametrize("method", ["telea", "navier_stokes"])
def test_inpaint_baseline_fills_holes_and_mask(method):
    baseline = InpaintBaseline(method=method, radius=3)
    assert n_params(baseline) == 0
    rgb, depth = torch.rand(2, 3, 24, 32), hole_depth()
    filled = baseline(rgb, depth)
    assert filled.shape == depth.shape and filled.dtype == depth.dtype
    torch.testing.assert_close(filled, torch.ones_like(depth), atol=2e-3, rtol=0)  # flat scene: holes become 1

    wrong = depth.clone()
    wrong[:, :, 2:6, 2:6] = 3.0  # a wrong reading inside the object mask
    mask = torch.zeros_like(depth)
    mask[:, :, 2:6, 2:6] = 1.0
    torch.testing.assert_close(baseline(rgb, wrong, mask), torch.ones_like(depth), atol=2e-3, rtol=0)
    assert baseline(rgb, wrong)[:, :, 2:6, 2:6].eq(3.0).all()  # without the mask it stays

    ramp = torch.linspace(0.5, 1.5, 32).expand(2, 1, 24, 32).clone()  # depth grows left to right
    holed = ramp.clone()
    holed[:, :, 8:14, 10:18] = 0.0
    result = baseline(rgb, holed)
    inside = result[:, :, 8:14, 10:18]
    assert inside.min() >= ramp[..., 9].min() - 0.01 and inside.max() <= ramp[..., 18].max() + 0.01
    assert (inside - ramp[:, :, 8:14, 10:18]).abs().max() < 0.07  # near the ramp across an 8-pixel hole
    assert torch.equal(result[:, :, :8], ramp[:, :, :8])  # valid pixels are untouched


def test_inpaint_baseline_rejects_unknown_method():
    with pytest.raises(ArgumentError, match="^InpaintBaseline: method must be one of"):  # train.py: model.method
        InpaintBaseline(method="biharmonic")


def test_resnet_branch_starts_every_batchnorm_at_one():
    # TDCNet fills every BN weight with 1 (models/model.py); timm's zero_init_last would start
    # bn2 of each BasicBlock at 0, so that each block began as the identity.
    encoder = DualBranchEncoder(img_size=(32, 48), channels=(8, 16, 32, 64), swin_num_heads=(1, 2, 4, 8))
    norms = [m for m in encoder.resnet.modules() if isinstance(m, torch.nn.BatchNorm2d)]
    assert len(norms) == 1 + 4 * 2 * 2 + 4  # stem, two per block, a downsample BN per stage (64-wide stem)
    for norm in norms:
        assert torch.equal(norm.weight, torch.ones_like(norm.weight))
        assert torch.equal(norm.bias, torch.zeros_like(norm.bias))


@pytest.mark.parametrize("head_dim", [24, 8])
def test_both_fusions_build_the_same_block_from_the_same_settings(head_dim):
    # One head width everywhere: heads = C / bfm.head_dim at every stage of both variants, so the
    # C = 192 block of fusion=bottleneck is the block of fusion=layerwise's stage 4.
    nets = {}
    for fusion in ("bottleneck", "layerwise"):
        overrides = ["model=htmnet", f"fusion={fusion}", f"bfm.head_dim={head_dim}", "data.image_size=[32,48]"]
        with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
            nets[fusion] = instantiate(compose(config_name="train", overrides=overrides).model).fusion
    bottleneck_block = nets["bottleneck"].bottleneck.blocks[0]
    layerwise_blocks = [stage.blocks[0] for stage in nets["layerwise"].stages]
    assert bottleneck_block.attn.num_heads == layerwise_blocks[-1].attn.num_heads == 192 // head_dim
    assert [block.attn.num_heads for block in layerwise_blocks] == [c // head_dim for c in (24, 48, 96, 192)]
    assert bottleneck_block.attn.head_dim == head_dim
    layerwise_blocks[-1].load_state_dict(bottleneck_block.state_dict())
    tokens = torch.randn(2, 12, 192)
    with torch.no_grad():
        torch.testing.assert_close(layerwise_blocks[-1].eval()(tokens), bottleneck_block.eval()(tokens))


@pytest.mark.parametrize("decoder", ["msfm", "plain"])
def test_decoder_tdcnet_bn_eps_setting(decoder):
    def eps_of(overrides: list[str]) -> dict[str, float]:
        with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
            net = instantiate(compose(config_name="train", overrides=[f"decoder={decoder}", *overrides]).decoder)
        return {name: m.eps for name, m in net.named_modules() if isinstance(m, torch.nn.BatchNorm2d)}

    standard, tdcnet = eps_of([]), eps_of(["decoder.tdcnet_bn_eps=true"])
    assert set(standard.values()) == {1e-5}
    # TDCNet's BatchNorm2d(c, c): eps = c after each ConvTranspose2d (128, 128, 128, 64) and in the head.
    changed = {name: eps for name, eps in tdcnet.items() if eps != 1e-5}
    assert changed == {"up1.upsample.1": 128.0, "up2.upsample.1": 128.0, "up3.upsample.1": 128.0,
                       "up4.upsample.1": 64.0, "head.1": 64.0}
    # With eps = c a unit-variance input leaves the BN scaled by 1 / sqrt(1 + c).
    norm = UpsampleBlock(16, 8, tdcnet_bn_eps=True).upsample[1].train()
    x = torch.randn(64, 8, 4, 4)
    torch.testing.assert_close(norm(x).std(), x.std() / (1 + 8) ** 0.5, rtol=2e-2, atol=0)


def test_bfm_depth_counts_the_blocks_of_both_fusions():
    # `python train.py fusion=layerwise bfm.depth=N`: N blocks spread over the stages deepest-first.
    block = {c: transmamba_block_params(c) for c in (24, 48, 96, 192)}
    expected_layerwise = {
        2: block[96] + block[192],  # stages 1-2 add their maps
        4: sum(block.values()),  # the paper's LWF, one block per stage
        6: block[24] + block[48] + 2 * block[96] + 2 * block[192],
    }
    for depth, expected in expected_layerwise.items():
        with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
            layerwise = compose(config_name="train", overrides=["fusion=layerwise", f"bfm.depth={depth}"]).fusion
            bottleneck = compose(config_name="train", overrides=["fusion=bottleneck", f"bfm.depth={depth}"]).fusion
        assert n_params(instantiate(layerwise)) == expected, depth
        assert n_params(instantiate(bottleneck)) == depth * block[192], depth
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        default = instantiate(compose(config_name="train", overrides=["fusion=layerwise"]).fusion)
    assert default.blocks_per_stage == (1, 1, 1, 1)
    two = LayerwiseFusion((24, 48, 96, 192), num_blocks=2)
    features = [torch.randn(1, c, 4, 4) for c in (24, 48, 96, 192)]
    out = two(features, features)
    assert torch.equal(out[0], 2 * features[0]) and torch.equal(out[1], 2 * features[1])
    assert layerwise_placement(9, 4) == (2, 2, 2, 3) and layerwise_placement(1, 4) == (0, 0, 0, 1)


@pytest.mark.slow
def test_parameter_summary_prints_the_hand_counts_without_hydra_or_the_training_layer():
    # `python -m htmnet.models.summary`: every fusion variant with each decoder, at 240x320; then
    # the modules it loaded: no config composition (hydra, omegaconf), no training layer
    code = ("import runpy, sys; runpy.run_module('htmnet.models.summary', run_name='__main__'); "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('hydra', 'omegaconf', 'lightning') "
            "or m.startswith(('htmnet.train', 'htmnet.app', 'htmnet.sweeps'))))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                            env={**os.environ, "PYTHONPATH": str(REPO_ROOT / "src")})
    assert result.returncode == 0, result.stderr
    *lines, loaded = result.stdout.strip().splitlines()
    assert loaded == "[]"
    header = [cell.strip() for cell in lines[0].strip("|").split("|")]
    rows = [dict(zip(header, (cell.strip() for cell in line.strip("|").split("|")))) for line in lines[2:]]
    assert [(r["fusion"], r["BFM depth"], r["decoder"]) for r in rows] == [
        (fusion, depth, decoder)
        for fusion, depth in [("none", "-")] + [(f, str(n)) for f in ("bottleneck", "layerwise") for n in (2, 4, 6)]
        for decoder in ("msfm", "plain")
    ]
    block = {c: transmamba_block_params(c) for c in (24, 48, 96, 192)}
    fusion = {("none", "-"): 0, **{("bottleneck", str(n)): n * block[192] for n in (2, 4, 6)},
              ("layerwise", "2"): block[96] + block[192], ("layerwise", "4"): sum(block.values()),
              ("layerwise", "6"): block[24] + block[48] + 2 * block[96] + 2 * block[192]}
    up_path = (upsample_block_params(192, 128) + upsample_block_params(128 + 96, 128)
               + upsample_block_params(128 + 48, 128) + upsample_block_params(128 + 24, 64))
    head = (9 * 64 * 64 + 64) + 2 * 64 + (9 * 64 + 1)
    decoder = {"plain": up_path + head, "msfm": up_path + head + msfm_params(48) + msfm_params(96) + msfm_params(192)}
    for row in rows:
        assert row["fusion (M)"] == f"{fusion[row['fusion'], row['BFM depth']] / 1e6:.3f}", row
        assert row["decoder (M)"] == f"{decoder[row['decoder']] / 1e6:.3f}", row
    totals = {(r["fusion"], r["BFM depth"]): r["total (M)"] for r in rows if r["decoder"] == "msfm"}
    assert [totals["layerwise", n] for n in "246"] == ["7.292", "7.353", "8.229"]
    assert [totals["bottleneck", n] for n in "246"] == ["7.808", "9.201", "10.593"]
    papers = {(r["fusion"], r["BFM depth"], r["decoder"]): r["paper (M)"] for r in rows if r["paper (M)"] != "-"}
    assert papers == {("bottleneck", "4", "msfm"): "11.31", ("layerwise", "4", "msfm"): "8.57"}


def test_each_variant_builds_what_it_names():
    # the registry's words are the config groups' (fusion=, bfm.depth=, decoder=)
    for name, variant in PAPER_VARIANTS.items():
        with torch.device("meta"):
            net = variant.build((32, 48))
        if variant.model != "htmnet":
            assert n_params(net) == 0, name
            continue
        blocks = (len(net.fusion.bottleneck.blocks) if variant.fusion == "bottleneck"
                  else sum(net.fusion.blocks_per_stage) if variant.fusion == "layerwise" else 0)
        assert (type(net.fusion).__name__, blocks) == (
            {"none": "AdditionFusion", "bottleneck": "BottleneckFusion", "layerwise": "LayerwiseFusion"}[
                variant.fusion
            ],
            variant.num_blocks,
        ), name
        assert (net.decoder.msfm is not None) == (variant.decoder == "msfm"), name
    with pytest.raises(UserInputError, match="fusion=none has 0 blocks"):
        Variant("odd", fusion="none", num_blocks=2)
