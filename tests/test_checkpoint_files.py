"""Checkpoints are data, never code; old ones still load; a newer format is refused by name.

``tests/fixtures/checkpoint-format0.ckpt`` is a real ``last.ckpt`` of the code before checkpoints
were read as data only (format 0: no format number, numpy's RNG state pickled as an array),
written by ``train.py debug=smoke model=htmnet fusion=none decoder=plain
encoder.channels=[2,4,8,16] encoder.swin_depths=[1,1,1,1] encoder.swin_num_heads=[1,1,1,1]
encoder.window_size=2 decoder.up_channels=[4,4,4,4] data.image_size=[32,32]
trainer.limit_val_batches=1 trainer.limit_test_batches=1 logger=none callbacks.validation_images=null``
(Lightning 2.6.6, torch 2.14 CPU). The figures below were recorded from it with that code.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch

from htmnet.core.errors import UserInputError
from htmnet.models.checkpoint import CHECKPOINT_FORMAT, FORMAT_KEY, load_network, read_checkpoint
from htmnet.train.checkpointing import AtomicCheckpointIO, set_rng_states
from tests.helpers import REPO_ROOT
from tests.helpers.pipeline import run_script

FORMAT_0 = REPO_ROOT / "tests" / "fixtures" / "checkpoint-format0.ckpt"
RECORDED_OUTPUT_SUM = 1016.7869243621826  # the network's output on golden_input(), summed in float64, by the old loader


def golden_input() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    rgb = torch.linspace(0, 1, 3 * 32 * 32).reshape(1, 3, 32, 32)
    return rgb, torch.full((1, 1, 32, 32), 0.8), torch.zeros(1, 1, 32, 32)


class RunsAShellCommand:
    """Unpickling this runs ``command`` (what a malicious ``.ckpt`` carries)."""

    def __init__(self, command: str) -> None:
        self.command = command

    def __reduce__(self):
        return os.system, (self.command,)


def malicious_checkpoint(path: Path, marker: Path) -> Path:
    """A whole htmnet checkpoint (the golden one's contents) plus a pickled ``os.system("touch marker")``."""
    contents = torch.load(FORMAT_0, map_location="cpu", weights_only=False)  # the trusted fixture
    contents["hyper_parameters"]["note"] = RunsAShellCommand(f"touch {marker}")
    torch.save(contents, path)
    return path


@pytest.mark.slow
def test_a_checkpoint_carrying_code_is_refused_by_predict_and_the_code_does_not_run(tmp_path: Path, monkeypatch,
                                                                                   capsys):
    import cv2

    marker = tmp_path / "the-code-ran"
    evil = malicious_checkpoint(tmp_path / "shared.ckpt", marker)
    assert not marker.exists()
    cv2.imwrite(str(tmp_path / "rgb.png"), np.full((32, 32, 3), 90, np.uint8))
    cv2.imwrite(str(tmp_path / "depth.png"), np.full((32, 32), 800, np.uint16))
    result = run_script(monkeypatch, capsys, "predict.py", f"ckpt_path={evil}", f"rgb={tmp_path / 'rgb.png'}",
                        f"depth={tmp_path / 'depth.png'}", f"out_dir={tmp_path / 'out'}")
    assert result.returncode == 2, result.stderr[-3000:]
    assert "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines()[-1] == (
        f"error: {evil}: refused, it holds pickled objects, not only weights and settings (posix.system); loading it "
        "could run code, so it is not loaded: use a checkpoint written by `python train.py` from a source you trust")
    assert not marker.exists() and not (tmp_path / "out").exists()
    # the same file read the unsafe way runs the command: the test's checkpoint is really malicious
    torch.load(evil, weights_only=False)
    assert marker.exists()


def test_a_checkpoint_of_format_0_still_loads_to_its_recorded_network():
    checkpoint = read_checkpoint(FORMAT_0, resumable=True)
    assert FORMAT_KEY not in checkpoint and checkpoint["global_step"] == 6
    assert isinstance(checkpoint["callbacks"]["RngStateCheckpoint"]["rng"]["numpy"][1], np.ndarray)
    stored = load_network(FORMAT_0)
    assert type(stored.net).__name__ == "HTMNet" and stored.data["image_size"] == [32, 32]
    with torch.no_grad():
        output = stored.net(*golden_input())
    assert output.shape == (1, 1, 32, 32)
    assert output.double().sum().item() == pytest.approx(RECORDED_OUTPUT_SUM, rel=1e-6)
    # its numpy RNG state (a tuple holding an array) restores as it did
    set_rng_states(checkpoint["callbacks"]["RngStateCheckpoint"]["rng"])
    drawn = np.random.rand(4)
    np.random.set_state(checkpoint["callbacks"]["RngStateCheckpoint"]["rng"]["numpy"])
    assert np.array_equal(drawn, np.random.rand(4))


def test_checkpoints_are_written_as_plain_data_with_their_format_number(tmp_path: Path):
    from htmnet.train.checkpointing import rng_states

    contents = torch.load(FORMAT_0, map_location="cpu", weights_only=False)
    contents["callbacks"]["RngStateCheckpoint"]["rng"] = rng_states()
    path = tmp_path / "new.ckpt"
    AtomicCheckpointIO().save_checkpoint(contents, path)
    assert torch.serialization.get_unsafe_globals_in_checkpoint(path) == []  # nothing but tensors and plain data
    assert torch.load(path, weights_only=True)[FORMAT_KEY] == CHECKPOINT_FORMAT
    assert read_checkpoint(path, resumable=True)["global_step"] == 6


def test_a_checkpoint_of_a_newer_format_is_refused_by_name(tmp_path: Path):
    contents = torch.load(FORMAT_0, map_location="cpu", weights_only=False)
    path = tmp_path / "future.ckpt"
    torch.save({**contents, FORMAT_KEY: CHECKPOINT_FORMAT + 1}, path)
    with pytest.raises(UserInputError) as error:
        load_network(path)
    assert str(error.value) == (f"{path}: written by a newer htmnet ({FORMAT_KEY}={CHECKPOINT_FORMAT + 1}; this "
                                f"version reads up to {CHECKPOINT_FORMAT}): upgrade htmnet to load it")


def test_any_pickled_object_is_refused_by_name_and_a_damaged_pickle_by_its_reason(tmp_path: Path):
    contents = torch.load(FORMAT_0, map_location="cpu", weights_only=False)
    torch.save({**contents, "output_dir": Path("/runs/1")}, tmp_path / "with-a-path.ckpt")
    (tmp_path / "text.ckpt").write_bytes(b"model: htmnet\n")
    with pytest.raises(UserInputError, match=r"with-a-path.ckpt: refused, it holds pickled objects, not only weights "
                                             r"and settings \(pathlib.PosixPath\); loading it could run code"):
        read_checkpoint(tmp_path / "with-a-path.ckpt")
    with pytest.raises(UserInputError) as error:
        read_checkpoint(tmp_path / "text.ckpt")
    assert str(error.value) == (f"{tmp_path / 'text.ckpt'}: cannot read checkpoint (UnpicklingError: Unsupported "
                                "operand 109); it is truncated or damaged, use another .ckpt (e.g. the epoch "
                                "checkpoint beside it)")  # torch's advice to load it unsafely is not passed on
