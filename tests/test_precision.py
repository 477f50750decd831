"""The main job's settings that follow the machine: bf16 autocast where it computes bf16 natively,
loader workers for the generated scenes beside a GPU only."""
from __future__ import annotations

import torch

from htmnet.core import device
from tests.helpers.pipeline import compose_config


def test_fastest_precision_follows_native_bf16(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    monkeypatch.setattr(torch.backends.mps, "is_available", lambda: False)
    for amx, avx512_bf16, expected in [(True, False, "bf16-mixed"), (False, True, "bf16-mixed"), (False, False, "32-true")]:
        monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda amx=amx: amx, raising=False)
        monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda v=avx512_bf16: v, raising=False)
        assert device.fastest_precision() == expected
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda: False)
    assert device.fastest_precision() == "32-true"  # a GPU without bf16 (the CPU's AMX does not count)


def test_main_job_resolves_it_and_an_override_wins(tmp_path, monkeypatch):
    import htmnet.app.pipeline  # noqa: F401  registers the resolver, as the entry points do

    monkeypatch.setattr(device, "has_native_bf16", lambda: True)
    assert compose_config("train", [], tmp_path).trainer.precision == "bf16-mixed"
    monkeypatch.setattr(device, "has_native_bf16", lambda: False)
    assert compose_config("train", [], tmp_path).trainer.precision == "32-true"
    assert compose_config("train", ["trainer.precision=32-true"], tmp_path).trainer.precision == "32-true"
    assert compose_config("train", ["experiment=transcg"], tmp_path).trainer.precision == "32-true"  # paper presets: fp32


def test_generator_workers_beside_a_gpu_only(tmp_path, monkeypatch):
    import htmnet.app.pipeline  # noqa: F401  registers the resolver, as the entry points do

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert device.generator_workers() == 0
    assert compose_config("train", [], tmp_path).data.num_workers == 0
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert compose_config("train", [], tmp_path).data.num_workers == 2
    assert compose_config("train", ["data.num_workers=1"], tmp_path).data.num_workers == 1
    assert compose_config("train", ["data=transcg", "data.root=x"], tmp_path).data.num_workers == 4  # file datasets: their own


def test_validation_and_test_predict_in_fp32_under_bf16_autocast(tmp_path):
    from htmnet.app.pipeline import build_module
    from htmnet.models.sensor_merge import output_depth

    module = build_module(compose_config("train", ["debug=smoke"], tmp_path)).eval()
    generator = torch.Generator().manual_seed(0)
    batch = {"rgb": torch.rand(2, 3, 64, 80, generator=generator),
             "depth": 0.5 + torch.rand(2, 1, 64, 80, generator=generator),
             "mask": torch.rand(2, 1, 64, 80, generator=generator) > 0.8}
    with torch.no_grad():
        plain = output_depth(module._predict(batch))
        with torch.autocast("cpu", dtype=torch.bfloat16):
            evaluated = output_depth(module._predict_fp32(batch))
            mixed = output_depth(module._predict(batch))
    assert evaluated.dtype == torch.float32 and torch.equal(evaluated, plain)
    assert not torch.equal(mixed.float(), plain)  # the training steps' autocast does change the figures
