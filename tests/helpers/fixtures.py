"""Writers of small TransCG and STD datasets in their exact on-disk layouts.

No TransCG or STD image is available on these machines, so the loader tests (and
``scripts/bench_loaders.py``) write frames themselves: uint16 depth PNGs in millimetres (D435)
or quarter-millimetres (L515), 0/1 gt masks, EXR depth, instance-id masks and meta.txt files.
Each writer returns what it stored, so a test can compare the loader's output value by value.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from htmnet.data.io import write_exr_depth

TRANSCG_SCALES = {"D435": (1, 1000.0), "L515": (2, 4000.0)}
FAST_PNG = [cv2.IMWRITE_PNG_COMPRESSION, 1]


def smooth_depth(rng: np.random.Generator, hw: tuple[int, int], low: float, high: float) -> np.ndarray:
    """A plausible depth map in metres: a random tilted plane plus bumps, spanning ``[low, high]``."""
    v, u = np.mgrid[0 : hw[0], 0 : hw[1]].astype(np.float32)
    a, b, c, d = rng.uniform(-1, 1, 4)
    field_ = a * u / hw[1] + b * v / hw[0] + 0.3 * np.sin(c * 9 * u / hw[1]) * np.cos(d * 7 * v / hw[0])
    field_ = (field_ - field_.min()) / (np.ptp(field_) + 1e-9)
    return (low + (high - low) * field_).astype(np.float32)


def random_rgb(rng: np.random.Generator, hw: tuple[int, int]) -> np.ndarray:
    """An RGB uint8 image with structure (so bilinear resizing is not trivial)."""
    base = rng.integers(0, 256, (hw[0] // 8 + 1, hw[1] // 8 + 1, 3), dtype=np.uint8)
    return cv2.resize(base, (hw[1], hw[0]), interpolation=cv2.INTER_CUBIC)


def disc_mask(rng: np.random.Generator, hw: tuple[int, int]) -> np.ndarray:
    """A bool mask of one random disc."""
    v, u = np.mgrid[0 : hw[0], 0 : hw[1]]
    cy, cx = rng.uniform(0.3, 0.7) * hw[0], rng.uniform(0.3, 0.7) * hw[1]
    return (v - cy) ** 2 + (u - cx) ** 2 < (0.2 * min(hw)) ** 2


@dataclass
class TransCGStored:
    """What was written for one TransCG frame: rgb (RGB order), raw uint16 depths, 0/1 mask."""

    rgb: np.ndarray
    depth_u16: np.ndarray
    gt_u16: np.ndarray
    mask_u8: np.ndarray


@dataclass
class TransCGFixture:
    root: Path
    frames: dict[tuple[int, int, str], TransCGStored] = field(default_factory=dict)


def write_transcg_frame(folder: Path, camera: str, rng: np.random.Generator, hw: tuple[int, int]) -> TransCGStored:
    """Write ``rgb{c}.png``, ``depth{c}.png``, ``depth{c}-gt.png``, ``depth{c}-gt-mask.png``."""
    index, scale = TRANSCG_SCALES[camera]
    folder.mkdir(parents=True, exist_ok=True)
    rgb = random_rgb(rng, hw)
    gt = smooth_depth(rng, hw, 0.2, 1.7)
    mask = disc_mask(rng, hw)
    raw = np.where(mask & (rng.random(hw) < 0.6), 0.0, gt + rng.normal(0, 0.004, hw)).astype(np.float32)
    raw[rng.random(hw) < 0.05] = 0
    stored = TransCGStored(
        rgb=rgb,
        depth_u16=np.round(np.clip(raw, 0, None) * scale).astype(np.uint16),
        gt_u16=np.round(gt * scale).astype(np.uint16),
        mask_u8=mask.astype(np.uint8),
    )
    cv2.imwrite(str(folder / f"rgb{index}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), FAST_PNG)
    cv2.imwrite(str(folder / f"depth{index}.png"), stored.depth_u16, FAST_PNG)
    cv2.imwrite(str(folder / f"depth{index}-gt.png"), stored.gt_u16, FAST_PNG)
    cv2.imwrite(str(folder / f"depth{index}-gt-mask.png"), stored.mask_u8, FAST_PNG)
    return stored


def write_transcg(
    root: Path,
    scenes: dict[int, tuple[str, str, list[int], list[int]]],
    intrinsics: dict[str, np.ndarray],
    hw: tuple[int, int] = (720, 1280),
    seed: int = 0,
) -> TransCGFixture:
    """Write a TransCG root.

    Args:
        root: folder to create.
        scenes: ``{scene id: (split, type, D435 perspective ids, L515 perspective ids)}``.
        intrinsics: ``{"D435": K, "L515": K}`` saved to ``camera_intrinsics/``.
        hw: image size of every frame.
        seed: seed of the frame contents.
    """
    rng = np.random.default_rng(seed)
    fixture = TransCGFixture(Path(root))
    (fixture.root / "camera_intrinsics").mkdir(parents=True, exist_ok=True)
    np.save(fixture.root / "camera_intrinsics" / "1-camIntrinsics-D435.npy", intrinsics["D435"])
    np.save(fixture.root / "camera_intrinsics" / "2-camIntrinsics-L515.npy", intrinsics["L515"])
    metadata = {"total_scenes": len(scenes), "perspective_num": 240}
    for split in ("train", "test"):
        ids = [scene for scene, spec in scenes.items() if spec[0] == split]
        metadata[split] = ids
        metadata[f"{split}_D435_samples"] = sum(len(scenes[s][2]) for s in ids)
        metadata[f"{split}_L515_samples"] = sum(len(scenes[s][3]) for s in ids)
        metadata[f"{split}_samples"] = metadata[f"{split}_D435_samples"] + metadata[f"{split}_L515_samples"]
    (fixture.root / "metadata.json").write_text(json.dumps(metadata))
    for scene, (split, scene_type, d435_views, l515_views) in scenes.items():
        scene_dir = fixture.root / f"scene{scene}"
        scene_dir.mkdir(parents=True, exist_ok=True)
        scene_meta = {
            "type": scene_type,
            "split": split,
            "D435_valid_perspective_list": d435_views,
            "L515_valid_perspective_list": l515_views,
        }
        (scene_dir / "metadata.json").write_text(json.dumps(scene_meta))
        for camera, views in (("D435", d435_views), ("L515", l515_views)):
            for view in views:
                fixture.frames[(scene, view, camera)] = write_transcg_frame(scene_dir / str(view), camera, rng, hw)
    return fixture


def write_transcg_metadata_tree(root: Path, metadata: dict) -> None:
    """Write a TransCG root with the given root metadata and scene metadata only (no images).

    Each scene's type comes from the root lists ``isolated`` / ``cluttered``; its perspective
    lists are made up so that the per-camera totals match ``{split}_{camera}_samples``.
    """
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    (root / "metadata.json").write_text(json.dumps(metadata))
    (root / "camera_intrinsics").mkdir(exist_ok=True)
    for name in ("1-camIntrinsics-D435.npy", "2-camIntrinsics-L515.npy"):
        np.save(root / "camera_intrinsics" / name, np.eye(3))
    isolated = set(metadata.get("isolated", []))
    for split in ("train", "test"):
        scenes = metadata[split]
        for camera in ("D435", "L515"):
            total = metadata[f"{split}_{camera}_samples"]
            counts = [total // len(scenes) + (i < total % len(scenes)) for i in range(len(scenes))]
            for scene, count in zip(scenes, counts):
                path = root / f"scene{scene}" / "metadata.json"
                path.parent.mkdir(exist_ok=True)
                scene_meta = json.loads(path.read_text()) if path.is_file() else {
                    "type": "isolated" if scene in isolated else "cluttered",
                    "split": split,
                }
                scene_meta[f"{camera}_valid_perspective_list"] = list(range(count))
                path.write_text(json.dumps(scene_meta))


@dataclass
class STDStored:
    """What was written for one STD frame."""

    rgb: np.ndarray
    depth: np.ndarray
    gt: np.ndarray
    instance_ids: np.ndarray
    materials: dict[int, int]


def write_std_frame(
    prefix: Path,
    rng: np.random.Generator,
    hw: tuple[int, int] = (720, 1280),
    gt_hw: tuple[int, int] | None = None,
    materials: tuple[int, ...] = (2, 3, 0, 1),
) -> STDStored:
    """Write ``<prefix>_color.png``, ``_depth_415.exr``, ``_gt_depth.exr``, ``_mask.png``, ``_meta.txt``
    (and a ``_coord.png``).

    Instance ``k`` (mask value ``k``) is a vertical band of material ``materials[k]``; 255 is
    background. The ground truth is stored at ``gt_hw`` (default ``hw``), as STD may store it
    at half resolution.
    """
    gt_hw = gt_hw or hw
    rgb = random_rgb(rng, hw)
    gt = smooth_depth(rng, gt_hw, 0.35, 1.2)
    depth = smooth_depth(rng, hw, 0.3, 1.3)
    depth[rng.random(hw) < 0.1] = 0
    depth[: hw[0] // 10, : hw[1] // 10] = np.nan
    ids = np.full(hw, 255, np.uint8)
    bands = np.array_split(np.arange(hw[1] // 8, hw[1] - hw[1] // 8), len(materials))
    for k, columns in enumerate(bands):
        ids[hw[0] // 4 : 3 * hw[0] // 4, columns] = k
    cv2.imwrite(f"{prefix}_color.png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), FAST_PNG)
    write_exr_depth(f"{prefix}_depth_415.exr", depth, rgb_layer=True)
    write_exr_depth(f"{prefix}_gt_depth.exr", gt, rgb_layer=True)
    cv2.imwrite(f"{prefix}_mask.png", ids, FAST_PNG)
    cv2.imwrite(f"{prefix}_coord.png", np.zeros((*hw, 3), np.uint8), FAST_PNG)
    lines = [
        f"{k} {k + 1} obj_{k} model_{k} 0.1 {material} 1.0 0.0 0.0 0.0 0.1 0.2 0.6"
        for k, material in enumerate(materials)
    ]
    Path(f"{prefix}_meta.txt").write_text("\n".join(lines) + "\n")
    return STDStored(rgb, depth, gt, ids, dict(enumerate(materials)))


def write_std(
    root: Path,
    scenes: dict[str, list[str]],
    frames_per_scene: int = 1,
    hw: tuple[int, int] = (720, 1280),
    gt_hw: tuple[int, int] | None = None,
    seed: int = 0,
) -> dict[str, STDStored]:
    """Write an STD root: ``{"STD-CatKnown": [scene names], "STD-CatNovel": [...]}``.

    Returns the stored frames keyed by their loader name ``<subset>/<scene>/<NNNN>``.
    """
    rng = np.random.default_rng(seed)
    stored = {}
    for subset, names in scenes.items():
        for scene in names:
            folder = Path(root) / subset / scene
            folder.mkdir(parents=True, exist_ok=True)
            for index in range(frames_per_scene):
                frame_id = f"{index:04d}"
                stored[f"{subset}/{scene}/{frame_id}"] = write_std_frame(folder / frame_id, rng, hw, gt_hw)
    return stored


def write_clearpose_metadata(path: Path, cameras: dict[str, tuple[np.ndarray, float, list[int]]]) -> Path:
    """Write a ClearPose ``metadata.mat`` in the dataset's format with ``scipy.io.savemat``: one
    struct per frame, keyed by its 6-digit number, with ``cls_indexes`` (n x 1),
    ``camera_intrinsics`` (3x3), ``rotation_translation_matrix`` (3x4), ``center`` (n x 2) and
    ``factor_depth``. ``cameras`` maps frame numbers to (intrinsics, factor_depth, object ids)."""
    import scipy.io

    content = {
        frame_id: {
            "cls_indexes": np.asarray(ids, dtype=np.float64).reshape(-1, 1),
            "camera_intrinsics": np.asarray(intrinsics, dtype=np.float64),
            "rotation_translation_matrix": np.hstack([np.eye(3), np.zeros((3, 1))]),
            "center": np.zeros((len(ids), 2)),
            "factor_depth": np.array([[factor]]),
        }
        for frame_id, (intrinsics, factor, ids) in cameras.items()
    }
    scipy.io.savemat(str(path), content)
    return path


@dataclass
class ClearPoseStored:
    """What was written for one ClearPose frame: rgb (RGB order), uint16 depths, uint8 labels."""

    rgb: np.ndarray
    depth_u16: np.ndarray
    gt_u16: np.ndarray
    labels: np.ndarray
    intrinsics: np.ndarray
    factor_depth: float


def write_clearpose(
    root: Path,
    scenes: dict[tuple[int, int], list[str]],
    hw: tuple[int, int] = (48, 64),
    factors: dict[str, float] | None = None,
    seed: int = 0,
) -> dict[str, ClearPoseStored]:
    """Write a ClearPose root: ``{(set, scene): [frame numbers]}`` in ``set{N}/scene{M}/``.

    Labels: object id ``k + 1`` is a vertical band (ids 1..4), 0 background. ``factors`` gives a
    frame number its own ``factor_depth`` (default 1000). Returns the stored frames keyed by
    their loader name ``set{N}/scene{M}/{NNNNNN}``.
    """
    rng = np.random.default_rng(seed)
    factors = factors or {}
    stored = {}
    for (set_id, scene), frame_ids in scenes.items():
        folder = Path(root) / f"set{set_id}" / f"scene{scene}"
        folder.mkdir(parents=True, exist_ok=True)
        cameras = {}
        for frame_id in frame_ids:
            factor = factors.get(frame_id, 1000.0)
            rgb = random_rgb(rng, hw)
            gt_u16 = np.round(smooth_depth(rng, hw, 0.4, 1.6) * factor).astype(np.uint16)
            depth_u16 = gt_u16.copy()
            depth_u16[rng.random(hw) < 0.1] = 0
            labels = np.zeros(hw, np.uint8)
            for k, columns in enumerate(np.array_split(np.arange(hw[1] // 8, hw[1] - hw[1] // 8), 4)):
                labels[hw[0] // 4 : 3 * hw[0] // 4, columns] = k + 1
            intrinsics = np.array([[600.0 + set_id, 0, hw[1] / 2 + scene], [0, 605.0, hw[0] / 2], [0, 0, 1]])
            cv2.imwrite(str(folder / f"{frame_id}-color.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), FAST_PNG)
            cv2.imwrite(str(folder / f"{frame_id}-depth.png"), depth_u16, FAST_PNG)
            cv2.imwrite(str(folder / f"{frame_id}-depth_true.png"), gt_u16, FAST_PNG)
            cv2.imwrite(str(folder / f"{frame_id}-label.png"), labels, FAST_PNG)
            cameras[frame_id] = (intrinsics, factor, [1, 2, 3, 4])
            stored[f"set{set_id}/scene{scene}/{frame_id}"] = ClearPoseStored(
                rgb, depth_u16, gt_u16, labels, intrinsics, factor
            )
        write_clearpose_metadata(folder / "metadata.mat", cameras)
    return stored
