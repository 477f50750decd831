"""ClearGrasp (Sajjan et al. 2020): synthetic training frames, real and synthetic test / val.

Layout (the two download folders side by side under one root)::

    cleargrasp-dataset-train/<object>-train/
        rgb-imgs/NNNNNNNNN-rgb.jpg
        depth-imgs-rectified/NNNNNNNNN-depth-rectified.exr     ground truth, metres
        segmentation-masks/NNNNNNNNN-segmentation-mask.png     0 / 255 object pixels
        json-files/NNNNNNNNN-masks.json                        camera field of view, image size
    cleargrasp-dataset-test-val/
        synthetic-val/<object>-val/ , synthetic-test/<object>-test/   same layout as train
        real-val/d435/ , real-test/d415/ , real-test/d435/
            NNNNNNNNN-transparent-rgb-img.jpg       input rgb
            NNNNNNNNN-transparent-depth-img.exr     raw sensor depth
            NNNNNNNNN-opaque-depth-img.exr          ground truth (objects spray-painted)
            NNNNNNNNN-mask.png                      0 / 255 object pixels
            camera_intrinsics.yaml                  fx, fy, cx, cy, xres, yres

``root`` may be the folder holding both download folders, or a folder that holds the split
folders directly (``cleargrasp-dataset-test-val`` itself, or any folder with ``real-val/``,
``synthetic-val/``... inside; for training, ``cleargrasp-dataset-train`` itself).

Synthetic frames have no sensor depth: the raw input is the ground truth with the object
pixels removed, ``gt * (1 - mask)``, and the intrinsics come from the field of view,
``fx = (W/2) / tan(fov_x/2)``, ``fy = (H/2) / tan(fov_y/2)``, ``cx = W/2``, ``cy = H/2``.
EXR holes are 0 or NaN; both become invalid.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from htmnet.core.camera import intrinsics_from_fov, read_camera_yaml
from htmnet.data.io import CorruptFileError, DatasetLayout, read_exr_depth, read_json, read_mask, read_rgb
from htmnet.data.real import FrameDataset, RealDataModule

SOURCE = "the ClearGrasp project page, sites.google.com/view/cleargrasp (Sajjan et al. 2020, 'ClearGrasp')"
EXPECTED = (
    "cleargrasp-dataset-train/<object>-train/{rgb-imgs,depth-imgs-rectified,segmentation-masks,json-files}/ "
    "and/or cleargrasp-dataset-test-val/ holding real-test/{d415,d435}/, real-val/d435/ "
    "(NNNNNNNNN-transparent-rgb-img.jpg, -transparent-depth-img.exr, -opaque-depth-img.exr, -mask.png, "
    "camera_intrinsics.yaml) and synthetic-val/<object>-val/, synthetic-test/<object>-test/; "
    "or one of those split folders' parent directly"
)
REAL_CAMERAS = {"real-test": ("d415", "d435"), "real-val": ("d435",)}
SYNTHETIC_SUFFIX = {"train": "train", "synthetic-val": "val", "synthetic-test": "test"}
SPLITS = ("train", "real-test", "real-val", "synthetic-val", "synthetic-test")
TEST_VAL_FOLDER = "cleargrasp-dataset-test-val"
REAL_FILES = {
    "rgb": "{stem}-transparent-rgb-img.jpg",
    "depth": "{stem}-transparent-depth-img.exr",
    "depth_gt": "{stem}-opaque-depth-img.exr",
    "mask": "{stem}-mask.png",
}
SYNTHETIC_FILES = {
    "rgb": "rgb-imgs/{stem}-rgb.jpg",
    "depth_gt": "depth-imgs-rectified/{stem}-depth-rectified.exr",
    "mask": "segmentation-masks/{stem}-segmentation-mask.png",
    "camera": "json-files/{stem}-masks.json",
}
TRAIN_FOLDER = "cleargrasp-dataset-train"


@dataclass(frozen=True)
class ClearGraspFrame:
    """One frame: its folder (camera folder or object folder), file stem and kind."""

    folder: Path
    stem: str
    synthetic: bool
    name: str


LAYOUT = DatasetLayout("ClearGrasp", EXPECTED, SOURCE)


def split_folder(root: Path, split: str) -> Path:
    """The folder of ``split`` under ``root``, wherever in the accepted layouts it is."""
    if split == "train":
        candidates = [root / TRAIN_FOLDER, root]
        for folder in candidates:
            if folder.is_dir() and any(path.is_dir() for path in folder.glob("*-train")):
                return folder
        problem = f"no <object>-train/ folders in {TRAIN_FOLDER}/ or in the root itself (split 'train')"
        raise LAYOUT.error(root, problem)
    for folder in (root / TEST_VAL_FOLDER / split, root / split):
        if folder.is_dir():
            return folder
    raise LAYOUT.error(root, f"no {split}/ folder in {TEST_VAL_FOLDER}/ or in the root itself")


def synthetic_intrinsics(camera_json: Path) -> tuple[np.ndarray, tuple[int, int]]:
    """Camera matrix and ``(H, W)`` of a synthetic frame from its ``-masks.json`` field of view."""
    meta = read_json(camera_json)
    try:
        fov = meta["camera"]["field_of_view"]
        fov_x, fov_y = float(fov["x_axis_rads"]), float(fov["y_axis_rads"])
        width, height = int(meta["image"]["width_px"]), int(meta["image"]["height_px"])
    except (KeyError, TypeError, ValueError) as error:
        expected = "camera.field_of_view.x_axis_rads / y_axis_rads and image.width_px / height_px"
        raise CorruptFileError(camera_json, f"expected {expected} ({error!r})") from error
    return intrinsics_from_fov(fov_x, fov_y, width, height), (height, width)


class ClearGraspDataset(FrameDataset):
    """One ClearGrasp split.

    Args:
        root: dataset root (see the module docstring for the accepted layouts).
        split: ``"train"`` (synthetic train objects), ``"real-test"`` (d415 + d435),
            ``"real-val"`` (d435), ``"synthetic-val"`` or ``"synthetic-test"``.
        **settings: ``image_size``, ``depth_min``, ``depth_max``, ``augment``, ``skip_corrupt`` (see
            :class:`~htmnet.data.real.FrameDataset`).
    """

    layout = LAYOUT
    splits = SPLITS

    def __init__(self, root: str | Path, split: str, **settings: Any) -> None:
        super().__init__(root, split, **settings)
        self.camera_intrinsics: dict[Path, tuple[np.ndarray, tuple[int, int]]] = {}
        folder = split_folder(self.root, split)
        self.frames = self._index_real(folder) if split in REAL_CAMERAS else self._index_synthetic(folder)

    def _index_real(self, folder: Path) -> list[ClearGraspFrame]:
        frames = []
        for camera in REAL_CAMERAS[self.split]:
            camera_folder = folder / camera
            if not camera_folder.is_dir():
                problem = f"{self.split}/ has no {camera}/ camera folder (expected {REAL_CAMERAS[self.split]})"
                raise LAYOUT.error(self.root, problem)
            if not (camera_folder / "camera_intrinsics.yaml").is_file():
                raise LAYOUT.error(self.root, f"{camera_folder} has no camera_intrinsics.yaml")
            self.camera_intrinsics[camera_folder] = read_camera_yaml(camera_folder / "camera_intrinsics.yaml")
            suffix = "-transparent-rgb-img.jpg"
            stems = self.frame_stems(camera_folder, suffix, f"NNNNNNNNN{suffix}", str(camera_folder))
            frames += [ClearGraspFrame(camera_folder, stem, False, f"{self.split}/{camera}/{stem}") for stem in stems]
        return frames

    def _index_synthetic(self, folder: Path) -> list[ClearGraspFrame]:
        suffix = SYNTHETIC_SUFFIX[self.split]
        objects = sorted(path for path in folder.glob(f"*-{suffix}") if path.is_dir())
        if not objects:
            raise LAYOUT.error(self.root, f"no <object>-{suffix}/ folders in {folder}")
        frames = []
        for object_folder in objects:
            stems = self.frame_stems(
                object_folder / "rgb-imgs", "-rgb.jpg", "rgb-imgs/NNNNNNNNN-rgb.jpg", str(object_folder))
            name = f"{self.split}/{object_folder.name}"
            frames += [ClearGraspFrame(object_folder, stem, True, f"{name}/{stem}") for stem in stems]
        return frames

    def frame_paths(self, index: int) -> dict[str, Path]:
        """The files of frame ``index``: rgb, depth_gt, mask and (real) depth or (synthetic) camera json."""
        frame = self.frames[index]
        files = SYNTHETIC_FILES if frame.synthetic else REAL_FILES
        return {key: frame.folder / name.format(stem=frame.stem) for key, name in files.items()}

    def load_frame(self, index: int) -> dict:
        frame = self.frames[index]
        paths = self.frame_paths(index)
        rgb = read_rgb(paths["rgb"])
        depth_gt = read_exr_depth(paths["depth_gt"])
        mask = read_mask(paths["mask"])
        if frame.synthetic:
            if mask.shape != depth_gt.shape:
                raise CorruptFileError(paths["mask"], f"mask is {mask.shape} but its depth is {depth_gt.shape}")
            depth = np.where(mask, np.float32(0), depth_gt)
            intrinsics, intrinsics_hw = synthetic_intrinsics(paths["camera"])
        else:
            depth = read_exr_depth(paths["depth"])
            intrinsics, intrinsics_hw = self.camera_intrinsics[frame.folder]
        return self.sample_from_maps(index, rgb, depth, depth_gt, mask, intrinsics, intrinsics_hw)


class ClearGraspDataModule(RealDataModule):
    """ClearGrasp loaders: train on the synthetic train objects, validate / test on chosen splits.

    The paper's protocol trains on the synthetic train set and tests on real-test and real-val.

    Args:
        root: dataset root (see :mod:`htmnet.data.cleargrasp`).
        val_split, split: the ClearGrasp splits for validation and test (``"real-test"``,
            ``"real-val"``, ``"synthetic-val"``, ``"synthetic-test"``).
        **settings: see :class:`~htmnet.data.real.RealDataModule` (the depth range 0 - 10 m is
            that of TransCG's ClearGrasp configs).
    """

    dataset_class = ClearGraspDataset
    split_choices = SPLITS[1:]

    def __init__(
        self,
        root: str | Path,
        val_split: str = "real-val",
        split: str = "real-test",
        **settings: Any,
    ) -> None:
        super().__init__(root, val_split, split, **settings)
