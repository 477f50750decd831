"""htmnet.perf.benchmark and bench.py: parameter and FLOP counts against hand counts, the record, bench.json."""
from __future__ import annotations

import importlib.util
import json
import statistics
import sys

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from timm.models.swin_transformer import WindowAttention
from torch import nn

from htmnet.app.cli import run_cli
from htmnet.core.errors import ArgumentError, UserInputError
from htmnet.models import Mamba
from htmnet.perf import benchmark as benchmark_module
from htmnet.perf.benchmark import LEVERS, _prepare, benchmark, benchmark_levers, count_forward_flops, measure
from htmnet.perf.report import format_bench_report, read_bench_json, write_bench_json
from htmnet.perf.window_attention import WindowAttentionSDPA
from tests.helpers import REPO_ROOT


class TinyDepthNet(nn.Module):
    """A 3x3 conv (4 -> 8 channels) on rgb+depth, then a per-pixel linear layer (8 -> 1)."""

    def __init__(self) -> None:
        super().__init__()
        self.conv = nn.Conv2d(4, 8, kernel_size=3, padding=1)
        self.head = nn.Linear(8, 1)

    def forward(self, rgb, depth, mask=None):
        features = torch.relu(self.conv(torch.cat([rgb, depth], dim=1)))
        return torch.relu(self.head(features.permute(0, 2, 3, 1))).permute(0, 3, 1, 2)


class ParameterFree(nn.Module):
    def forward(self, rgb, depth, mask=None):
        return depth.clone()


HEIGHT, WIDTH = 16, 24
# conv: 8*4*3*3 weights + 8 biases; linear: 8 weights + 1 bias
HAND_PARAMS = 8 * 4 * 9 + 8 + 8 + 1
# FlopCounterMode counts 2 FLOPs per multiply-accumulate (biases are not counted):
# conv 8 out x 4 in x 9 taps per pixel, linear 8 x 1 per pixel
HAND_CONV_FLOPS = 2 * 8 * 4 * 9 * HEIGHT * WIDTH
HAND_LINEAR_FLOPS = 2 * 8 * 1 * HEIGHT * WIDTH


def load_bench_py():
    """bench.py as a module (its task ``measure``)."""
    spec = importlib.util.spec_from_file_location("bench_cli", REPO_ROOT / "bench.py")
    bench_cli = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench_cli)
    return bench_cli


def _run(net: nn.Module, **overrides) -> dict:
    settings = dict(image_size=(HEIGHT, WIDTH), batch_size=2, warmup=1, repeats=3, device="cpu")
    settings.update(overrides)
    return benchmark(net, **settings)


def test_params_and_flops_match_hand_counts():
    record = _run(TinyDepthNet())
    assert record["params"] == HAND_PARAMS == 305
    assert record["trainable_params"] == HAND_PARAMS
    assert record["params_m"] == round(HAND_PARAMS / 1e6, 3)
    assert record["gflops_per_image"] == pytest.approx((HAND_CONV_FLOPS + HAND_LINEAR_FLOPS) / 1e9, rel=1e-12)
    assert record["gflops_by_module"] == pytest.approx({"conv": HAND_CONV_FLOPS / 1e9, "head": HAND_LINEAR_FLOPS / 1e9})


class TokenAttention(nn.Module):
    """Self-attention of the depth pixels as tokens: F.scaled_dot_product_attention, 2 heads of 4 channels."""

    def forward(self, rgb, depth, mask=None):
        tokens = depth.flatten(2).transpose(1, 2).expand(-1, -1, 8).reshape(depth.shape[0], -1, 2, 4).transpose(1, 2)
        return nn.functional.scaled_dot_product_attention(tokens, tokens, tokens).mean((1, 3)).view_as(depth)


def test_cpu_attention_flops_are_counted():
    # two matrix products per head, Q K^T and A V: 2 x (L x L x D) multiply-accumulates, 2 FLOPs each
    tokens = HEIGHT * WIDTH
    record = _run(TokenAttention(), repeats=1)
    assert record["gflops_per_image"] == pytest.approx(2 * 2 * 2 * tokens * tokens * 4 / 1e9, rel=1e-12)


def test_flops_are_per_image_whatever_the_batch():
    net = TinyDepthNet()
    one = torch.rand(1, 3, HEIGHT, WIDTH), torch.rand(1, 1, HEIGHT, WIDTH)
    four = torch.rand(4, 3, HEIGHT, WIDTH), torch.rand(4, 1, HEIGHT, WIDTH)
    assert count_forward_flops(net, four)[0] == 4 * count_forward_flops(net, one)[0]
    assert _run(net, batch_size=3)["gflops_per_image"] == pytest.approx((HAND_CONV_FLOPS + HAND_LINEAR_FLOPS) / 1e9)


def test_record_figures_are_consistent():
    record = _run(TinyDepthNet(), batch_size=2, repeats=3)
    inference = record["inference"]
    assert len(inference["times_s"]) == 3
    assert inference["seconds_per_batch"] == statistics.median(inference["times_s"])
    assert inference["images_per_s"] == pytest.approx(2 / inference["seconds_per_batch"])
    assert record["achieved_gflops_per_s"] == pytest.approx(record["gflops_per_image"] * inference["images_per_s"])
    assert record["fraction_of_matmul"] == pytest.approx(
        record["achieved_gflops_per_s"] / record["matmul"]["gflops_per_s"]
    )
    # fp32 is native: measured at 2048 unless a 1024 product already took 50 ms (a loaded machine;
    # the doubling rule itself: test_matmul_bound_stops_growing_where_a_product_gets_slow)
    assert set(record["matmul"]) == {"size", "dtype", "gflops_per_s"} and record["matmul"]["dtype"] == "float32"
    assert record["matmul"]["size"] in (1024, 2048)
    assert record["matmul"]["gflops_per_s"] > 1.0
    assert record["device"] == "cpu" and record["device_name"]
    assert record["image_size"] == [HEIGHT, WIDTH] and record["batch_size"] == 2
    assert record["train_step"]["images_per_s"] == pytest.approx(2 / record["train_step"]["seconds_per_batch"])
    assert inference["memory"]["peak_bytes"] > 0 and inference["memory"]["scope"].startswith("cpu_peak_rss")


def test_benchmark_leaves_the_network_untouched():
    net = TinyDepthNet()
    before = {name: value.clone() for name, value in net.state_dict().items()}
    _run(net, train_step=True)
    assert net.training
    for name, value in net.state_dict().items():
        assert torch.equal(value, before[name]), name


def test_parameter_free_network_has_no_training_step():
    record = _run(ParameterFree())
    assert record["params"] == 0 and record["gflops_per_image"] == 0.0
    assert record["train_step"] is None
    assert "not measured" in format_bench_report(record)


def test_bf16_channels_last():
    record = _run(TinyDepthNet(), precision="bf16", channels_last=True, repeats=1)
    assert record["precision"] == "bf16" and record["channels_last"] is True
    assert record["matmul"]["dtype"] == "bfloat16"
    assert record["matmul"]["size"] in (256, 512, 1024, 2048)
    assert record["gflops_per_image"] == pytest.approx((HAND_CONV_FLOPS + HAND_LINEAR_FLOPS) / 1e9)


def test_matmul_bound_stops_growing_where_a_product_gets_slow(monkeypatch):
    seconds = {256: 0.001, 512: 0.01, 1024: 0.2, 2048: 1.6}  # an emulated dtype: 8x per doubling
    calls = []

    def fake_time_calls(fn, warmup, repeats, device):
        side = fn().shape[0]
        calls.append((side, repeats))
        return [seconds[side]] * repeats

    monkeypatch.setattr(benchmark_module, "time_calls", fake_time_calls)
    benchmark_module.matmul_gflops_per_s.cache_clear()
    try:
        gflops, size = benchmark_module.matmul_gflops_per_s(torch.device("cpu"), torch.float32)
    finally:
        benchmark_module.matmul_gflops_per_s.cache_clear()
    assert size == 1024 and gflops == pytest.approx(2 * 1024**3 / 0.2 / 1e9)
    assert calls == [(256, 1), (512, 1), (1024, 1), (1024, benchmark_module.MATMUL_REPEATS)]


@pytest.mark.parametrize(
    ("setting", "message"),
    [
        ({"precision": "fp16"}, "bench.precision"),
        ({"device": "tpu"}, "bench.device"),
        ({"repeats": 0}, "bench.repeats"),
        ({"image_size": (16,)}, "bench.image_size"),
        ({"batch_size": 0}, "bench.batch_size"),
        ({"compile": True, "warmup": 0}, "bench.compile"),
        ({"freeze": True}, "bench.freeze"),
    ],
)
def test_bad_settings_name_the_argument(setting, message):
    # the benchmark names its arguments; bench.py names their keys (test_bench_py_names_the_key_of_a_bad_setting)
    with pytest.raises(ArgumentError) as refused:
        _run(TinyDepthNet(), **setting)
    assert message.removeprefix("bench.") in refused.value.arguments and "bench." not in str(refused.value)


@pytest.mark.parametrize(("overrides", "expected"), [
    (["bench.batch_size=0"], "bench.batch_size=0: must be at least 1"),
    (["bench.device=tpu"], "bench.device='tpu' is not a torch device"),
    (["bench.compile=true", "bench.warmup=0"], "bench.compile=true needs bench.warmup >= 1"),
    (["bench.levers=[fp64]"], "bench.levers=['fp64']: choose among 'fp32 eager'"),
    (["bench.scan_backend=triton"], "bench.scan_backend='triton': choose one of auto, parallel"),
])
def test_bench_py_names_the_key_of_a_bad_setting(overrides, expected, capsys):
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        cfg = compose("bench", overrides=["debug=smoke", "fusion=none", *overrides])
    with pytest.raises(SystemExit) as exit_info:
        run_cli(load_bench_py().measure, cfg)
    lines = capsys.readouterr().err.strip().splitlines()
    assert exit_info.value.code == 2 and len(lines) == 1 and lines[0].startswith(f"error: {expected}"), lines


def test_levers_are_rows_against_the_first():
    rows = benchmark_levers(TinyDepthNet(), levers=["fp32 eager", "fp32 channels_last", "bf16 eager"],
                            image_size=(HEIGHT, WIDTH), batch_size=2, warmup=1, repeats=2, device="cpu")
    assert [row["lever"] for row in rows] == ["fp32 eager", "fp32 channels_last", "bf16 eager"]
    assert [(row["precision"], row["channels_last"]) for row in rows] == [
        ("fp32", False),
        ("fp32", True),
        ("bf16", False),
    ]
    assert rows[0]["speedup"] == {"inference": 1.0, "train_step": 1.0}
    for row in rows[1:]:
        assert row["speedup"]["inference"] == pytest.approx(
            row["inference"]["images_per_s"] / rows[0]["inference"]["images_per_s"])
        assert row["speedup"]["train_step"] == pytest.approx(
            row["train_step"]["images_per_s"] / rows[0]["train_step"]["images_per_s"])
    with pytest.raises(ArgumentError, match=r"^levers=\['fp64 eager'\]: choose among"):
        benchmark_levers(TinyDepthNet(), levers=["fp64 eager"], image_size=(HEIGHT, WIDTH), device="cpu")


def test_lever_rows_start_from_eager_fp32_whatever_the_settings():
    """bench.py passes its own defaults (channels_last + fold_bn on) beside bench.levers=true:
    the "fp32 eager" row must still be eager and each lever set only its own keys."""
    rows = benchmark_levers(TinyDepthNet(), levers=["fp32 eager", "fp32 fold_bn"], image_size=(HEIGHT, WIDTH),
                            batch_size=1, warmup=0, repeats=1, device="cpu", train_step=False,
                            channels_last=True, fold_bn=True, precision="bf16")
    assert [(row["precision"], row["channels_last"], row["fold_bn"]) for row in rows] == [
        ("fp32", False, False), ("fp32", False, True)]


def test_lever_rows_that_reuse_freed_memory_run_last_and_keep_their_order(monkeypatch):
    """The allocator setting cannot be undone in a process: its rows are measured after the others."""
    calls = []

    def fake_benchmark(net, **settings):
        calls.append(settings["reuse_freed_memory"])
        return {"reuse_freed_memory": settings["reuse_freed_memory"], "inference": {"images_per_s": 1.0 + len(calls)},
                "train_step": None}

    monkeypatch.setattr("htmnet.perf.benchmark.benchmark", fake_benchmark)
    names = ["fp32 eager", "fp32 channels_last + fold_bn + fused_attention + reuse_freed_memory", "bf16 eager"]
    rows = benchmark_levers(TinyDepthNet(), levers=names)
    assert calls == [False, False, True]
    assert [row["lever"] for row in rows] == names and [row["reuse_freed_memory"] for row in rows] == [
        False,
        True,
        False,
    ]
    assert [row["speedup"]["inference"] for row in rows] == [1.0, 4.0 / 2.0, 3.0 / 2.0]


class TinyWindowAttentionNet(nn.Module):
    """The depth pixels of 4x4 windows as tokens through timm's Swin window attention (unfused as built)."""

    def __init__(self) -> None:
        super().__init__()
        self.lift = nn.Linear(1, 8)
        self.attention = WindowAttention(dim=8, num_heads=2, window_size=4)

    def forward(self, rgb, depth, mask=None):
        b, _, h, w = depth.shape
        windows = depth.view(b, 1, h // 4, 4, w // 4, 4).permute(0, 2, 4, 3, 5, 1).reshape(-1, 16, 1)
        tokens = self.attention(self.lift(windows))
        return tokens.mean(-1).view(b, h // 4, w // 4, 4, 4).permute(0, 1, 3, 2, 4).reshape(b, 1, h, w)


def test_fused_attention_switches_timm_window_attention_in_the_copy_only():
    net = TinyWindowAttentionNet().eval()
    assert net.attention.fused_attn is False  # timm's default for Swin (experimental)
    record = _run(net, fused_attention=True, repeats=1)
    assert record["fused_attention"] is True and net.attention.fused_attn is False  # the copy, not the net
    fused, _ = _prepare(net, torch.device("cpu"), compile=False, channels_last=False, scan_backend="auto",
                        fused_attention=True)
    assert isinstance(fused.attention, WindowAttentionSDPA) and type(net.attention) is WindowAttention
    depth = torch.rand(2, 1, 8, 12)
    with torch.no_grad():  # the same products: the outputs agree to float rounding
        torch.testing.assert_close(fused(None, depth), net(None, depth), rtol=1e-5, atol=1e-6)
    rows = benchmark_levers(net, levers=["fp32 eager", "fp32 channels_last + fold_bn + fused_attention"],
                            image_size=(8, 12), batch_size=1, warmup=0, repeats=1, device="cpu", train_step=False,
                            fused_attention=True)
    assert [row["fused_attention"] for row in rows] == [False, True]  # the first row unfused, whatever settings say


def test_frozen_compile_gives_the_eager_depth():
    net = TinyDepthNet().eval()
    model, frozen = _prepare(
        net, torch.device("cpu"), compile=True, channels_last=True, scan_backend="auto", freeze=True
    )
    rgb, depth = torch.rand(2, 3, HEIGHT, WIDTH), torch.rand(2, 1, HEIGHT, WIDTH)
    with torch.inference_mode():
        torch.testing.assert_close(frozen(rgb, depth), net(rgb, depth), rtol=1e-5, atol=1e-6)
    record = _run(net, compile=True, freeze=True, repeats=1, train_step=False)
    assert record["compile"] is True and record["freeze"] is True


def test_measure_with_levers_keeps_the_fastest_row(monkeypatch):
    monkeypatch.setattr("htmnet.perf.benchmark.LEVERS", {name: LEVERS[name] for name in ("fp32 eager", "bf16 eager")})
    record = measure(TinyDepthNet(), enabled=False, levers=True, image_size=(HEIGHT, WIDTH), batch_size=2,
                     warmup=1, repeats=2, device="cpu")
    fastest = max(record["levers"], key=lambda row: row["inference"]["images_per_s"])
    assert record["lever"] == fastest["lever"] and record["inference"] == fastest["inference"]
    assert "| bf16 eager |" in format_bench_report(record)
    assert "levers" not in measure(TinyDepthNet(), image_size=(HEIGHT, WIDTH), batch_size=1, repeats=1, device="cpu")
    chosen = measure(TinyDepthNet(), levers=["bf16 eager"], image_size=(HEIGHT, WIDTH), batch_size=1, repeats=1,
                     device="cpu", warmup=0)
    assert [row["lever"] for row in chosen["levers"]] == ["bf16 eager"]
    with pytest.raises(ArgumentError, match="^levers='fp32 eager': give true, false or a list"):
        measure(TinyDepthNet(), levers="fp32 eager", image_size=(HEIGHT, WIDTH), device="cpu")


class TinyMambaNet(nn.Module):
    """The depth pixels as tokens through one Mamba mixer (d_model 4)."""

    def __init__(self) -> None:
        super().__init__()
        self.mixer = Mamba(d_model=4, d_state=2)

    def forward(self, rgb, depth, mask=None):
        tokens = depth.flatten(2).transpose(1, 2).expand(-1, -1, 4)
        return self.mixer(tokens).mean(-1).view_as(depth)


def test_scan_backend_reaches_every_mixer_of_the_copy():
    net = TinyMambaNet()
    record = _run(net, scan_backend="parallel", repeats=1)
    assert record["scan_backend"] == "parallel" and net.mixer.scan_backend == "auto"  # the copy, not the net
    if not torch.cuda.is_available():  # the kernel cannot run on CPU tensors: the mixer's own error says so
        with pytest.raises(UserInputError, match="backend='cuda'"):
            _run(net, scan_backend="cuda", repeats=1)
    with pytest.raises(ArgumentError, match="^scan_backend='triton': choose one of"):
        _run(net, scan_backend="triton")


def test_bench_json_round_trip(tmp_path):
    record = _run(TinyDepthNet(), repeats=1)
    path = write_bench_json(tmp_path / "run", record)
    assert path == tmp_path / "run" / "bench.json"
    assert read_bench_json(path) == json.loads(json.dumps(record))
    assert read_bench_json(path)["inference"]["images_per_s"] == record["inference"]["images_per_s"]
    assert write_bench_json(tmp_path / "run", record).name == "bench-1.json"
    assert not list((tmp_path / "run").glob("*.tmp"))


def test_read_bench_json_rejects_other_files(tmp_path):
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        read_bench_json(broken)
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"params_m": 1.0}))
    with pytest.raises(ValueError, match="not a bench.json"):
        read_bench_json(other)


def test_report_names_device_precision_and_matmul():
    record = _run(TinyDepthNet(), repeats=1)
    report = format_bench_report(record)
    assert record["device_name"] in report and "precision fp32" in report
    size = record["matmul"]["size"]  # 2048 on a free machine; the doubling may stop at 1024 under load
    assert size in (1024, 2048)
    assert f"{record['matmul']['gflops_per_s']:.1f} GFLOP/s dense {size}x{size} float32 matmul" in report
    assert "0.000 M parameters (305 trainable)" in report


def test_bench_py_measures_the_configured_network(tmp_path, capsys):
    bench_cli = load_bench_py()
    overrides = ["debug=smoke", "fusion=none", "bench.image_size=[16,16]", "bench.batch_size=1", "bench.repeats=1",
                 "bench.train_step=false", f"paths.output_dir={tmp_path}"]
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        cfg = compose("bench", overrides=overrides)
    assert cfg.task_name == "bench" and cfg.model.encoder.img_size == [16, 16]  # built at the measured size
    result = bench_cli.measure(cfg)
    record = read_bench_json(tmp_path / "bench.json")
    assert result == {"images_per_s": record["inference"]["images_per_s"]}
    assert record["model"] == "HTMNet" and record["image_size"] == [16, 16] and record["batch_size"] == 1
    assert record["params"] == sum(p.numel() for p in instantiate(cfg.model).parameters())
    assert record["gflops_per_image"] > 0 and set(record["gflops_by_module"]) == {"encoder", "fusion", "decoder"}
    printed = capsys.readouterr().out
    size = record["matmul"]["size"]
    assert f"GFLOP/s dense {size}x{size} float32 matmul" in printed and record["device_name"] in printed


@pytest.mark.slow
def test_profile_train_step_attributes_the_step_to_components(monkeypatch, capsys):
    spec = importlib.util.spec_from_file_location("profile_train_step", REPO_ROOT / "scripts" / "profile_train_step.py")
    profiler_script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(profiler_script)
    monkeypatch.setattr(sys, "argv", ["profile_train_step.py", "--steps", "1", "--warmup", "1", "debug=smoke"])
    profiler_script.main()
    rows = {}
    for line in capsys.readouterr().out.splitlines():
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        if len(cells) == 3 and cells[2].endswith("%"):
            rows[cells[0]] = float(cells[2].rstrip(" %"))
    for part in ("encoder", "fusion", "decoder"):
        assert rows[f"{part} forward"] > 0 and rows[f"{part} backward"] > 0, part
    assert rows["optimizer"] > 0 and "loss forward" in rows
    assert sum(rows.values()) == pytest.approx(100.0, abs=0.5)
    assert rows.get("unattributed backward", 0.0) < 5.0


def test_profile_forward_times_the_module_tree(monkeypatch, capsys):
    spec = importlib.util.spec_from_file_location("profile_forward", REPO_ROOT / "scripts" / "profile_forward.py")
    profiler_script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(profiler_script)
    monkeypatch.setattr(sys, "argv", ["profile_forward.py", "--variant", "lwf4", "--size", "32", "32", "--repeats", "1",
                                      "--under", "fusion", "--depth", "3"])
    profiler_script.main()
    rows = {}
    for line in capsys.readouterr().out.splitlines():
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        if len(cells) == 3 and cells[2].endswith("%"):
            rows[cells[0]] = float(cells[1])
    assert [name for name in rows if "." not in name] == ["encoder", "fusion", "decoder", "whole pass"]
    assert [name for name in rows if name.startswith("fusion.")] == [f"fusion.stages.{i}" for i in range(4)]
    # inclusive times: the stages lie inside the fusion, the components inside the pass
    assert sum(rows[f"fusion.stages.{i}"] for i in range(4)) <= rows["fusion"] * 1.01
    assert 0.8 * rows["whole pass"] < rows["encoder"] + rows["fusion"] + rows["decoder"] <= rows["whole pass"] * 1.01


def test_folded_batch_norms_give_the_same_depth_and_leave_the_network_alone():
    """Every conv-BN pair of BF-4 (timm's ResNet branch, the decoder's units and upsampling) is
    folded; with non-trivial BN statistics the output matches the unfolded network's."""
    from htmnet.models.variants import VARIANTS
    from htmnet.perf.fold import fold_batch_norms

    torch.manual_seed(0)
    net = VARIANTS["bf4"].build().eval()
    norms = [m for m in net.modules() if isinstance(m, nn.BatchNorm2d)]
    for norm in norms:
        norm.running_mean.uniform_(-0.5, 0.5)
        norm.running_var.uniform_(0.5, 2.0)
        norm.weight.data.uniform_(0.5, 1.5)
        norm.bias.data.uniform_(-0.2, 0.2)
    # the head starts at zero: make the output depend on the features
    nn.init.normal_(net.decoder.head[3].weight, std=0.05)
    folded, count = fold_batch_norms(net)
    assert count == len(norms) == 34
    assert not any(isinstance(m, nn.BatchNorm2d) for m in folded.modules())
    assert sum(isinstance(m, nn.BatchNorm2d) for m in net.modules()) == 34
    rgb, depth = torch.rand(2, 3, 64, 96), 0.3 + torch.rand(2, 1, 64, 96)
    mask = torch.zeros_like(depth)
    with torch.inference_mode():
        expected, actual = net(rgb, depth, mask), folded(rgb, depth, mask)
    assert expected.std() > 0.05
    assert torch.allclose(actual, expected, atol=1e-5, rtol=1e-5)


@pytest.mark.slow
def test_bench_py_measures_a_checkpoints_network(smoke_checkpoint, tmp_path):
    """``ckpt_path=`` measures the trained network, loaded without the LightningModule."""
    from htmnet.models.checkpoint import load_network

    bench_cli = load_bench_py()
    stored = load_network(smoke_checkpoint)
    height, width = stored.data["image_size"]
    overrides = [
        "debug=smoke",
        f"ckpt_path={smoke_checkpoint}",
        f"bench.image_size=[{height},{width}]",
        "bench.batch_size=1",
        "bench.repeats=1",
        "bench.warmup=0",
        "bench.train_step=false",
        f"paths.output_dir={tmp_path}",
    ]
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        cfg = compose("bench", overrides=overrides)
    bench_cli.measure(cfg)
    record = read_bench_json(tmp_path / "bench.json")
    assert record["model"] == type(stored.net).__name__ == "SensorMergeNet"
    assert record["params"] == sum(p.numel() for p in stored.net.parameters())
