"""Export a trained checkpoint to ONNX and check it against PyTorch through onnxruntime.

``python export.py ckpt_path=CKPT [output=MODEL.onnx] [dynamic=true] [height=H width=W]``:
prints the largest difference in metres; see conf/export.yaml and the README ("Using a trained model").
"""
import hydra
from omegaconf import DictConfig

from htmnet.infer.completer import export_checkpoint
from htmnet.app.pipeline import run_cli, run_entry_point


def export(cfg: DictConfig) -> dict[str, float]:
    return export_checkpoint(
        cfg.ckpt_path,
        output=cfg.output,
        height=cfg.height,
        width=cfg.width,
        dynamic=cfg.dynamic,
        optimize=cfg.optimize,
        check_rgb=cfg.check.rgb,
        check_depth=cfg.check.depth,
        depth_scale=cfg.check.depth_scale,
        tolerance=cfg.check.tolerance,
        shared_data=cfg.check.shared_data,
    )


@hydra.main(version_base="1.3", config_path="conf", config_name="export")
def main(cfg: DictConfig) -> None:
    run_cli(export, cfg)


if __name__ == "__main__":
    run_entry_point(main)
