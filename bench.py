"""Measure a network's size and speed: ``python bench.py [GROUP=OPTION] [bench.KEY=VALUE] [ckpt_path=CKPT]``.

Prints the device and precision used, parameters, counted GFLOPs per image, inference images/s,
the achieved GFLOP/s beside the device's dense matmul GFLOP/s, the training step and peak memory,
and writes them as bench.json in the run folder (see conf/bench.yaml and htmnet.perf.benchmark).
"""
import hydra
from hydra.utils import instantiate
from omegaconf import DictConfig

from htmnet.app.cli import measure_as_configured, run_cli, run_entry_point
from htmnet.models.checkpoint import load_network
from htmnet.perf.report import format_bench_report, write_bench_json


def measure(cfg: DictConfig) -> dict[str, float]:
    """Benchmark the configured network (or the checkpoint's) and write bench.json."""
    net = load_network(cfg.ckpt_path).net if cfg.ckpt_path else instantiate(cfg.model)
    record = measure_as_configured(net, cfg)
    path = write_bench_json(cfg.paths.output_dir, record)
    print(format_bench_report(record))
    print(f"written to {path}")
    return {"images_per_s": record["inference"]["images_per_s"]}


@hydra.main(version_base="1.3", config_path="conf", config_name="bench")
def main(cfg: DictConfig) -> float | None:
    return run_cli(measure, cfg)


if __name__ == "__main__":
    run_entry_point(main)
