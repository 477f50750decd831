"""Weights that ship (:mod:`htmnet.pretrained`): packing a checkpoint as safetensors + YAML, loading
it by name without unpickling, ``predict.py`` / ``eval.py`` / ``htmnet.load()`` on it, and
``train.py init_from=`` fine-tuning from it.

The packed model here is the shared smoke run's checkpoint, packed in fp16 (the shipping dtype)
into a test folder that ``HTMNET_PRETRAINED_DIR`` makes the one the name ``pretrained`` stands for.
"""
from __future__ import annotations

import json
import pickle
import re
import runpy
import sys
from pathlib import Path

import lightning as L
import numpy as np
import pytest
import torch
import yaml

import htmnet
from htmnet.app.pipeline import evaluate, train
from htmnet.app.real_eval import evaluate_frames, evaluate_native, mean_figures, shared_frames
from htmnet.core.errors import UserInputError
from htmnet.data.io import read_exr_depth, read_rgb
from htmnet.infer.completer import DepthCompleter
from htmnet.models.checkpoint import load_network
from htmnet.pretrained import DIR_VARIABLE, PRETRAINED, has_pretrained, load_packed, read_packed, save_packed
from htmnet.pretrained.__main__ import main as pack_main
from tests.helpers import REPO_ROOT
from tests.helpers.pipeline import compose_config


@pytest.fixture(scope="module")
def packed_dir(smoke_checkpoint: Path, tmp_path_factory) -> Path:
    """The smoke checkpoint packed in fp16 by ``python -m htmnet.pretrained pack``'s code, as htmnet.safetensors."""
    folder = tmp_path_factory.mktemp("pretrained")
    assert pack_main(["pack", str(smoke_checkpoint), "--out", str(folder / "htmnet.safetensors")]) == 0
    return folder


@pytest.fixture
def shipped(packed_dir: Path, monkeypatch) -> Path:
    """``pretrained`` names the packed smoke model for the test."""
    monkeypatch.setenv(DIR_VARIABLE, str(packed_dir))
    return packed_dir


def _frame80_completion(completer: DepthCompleter, frame80) -> np.ndarray:
    return completer.complete(read_rgb(frame80["rgb"]), read_exr_depth(frame80["depth"]))


def test_safetensors_round_trip_fp32_exact_fp16_rounded(smoke_checkpoint, tmp_path):
    stored = load_network(smoke_checkpoint)
    original = stored.net.state_dict()
    for dtype in (torch.float32, torch.float16):
        path = tmp_path / f"{dtype}".replace("torch.", "") / "model.safetensors"
        weights, config_path = save_packed(stored.net, stored.config, stored.hyper_parameters, path, dtype=dtype)
        tensors, description = read_packed(weights)
        assert config_path == path.with_suffix(".yaml") and description["dtype"] == str(dtype)[6:]
        assert tensors.keys() == original.keys()
        loaded = load_packed(weights).net.state_dict()
        for key, value in original.items():
            stored_dtype = dtype if value.is_floating_point() else value.dtype
            assert tensors[key].dtype == stored_dtype, key
            assert loaded[key].dtype == value.dtype, key  # the rebuilt network computes in fp32 again
            assert torch.equal(loaded[key], value.to(stored_dtype).to(value.dtype)), key
        floats = [v for v in original.values() if v.is_floating_point() and v.abs().max() > 0]
        if dtype == torch.float16:  # rounding happened, within fp16's half unit in the last place
            assert any(not torch.equal(loaded[k], v) for k, v in original.items() if v.is_floating_point())
            assert all(torch.allclose(loaded[k], v, rtol=2**-11, atol=6e-8) for k, v in original.items()
                       if v.is_floating_point())
        assert floats
    # the YAML is plain data: the run folder's machine paths are left out, the network config kept
    description = yaml.safe_load(path.with_suffix(".yaml").read_text())
    assert "paths" not in description["config"] and "default_root_dir" not in description["config"]["trainer"]
    assert "ckpt_path" not in description["config"] and "init_from" not in description["config"]
    assert description["config"]["model"] == stored.config["model"]
    assert description["hyper_parameters"]["depth_max"] == stored.hyper_parameters["depth_max"]


@pytest.mark.slow
def test_loading_packed_weights_unpickles_nothing(packed_dir, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("a packed model must load without unpickling")

    monkeypatch.setattr(pickle, "loads", refuse)
    monkeypatch.setattr(pickle, "load", refuse)
    monkeypatch.setattr(pickle, "Unpickler", refuse)
    monkeypatch.setattr(torch, "load", refuse)
    stored = load_network(packed_dir / "htmnet.safetensors")
    assert sum(p.numel() for p in stored.net.parameters()) > 0


def test_pack_refuses_to_replace_and_damaged_files_are_one_line(packed_dir, smoke_checkpoint, tmp_path, capsys):
    assert pack_main(["pack", str(smoke_checkpoint), "--out", str(packed_dir / "htmnet.safetensors")]) == 2
    assert "exists; pass --replace" in capsys.readouterr().err
    truncated = tmp_path / "htmnet.safetensors"
    truncated.write_bytes((packed_dir / "htmnet.safetensors").read_bytes()[:1000])
    (tmp_path / "htmnet.yaml").write_text((packed_dir / "htmnet.yaml").read_text())
    with pytest.raises(UserInputError, match="cannot read the weights"):
        load_network(truncated)
    (tmp_path / "htmnet.yaml").unlink()
    with pytest.raises(UserInputError, match="htmnet.yaml is missing beside it"):
        load_network(truncated)


def test_pack_stores_the_merge_rule_and_working_size_the_card_was_measured_with(smoke_checkpoint, tmp_path, frame80):
    out = tmp_path / "htmnet.safetensors"
    assert pack_main(["pack", str(smoke_checkpoint), "--out", str(out), "--merge", "select",
                      "--image-size", "128", "171"]) == 0
    description = yaml.safe_load(out.with_suffix(".yaml").read_text())
    assert description["inference"] == {"image_size": [128, 171]}
    assert description["config"]["model"]["merge"] == "select"
    assert description["config"]["data"]["image_size"] == load_network(smoke_checkpoint).data["image_size"]
    packed = htmnet.load(out)
    assert packed.merge == "select" and packed.image_size == (128, 171)
    asked = htmnet.load(out, image_size=(96, 128), merge="blend")  # what a user asks for wins
    assert asked.merge == "blend" and asked.image_size == (96, 128)
    original = htmnet.load(smoke_checkpoint)
    assert original.merge == "blend" and original.image_size == tuple(load_network(smoke_checkpoint).data["image_size"])
    same = DepthCompleter.from_checkpoint(smoke_checkpoint, image_size=(128, 171), merge="select")
    np.testing.assert_allclose(_frame80_completion(packed, frame80), _frame80_completion(same, frame80), atol=2e-3)
    assert np.abs(_frame80_completion(packed, frame80) - _frame80_completion(original, frame80)).max() > 1e-3
    description["inference"]["image_size"] = [128]
    out.with_suffix(".yaml").write_text(yaml.safe_dump(description))
    with pytest.raises(UserInputError, match=r"htmnet.yaml: inference.image_size must be \[H, W\]"):
        htmnet.load(out)


def test_no_shipped_weights_is_one_line_saying_how_to_pack(tmp_path, monkeypatch):
    monkeypatch.setenv(DIR_VARIABLE, str(tmp_path))
    with pytest.raises(UserInputError, match="ships no pretrained weights.*python -m htmnet.pretrained pack CKPT"):
        htmnet.load()


def test_htmnet_load_without_a_path_completes_like_the_checkpoint(shipped, smoke_checkpoint, frame80):
    from_checkpoint = _frame80_completion(DepthCompleter.from_checkpoint(smoke_checkpoint), frame80)
    completed = _frame80_completion(htmnet.load(), frame80)
    assert completed.shape == (720, 1280) and completed.dtype == np.float32
    # fp16 weights: the completed depth moves by well under a millimetre
    difference = np.abs(completed - from_checkpoint)
    assert 0 < difference.max() < 1e-3, difference.max()


def test_predict_without_ckpt_path_uses_the_shipped_model_and_says_so(shipped, smoke_checkpoint, frame80, tmp_path,
                                                                      monkeypatch, capsys):
    out_dir = tmp_path / "out"
    monkeypatch.setattr(
        sys, "argv", ["predict.py", f"rgb={frame80['rgb']}", f"depth={frame80['depth']}", f"out_dir={out_dir}"]
    )
    monkeypatch.chdir(REPO_ROOT)
    runpy.run_path(str(REPO_ROOT / "predict.py"), run_name="__main__")
    said = [line for line in capsys.readouterr().out.splitlines() if "pretrained model shipped with htmnet" in line]
    assert len(said) == 1 and said[0].endswith(
        f"no ckpt_path given: using the pretrained model shipped with htmnet ({shipped / 'htmnet.safetensors'})"
    ), said
    predicted = np.load(next(out_dir.glob("*_depth.npy")))
    expected = _frame80_completion(DepthCompleter.from_checkpoint(shipped / "htmnet.safetensors"), frame80)
    np.testing.assert_allclose(predicted, expected, atol=1e-6)


@pytest.mark.slow
def test_eval_by_name_scores_the_shipped_model_like_its_checkpoint(
    shipped, smoke_checkpoint, cleargrasp_sample, tmp_path
):
    figures = {}
    for name, ckpt in (("checkpoint", smoke_checkpoint), ("pretrained", PRETRAINED)):
        cfg = compose_config(
            "eval",
            [
                "debug=smoke",
                "data=cleargrasp",
                f"data.root={cleargrasp_sample}",
                "data.split=real-val",
                "data.val_split=real-val",
                f"ckpt_path={ckpt}",
                "native=true",
            ],
            tmp_path / name,
        )
        evaluate_native(cfg)
        record = json.loads((tmp_path / name / "real_frames.json").read_text())
        assert record["checkpoint"] == str(ckpt)
        figures[name] = record["mean"]["model"]
    assert np.isfinite(figures["pretrained"]["rmse"])
    # fp16 weights of this barely trained smoke network: the same figures to half a millimetre (the
    # shipped model's own difference is measured by the pack command, docs/pretrained.md)
    for figure in ("rmse", "mae", "kept_rmse"):
        assert figures["pretrained"][figure] == pytest.approx(figures["checkpoint"][figure], abs=5e-4)
    # the synthetic test split through eval.py's Lightning path, by name too
    results = evaluate(compose_config("eval", ["debug=smoke", f"ckpt_path={PRETRAINED}"], tmp_path / "synthetic"))
    assert 0 < results["rmse"] < 1


def _network_at_fit_start(monkeypatch, overrides, output_dir) -> dict[str, torch.Tensor]:
    """train.py's task run up to ``trainer.fit``; returns the network's weights as fit receives them."""
    seen = {}

    def fit(trainer, module, *args, **kwargs):
        seen.update({k: v.clone() for k, v in module.net.state_dict().items()})

    monkeypatch.setattr(L.Trainer, "fit", fit)
    train(compose_config("train", ["debug=smoke", "test_after_fit=false", "logger=none", *overrides], output_dir))
    return seen


@pytest.mark.slow
def test_init_from_starts_training_from_the_given_weights(shipped, smoke_checkpoint, monkeypatch, tmp_path):
    packed = load_packed(shipped / "htmnet.safetensors").net.state_dict()
    original = load_network(smoke_checkpoint).net.state_dict()
    fresh = _network_at_fit_start(monkeypatch, ["seed=7"], tmp_path / "fresh")
    for source, expected in ((PRETRAINED, packed), (str(smoke_checkpoint), original)):
        started = _network_at_fit_start(monkeypatch, ["seed=7", f"init_from={source}"], tmp_path / "init")
        assert started.keys() == expected.keys()
        for key, value in expected.items():
            assert torch.equal(started[key], value), key
    changed = [
        key for key, value in fresh.items() if value.is_floating_point() and not torch.equal(value, original[key])
    ]
    assert len(changed) > len(fresh) // 2  # without init_from the network starts elsewhere


def test_init_from_another_network_is_one_line(shipped, monkeypatch, tmp_path):
    with pytest.raises(UserInputError, match="init_from=pretrained: its network differs from this run's"):
        _network_at_fit_start(monkeypatch, ["bfm.depth=2", f"init_from={PRETRAINED}"], tmp_path)


def test_synthetic_long_is_the_default_job_on_16x_the_scenes(tmp_path):
    default = compose_config("train", [], tmp_path)
    long = compose_config("train", ["experiment=synthetic_long"], tmp_path)
    steps = long.data.num_train // long.data.batch_size * long.trainer.max_epochs
    assert steps == 2560 == 16 * default.data.num_train // default.data.batch_size * default.trainer.max_epochs
    assert long.model == default.model and long.loss == default.loss and long.scheduler == default.scheduler
    assert list(long.data.image_size) == [96, 128] and long.task_name == "train"


def test_shipped_model_scores_the_model_cards_figure_on_the_shared_frames(shared_data, monkeypatch):
    """Once weights ship in the package, htmnet.load() gives docs/pretrained.md's real-frame figure."""
    monkeypatch.delenv(DIR_VARIABLE, raising=False)
    if not has_pretrained():
        pytest.skip("no weights ship in src/htmnet/pretrained/ yet (docs/pretrained.md, Status)")
    card = (REPO_ROOT / "docs" / "pretrained.md").read_text()
    stated = re.search(r"mean object-mask RMSE on the shared real frames: \*\*([0-9.]+) mm\*\*", card)
    assert stated, (
        "docs/pretrained.md must state the shipped model's 'mean object-mask RMSE on the shared real frames: **N mm**'"
    )
    records = evaluate_frames(htmnet.load(), shared_frames(shared_data))
    assert 1000 * mean_figures(records)["model"]["rmse"] == pytest.approx(float(stated.group(1)), abs=0.05)
