"""Export a trained checkpoint to ONNX and check it against PyTorch through onnxruntime.

``python export.py ckpt_path=CKPT [output=MODEL.onnx] [dynamic=true] [height=H width=W]``:
prints the largest difference in metres; see conf/export.yaml and the README ("Using a trained model").
"""
import hydra
from omegaconf import DictConfig

from htmnet.app.cli import run_cli, run_entry_point
from htmnet.core.errors import named_by_config
from htmnet.infer.onnx_export import export_checkpoint

CHECK_KEYS = {"check_rgb": "check.rgb", "check_depth": "check.depth", "depth_scale": "check.depth_scale",
              "tolerance": "check.tolerance", "shared_data": "check.shared_data"}
"""The config key of each argument of :func:`export_checkpoint` that is not named like it."""


def export(cfg: DictConfig) -> dict[str, float]:
    with named_by_config(CHECK_KEYS):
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
