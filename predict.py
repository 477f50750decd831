"""Complete the depth of camera frames with a trained checkpoint.

``python predict.py ckpt_path=CKPT rgb=RGB depth=DEPTH [mask=MASK] [gt=GT] [intrinsics=...] out_dir=DIR``:
one frame (files) or many (folders / globs, paired by frame number);
``python predict.py ckpt_path=CKPT camera=realsense`` or ``recording=FILE.db3``: a RealSense
stream. See conf/predict.yaml and the README ("Using a trained model").
"""
import hydra
from omegaconf import DictConfig, OmegaConf

from htmnet.app.pipeline import run_cli, run_entry_point
from htmnet.core.errors import UserInputError, named_by_config
from htmnet.infer.frame_files import predict_files

STREAM_SETTINGS = {"camera": None, "recording": None, "skip_frames": None, "every": 1, "max_frames": None,
                   "duration": None, "queue_size": 2}
"""The settings of a RealSense stream, at their defaults."""


def predict(cfg: DictConfig) -> dict[str, int]:
    options = OmegaConf.to_container(cfg, resolve=True)
    del options["task_name"]
    stream = {key: options.pop(key, default) for key, default in STREAM_SETTINGS.items()}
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
