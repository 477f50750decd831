"""Complete the depth of camera frames with a trained checkpoint.

``python predict.py ckpt_path=CKPT rgb=RGB depth=DEPTH [mask=MASK] [gt=GT] [intrinsics=...] out_dir=DIR``:
one frame (files) or many (folders / globs, paired by frame number);
``python predict.py ckpt_path=CKPT camera=realsense`` or ``recording=FILE.db3``: a RealSense
stream. Without ``ckpt_path`` the pretrained model that ships with htmnet completes them
(:mod:`htmnet.pretrained`; one log line says so). See conf/predict.yaml and the README ("Using a trained model").

Torch's idle OpenMP threads sleep here instead of spinning (``OMP_WAIT_POLICY=PASSIVE``, unless
the environment sets it): a spinning thread takes a core from a stream's capture and writing
threads and from every other process, which made the network alone several times slower on a
shared 2-core machine (docs/camera-loop.md). ``GOMP_SPINCOUNT=300000`` restores OpenMP's
default spinning.
"""
import os
import sys

if "torch" not in sys.modules:  # read once, when torch loads its OpenMP runtime (docs/camera-loop.md)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from pathlib import Path

import hydra
from omegaconf import DictConfig, OmegaConf

from htmnet.app.cli import run_cli, run_entry_point
from htmnet.core.errors import UserInputError, named_by_config
from htmnet.infer.frame_files import predict_files
from htmnet.pretrained import checkpoint_or_pretrained

STREAM_SETTINGS = {"camera": None, "recording": None, "skip_frames": None, "every": 1, "max_frames": None,
                   "duration": None, "queue_size": 2}
"""The settings of a RealSense stream, at their defaults."""
USAGE = "python predict.py ckpt_path=CKPT rgb=RGB depth=DEPTH [out_dir=DIR] (or camera=realsense / recording=FILE)"


def check_new_out_dir(out_dir: str, overwrite: bool) -> None:
    """Refuse an ``out_dir`` that already holds files (their frames would be overwritten or mixed with
    this run's, ``frames.csv`` replaced) unless ``overwrite`` is true."""
    if not isinstance(overwrite, bool):
        raise UserInputError(f"overwrite must be true or false, got {overwrite!r}")
    folder = Path(out_dir)
    held = sorted(path.name for path in folder.iterdir()) if folder.is_dir() else []
    if held and not overwrite:
        raise UserInputError(
            f"out_dir={out_dir} already holds {len(held)} files (e.g. {held[0]}); refused, so that they are neither "
            "overwritten nor mixed with this run's: choose a new out_dir, or pass overwrite=true"
        )


def predict(cfg: DictConfig) -> dict[str, int]:
    options = OmegaConf.to_container(cfg, resolve=True)
    del options["task_name"]
    check_new_out_dir(options["out_dir"], options.pop("overwrite"))
    stream = {key: options.pop(key, default) for key, default in STREAM_SETTINGS.items()}
    options["ckpt_path"] = checkpoint_or_pretrained(options["ckpt_path"], USAGE)
    if stream["camera"] is not None or stream["recording"] is not None:
        from htmnet.infer.stream import predict_stream

        with named_by_config({key: f"camera.{key}" for key in stream["camera"] or {}}):  # RealSenseCamera's arguments
            return predict_stream(**stream, **options)
    changed = [key for key, default in STREAM_SETTINGS.items() if stream[key] != default]
    if changed:
        raise UserInputError(f"{changed[0]}= applies to a RealSense stream: add camera=realsense or recording=FILE")
    return predict_files(**options)


@hydra.main(version_base="1.3", config_path="conf", config_name="predict")
def main(cfg: DictConfig) -> None:
    run_cli(predict, cfg)


if __name__ == "__main__":
    run_entry_point(main)
