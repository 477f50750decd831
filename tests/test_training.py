"""End-to-end runs of train.py and eval.py on the synthetic data, as a user runs them: in their own
process where the process is what is checked (DDP's second process, wandb's service process), through the
script's entry point in this process where the run's results, exit status and output are
(:func:`tests.helpers.pipeline.run_script`: no interpreter start-up, no second import of torch and Lightning)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from htmnet.app.pipeline import build_module, evaluate, train
from htmnet.models.sensor_merge import output_depth
from tests.helpers import REPO_ROOT, subprocess_env
from tests.helpers.pipeline import compose_config, run_script

ENV = subprocess_env(PYTHONUNBUFFERED="1", WANDB_MODE="offline")


def run(script: str, *overrides: str, timeout: int = 300) -> subprocess.CompletedProcess:
    result = subprocess.run(
        [sys.executable, str(REPO_ROOT / script), *overrides],
        cwd=REPO_ROOT, env=ENV, capture_output=True, text=True, timeout=timeout,
    )
    if result.returncode != 0:
        raise AssertionError(
            f"{script} {' '.join(overrides)} failed:\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
        )
    return result


def run_in_process(monkeypatch, capsys, script: str, *overrides: str) -> str:
    """``python SCRIPT overrides...`` through the script's entry point in this process
    (:func:`tests.helpers.pipeline.run_script`); its stdout. A failure (a non-zero exit status) raises with the run's
    stdout and stderr."""
    result = run_script(monkeypatch, capsys, script, *overrides)
    if result.returncode != 0:
        raise AssertionError(f"{script} {' '.join(overrides)} failed ({result.returncode}):\n{result.stdout[-3000:]}\n"
                             f"{result.stderr[-3000:]}")
    return result.stdout


def metrics_of(run_dir: Path) -> dict:
    return json.loads((run_dir / "metrics.json").read_text())


def test_smoke_run_writes_checkpoints_metrics_and_images(smoke_run: Path):
    record = metrics_of(smoke_run)
    assert set(record["metrics"]) == {"rmse", "rel", "mae", "delta_1.05", "delta_1.10", "delta_1.25"}
    assert all(isinstance(v, float) for v in record["metrics"].values())
    assert 0 < record["metrics"]["rmse"] < 2.0
    assert record["params"] > 5_000_000
    assert "debug=smoke" in record["overrides"]
    assert (smoke_run / "checkpoints" / "last.ckpt").is_file()
    assert Path(record["checkpoint"]).is_file()
    assert (smoke_run / "csv" / "metrics.csv").is_file()
    assert sorted((smoke_run / "images" / "val").glob("epoch*.png"))


@pytest.mark.slow
def test_resume_from_checkpoint_continues_training(smoke_run: Path, tmp_path: Path, monkeypatch, capsys):
    last = smoke_run / "checkpoints" / "last.ckpt"
    run_in_process(monkeypatch, capsys, "train.py", "debug=smoke", "trainer.max_epochs=3", f"ckpt_path={last}",
                   f"hydra.run.dir={tmp_path}")
    import torch

    resumed = torch.load(tmp_path / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)
    original = torch.load(last, map_location="cpu", weights_only=False)
    assert original["epoch"] == 1 and resumed["epoch"] == 2
    assert resumed["global_step"] == original["global_step"] + 3


@pytest.mark.slow
def test_same_seed_gives_identical_metrics(smoke_run: Path, tmp_path: Path):
    """The task run in this process reproduces the ``train.py`` subprocess bit for bit."""
    results = train(compose_config("train", ["debug=smoke"], tmp_path))
    expected = metrics_of(smoke_run)["metrics"]
    assert metrics_of(tmp_path)["metrics"] == expected
    assert {name: results[name] for name in expected} == pytest.approx(expected, rel=1e-6)


@pytest.mark.slow
def test_channels_last_default_keeps_nhwc_weights_and_nchw_gives_close_metrics(tmp_path: Path):
    """channels_last (the default): the module holds NHWC convolution weights; channels_last=false
    holds NCHW ones, its one-step run's metrics agree with the default format's to float rounding
    (other kernels; both in fp32, where bf16's rounding would hide the comparison; one step, since
    every further step amplifies the rounding: after the smoke run's six, an AVX2 machine's runs
    differed by 3% in delta_1.05), and its checkpoint loads into a default module (a state dict
    is loaded by value)."""
    fp32 = ["debug=smoke", "trainer.precision=32-true", "trainer.max_epochs=1", "trainer.limit_train_batches=1"]
    default_cfg = compose_config("train", fp32, tmp_path / "default")
    default = build_module(default_cfg)
    convolutions = [m.weight for m in default.net.modules() if isinstance(m, torch.nn.Conv2d)]
    assert convolutions and all(w.is_contiguous(memory_format=torch.channels_last) for w in convolutions)
    assert not all(w.is_contiguous() for w in convolutions)
    train(default_cfg)
    expected = metrics_of(tmp_path / "default")["metrics"]  # the six metrics (the pooled extras are finer-grained)
    cfg = compose_config("train", [*fp32, "channels_last=false"], tmp_path / "nchw")
    plain = build_module(cfg)
    assert all(m.weight.is_contiguous() for m in plain.net.modules() if isinstance(m, torch.nn.Conv2d))
    results = train(cfg)
    assert {name: results[name] for name in expected} == pytest.approx(expected, rel=5e-3)
    state = torch.load(tmp_path / "nchw" / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=False)[
        "state_dict"
    ]
    default.load_state_dict(state)


@pytest.mark.slow
def test_eval_of_checkpoint_reproduces_test_metrics(smoke_run: Path, tmp_path: Path, monkeypatch, capsys):
    record = metrics_of(smoke_run)
    stdout = run_in_process(monkeypatch, capsys, "eval.py", "debug=smoke", f"ckpt_path={record['checkpoint']}",
                            f"hydra.run.dir={tmp_path}")
    assert "| RMSE | REL | MAE |" in stdout
    evaluated = metrics_of(tmp_path)["metrics"]
    for name, value in record["metrics"].items():
        assert evaluated[name] == pytest.approx(value, rel=1e-5, abs=1e-6)


@pytest.mark.parametrize("overrides", [(), ("fusion=layerwise", "bfm.depth=6")], ids=["default", "layerwise"])
@pytest.mark.slow
def test_fast_dev_run(overrides, tmp_path: Path, monkeypatch, capsys):
    stdout = run_in_process(monkeypatch, capsys, "train.py", *overrides, "trainer.fast_dev_run=true",
                            "data.image_size=[64,80]", "data.batch_size=2", "data.num_workers=0",
                            f"hydra.run.dir={tmp_path}")
    assert "test/rmse" in stdout


@pytest.mark.parametrize("model", ["raw_depth", "inpaint"])
def test_baselines_evaluate_without_checkpoint(model: str, tmp_path: Path, capsys):
    evaluate(compose_config("eval", [f"model={model}", "debug=smoke"], tmp_path))
    assert "| RMSE |" in capsys.readouterr().out
    assert metrics_of(tmp_path)["params"] == 0


@pytest.mark.slow
def test_user_errors_are_one_line(tmp_path: Path, monkeypatch, capsys):
    result = run_script(
        monkeypatch, capsys, "eval.py", "ckpt_path=/nonexistent/model.ckpt", "debug=smoke", f"hydra.run.dir={tmp_path}"
    )
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1].startswith("error: checkpoint not found: /nonexistent/model.ckpt")
    assert "Traceback" not in result.stderr
    result = run_script(monkeypatch, capsys, "eval.py", "debug=smoke", f"hydra.run.dir={tmp_path}")
    assert result.returncode == 2 and "pass ckpt_path=" in result.stderr


@pytest.mark.slow
def test_ddp_two_cpu_processes(tmp_path: Path):
    run("train.py", "debug=smoke", "trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2",
        "trainer.sync_batchnorm=false", f"hydra.run.dir={tmp_path}", timeout=600)
    record = metrics_of(tmp_path)
    assert record["metrics"]["rmse"] > 0
    assert (tmp_path / "checkpoints" / "last.ckpt").is_file()


@pytest.mark.slow
def test_eval_on_real_cleargrasp_frames(smoke_checkpoint: Path, cleargrasp_sample: Path, tmp_path: Path, monkeypatch,
                                       capsys):
    data = ["data=cleargrasp", f"data.root={cleargrasp_sample}", "data.split=real-val", "data.num_workers=0",
            "data.image_size=[96,128]"]

    def run(script, *overrides):
        return run_in_process(monkeypatch, capsys, script, *overrides)

    stdout = run("eval.py", *data, f"ckpt_path={smoke_checkpoint}", f"hydra.run.dir={tmp_path / 'htmnet'}")
    assert "| RMSE | REL | MAE |" in stdout
    record = metrics_of(tmp_path / "htmnet")
    assert record["extra"]["num_images"] == 3 and record["extra"]["skipped"] == 0
    assert record["checkpoint"] == str(smoke_checkpoint)
    run("eval.py", *data, "model=raw_depth", f"hydra.run.dir={tmp_path / 'raw'}")
    raw = metrics_of(tmp_path / "raw")["metrics"]
    # raw sensor depth on the real transparent objects is mostly holes or background (ClearGrasp)
    assert raw["rmse"] > 0.1 and raw["delta_1.05"] < 50
    run("eval.py", *data, "model=inpaint", f"hydra.run.dir={tmp_path / 'inpaint'}")
    assert metrics_of(tmp_path / "inpaint")["metrics"]["rmse"] < raw["rmse"]


@pytest.mark.slow
def test_tensorboard_logger_records_scalars_and_pictures(tmp_path: Path, monkeypatch, capsys):
    run_in_process(monkeypatch, capsys, "train.py", "debug=smoke", "logger=tensorboard", f"hydra.run.dir={tmp_path}")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tmp_path / "tensorboard"), size_guidance={"images": 0}).Reload()
    for tag in ("train/loss_step", "val/rmse", "val/delta_1.05", "test/rmse"):
        assert tag in events.Tags()["scalars"], tag
    assert "val/prediction" in events.Tags()["images"]


@pytest.mark.slow
def test_wandb_logger_runs_offline(tmp_path: Path):
    run("train.py", "debug=smoke", "logger=wandb", f"hydra.run.dir={tmp_path}")
    assert list((tmp_path / "wandb").glob("offline-run-*/run-*.wandb"))


@pytest.mark.slow
def test_cross_dataset_eval_uses_the_evaluated_datasets_range_and_mask(smoke_checkpoint: Path, tmp_path: Path,
                                                                       monkeypatch, capsys):
    # The smoke checkpoint was trained on the synthetic scenes (depth range 0.3 - 1.5 m). Evaluated
    # on ClearPose's new-background split it must use ClearPose's range (0 - 10 m) and its
    # transparent-object mask (here: label ids other than the opaque id 2).
    import torch

    from htmnet.data.clearpose import ClearPoseDataset
    from htmnet.train.metrics import DepthMetrics
    from htmnet.train.module import DepthCompletionModule
    from tests.helpers.fixtures import write_clearpose

    root = tmp_path / "clearpose"
    write_clearpose(root, {(1, 5): ["000000"], **{(n, 6): ["000000"] for n in (4, 5, 6, 7)}})
    run_in_process(
        monkeypatch,
        capsys,
        "eval.py",
        "data=clearpose",
        f"data.root={root}",
        "data.split=new-background",
        "data.opaque_ids=[2]",
        "data.image_size=[48,64]",
        "data.num_workers=0",
        f"ckpt_path={smoke_checkpoint}",
        f"hydra.run.dir={tmp_path / 'eval'}",
    )
    record = metrics_of(tmp_path / "eval")
    assert (record["data"], record["split"], record["trained_on"]) == ("ClearPoseDataModule", "new-background",
                                                                       "SyntheticDataModule")
    assert record["depth_range"] == [0.0, 10.0] and record["extra"]["num_images"] == 5

    net = DepthCompletionModule.from_checkpoint(smoke_checkpoint).net
    dataset = ClearPoseDataset(root, "new-background", opaque_ids=[2], image_size=(48, 64))
    batch = {
        key: torch.stack([dataset[i][key] for i in range(len(dataset))]) for key in ("rgb", "depth", "depth_gt", "mask")
    }
    with torch.no_grad():
        pred = output_depth(net(batch["rgb"], batch["depth"], batch["mask"]))
    expected = DepthMetrics("tdcnet", 0.0, 10.0)
    expected.update(pred, batch["depth_gt"], batch["mask"])
    for name, value in expected.compute().items():
        if name in record["metrics"]:
            assert record["metrics"][name] == pytest.approx(float(value), rel=1e-5, abs=1e-6), name
    assert record["extra"]["num_pixels"] == int(expected.compute()["num_pixels"])
