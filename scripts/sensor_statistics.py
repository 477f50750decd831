"""How real RGB-D frames fail on glass, and how the built-in scenes compare: one Markdown table.

    PYTHONPATH=src python scripts/sensor_statistics.py [--shared ../shared/data] [--scenes 64]

Rows: the shared real frames (ClearGrasp real-val D435 x3 and the ClearPose L515 frame, with
ground truth; the two kitchen captures without) and generated scenes (``data=synthetic``,
the default job's settings): their mean, and the means of the scenes seen by a stereo pair and
by a lidar (``lidar_prob`` of them). Columns, over the object mask M (ground truth valid) and
the pixels off it:

* ``obj miss``: share of M with no reading;
* ``obj raw-gt``: median of raw minus ground truth over the readings on M, mm (> 0: the
  sensor reads behind the surface, e.g. the table through the glass), and the share of those
  readings more than 1 cm behind / in front;
* ``off miss``: share of the pixels off M with no reading;
* ``noise@1m``: robust sigma (1.4826 MAD) of ``(raw - gt) / gt^2`` off M, mm at 1 m;
* ``ring miss`` / ``ring fly``: in a band of width 1.5% of the image width around M, the share
  with no reading and the share of readings more than 5 cm off the ground truth;
* ``depth``: median ground truth on M (real frames without ground truth: median reading), m;
* ``rgb``: mean and standard deviation of the grey level (0-255) and mean HSV saturation;
  ``obj-ring grey`` / ``obj-ring sat``: how much lighter and more saturated M is than the ring
  around it (the mean grey level and saturation on M minus those on the ring): how glass looks
  against what stands behind and around it; ``obj/ring edges``: the mean grey-level gradient
  magnitude (Sobel) on M over that on the ring, with the frame first resized to the generated
  scenes' width (``--size``), so that real and generated frames are compared at one scale: how
  much rim, crease and refraction detail the glass shows against its surroundings.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

from htmnet.app.real_eval import clearpose_folder_frames, dataset_frames
from htmnet.data.cleargrasp import ClearGraspDataset
from htmnet.data.io import read_depth_png, read_rgb
from htmnet.data.synthetic import SceneOptions, SyntheticTabletopDataset

REPO = Path(__file__).resolve().parents[1]


def cleargrasp_frames(root: Path):
    return dataset_frames(ClearGraspDataset(root, "real-val", image_size=None))


def camera_frames(root: Path):
    for folder in sorted(p for p in root.iterdir() if (p / "raw_depth.png").is_file()):
        rgb_path = next(folder.glob("rgb.*"))
        yield folder.name, read_rgb(rgb_path), read_depth_png(folder / "raw_depth.png", 1000.0), None, None


def synthetic_frames(count: int, image_size):
    """The generated validation scenes as ``(sensor, rgb, raw, gt, mask)``."""
    dataset = SyntheticTabletopDataset(count, image_size=image_size, split="val", **_synthetic_options())
    for index, frame in enumerate(dataset_frames(dataset)):
        yield (dataset.scene(index).sensor, *frame[1:])


def _synthetic_options() -> dict:
    from omegaconf import OmegaConf

    conf = OmegaConf.to_container(OmegaConf.load(REPO / "conf" / "data" / "synthetic.yaml"))
    keep = {"depth_min", "depth_max"} | set(SceneOptions.__dataclass_fields__)
    options = {key: value for key, value in conf.items() if key in keep}
    # the sensor against the rendered surface (ground truth built from the readings would hide the noise)
    options["gt_from_readings"] = False
    return options


def edge_contrast(grey: np.ndarray, obj: np.ndarray, ring: np.ndarray, width: int) -> float:
    """Mean Sobel gradient magnitude of ``grey`` on ``obj`` over that on ``ring``, at ``width`` pixels wide."""
    size = (width, max(1, round(width * grey.shape[0] / grey.shape[1])))
    grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)
    obj, ring = (cv2.resize(m.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool)
                 for m in (obj, ring))
    gradient = np.hypot(cv2.Sobel(grey, cv2.CV_64F, 1, 0), cv2.Sobel(grey, cv2.CV_64F, 0, 1))
    return float(gradient[obj].mean() / gradient[ring].mean()) if obj.any() and ring.any() else np.nan


def frame_statistics(rgb, raw, gt, mask, edge_width: int = 128) -> dict[str, float] | None:
    """The columns of the table for one frame (None when it has ground truth but no object pixel);
    ``edge_width``: the width the edge contrast is measured at."""
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float64)
    saturation = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)[..., 1].astype(np.float64)
    stats = {"grey": grey.mean(), "grey_std": grey.std(), "sat": saturation.mean()}
    if gt is None:
        valid = raw > 0
        stats.update(off_miss=1 - valid.mean(), depth=float(np.median(raw[valid])))
        return stats
    obj = mask & (gt > 0)
    if not obj.any():
        return None
    off = ~mask & (gt > 0)
    reading = obj & (raw > 0)
    diff = raw[reading] - gt[reading]
    band = max(1, round(0.015 * raw.shape[1]))
    ring = cv2.dilate(mask.astype(np.uint8), np.ones((2 * band + 1, 2 * band + 1), np.uint8)).astype(bool) & off
    ring_read = ring & (raw > 0)
    off_read = off & (raw > 0)
    scaled = (raw[off_read] - gt[off_read]) / gt[off_read] ** 2
    stats.update(
        obj_miss=1 - reading.sum() / max(obj.sum(), 1),
        obj_diff_mm=1000 * float(np.median(diff)) if diff.size else np.nan,
        obj_behind=float((diff > 0.01).mean()) if diff.size else np.nan,
        obj_front=float((diff < -0.01).mean()) if diff.size else np.nan,
        off_miss=1 - off_read.sum() / max(off.sum(), 1),
        noise_mm=1000 * 1.4826 * float(np.median(np.abs(scaled - np.median(scaled)))),
        ring_miss=1 - ring_read.sum() / max(ring.sum(), 1),
        ring_fly=float((np.abs(raw[ring_read] - gt[ring_read]) > 0.05).mean()) if ring_read.any() else np.nan,
        depth=float(np.median(gt[obj])),
        obj_grey=grey[obj].mean() - grey[ring].mean() if ring.any() else np.nan,
        obj_sat=saturation[obj].mean() - saturation[ring].mean() if ring.any() else np.nan,
        obj_edges=edge_contrast(grey, obj, ring, edge_width),
    )
    return stats


COLUMNS = [("obj_miss", "obj miss", "{:.2f}"), ("obj_diff_mm", "obj raw-gt mm", "{:+.0f}"),
           ("obj_behind", "behind >1cm", "{:.2f}"), ("obj_front", "front >1cm", "{:.2f}"),
           ("off_miss", "off miss", "{:.3f}"), ("noise_mm", "noise@1m mm", "{:.1f}"),
           ("ring_miss", "ring miss", "{:.2f}"), ("ring_fly", "ring fly", "{:.3f}"),
           ("depth", "depth m", "{:.2f}"), ("grey", "grey", "{:.0f}"), ("grey_std", "grey std", "{:.0f}"),
           ("sat", "sat", "{:.0f}"), ("obj_grey", "obj-ring grey", "{:+.0f}"), ("obj_sat", "obj-ring sat", "{:+.0f}"),
           ("obj_edges", "obj/ring edges", "{:.2f}")]


def table(rows: list[tuple[str, dict]]) -> str:
    lines = ["| frames | " + " | ".join(c[1] for c in COLUMNS) + " |", "|---" * (len(COLUMNS) + 1) + "|"]
    for name, stats in rows:
        cells = [fmt.format(stats[key]) if key in stats and np.isfinite(stats[key]) else "-" for key, _, fmt in COLUMNS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--shared", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument("--scenes", type=int, default=64, help="generated scenes to average")
    parser.add_argument("--size", type=int, nargs=2, default=[96, 128], metavar=("H", "W"))
    args = parser.parse_args(argv)
    readers = {
        "cleargrasp-sample": ("cleargrasp", cleargrasp_frames),
        "clearpose-sample": ("clearpose", clearpose_folder_frames),
        "camera-frames": ("camera", camera_frames),
    }
    rows = []
    for folder, (prefix, reader) in readers.items():
        if (args.shared / folder).is_dir():
            rows += [(f"{prefix}/{name}", frame_statistics(rgb, raw, gt, mask, args.size[1]))
                     for name, rgb, raw, gt, mask in reader(args.shared / folder)]
    synthetic = [(frame[0], frame_statistics(*frame[1:], args.size[1]))
                 for frame in synthetic_frames(args.scenes, tuple(args.size))]
    synthetic = [(sensor, stats) for sensor, stats in synthetic if stats is not None]
    size = f"{args.size[0]}x{args.size[1]}"
    for label, sensors in (("synthetic", ("stereo", "lidar")), ("synthetic, stereo", ("stereo",)),
                           ("synthetic, lidar", ("lidar",))):
        group = [stats for sensor, stats in synthetic if sensor in sensors]
        if group:
            mean = {key: float(np.nanmean([s.get(key, np.nan) for s in group])) for key in group[0]}
            rows.append((f"{label} (mean of {len(group)} scenes, {size})", mean))
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
