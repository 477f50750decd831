"""Complete the depth of camera frames with a trained checkpoint.

``python predict.py ckpt_path=CKPT rgb=RGB depth=DEPTH [mask=MASK] [gt=GT] [intrinsics=...] out_dir=DIR``:
one frame (files) or many (folders / globs, paired by frame number); see conf/predict.yaml
and the README ("Using a trained model").
"""
import hydra
from omegaconf import DictConfig, OmegaConf

from htmnet.inference import predict_files
from htmnet.pipeline import run_cli, run_entry_point


def predict(cfg: DictConfig) -> dict[str, int]:
    options = OmegaConf.to_container(cfg, resolve=True)
    del options["task_name"]
    return predict_files(**options)


@hydra.main(version_base="1.3", config_path="conf", config_name="predict")
def main(cfg: DictConfig) -> None:
    run_cli(predict, cfg)


if __name__ == "__main__":
    run_entry_point(main)
