"""ClearPose (Chen et al., ECCV 2022): ~350k real RealSense L515 RGB-D frames of 63 transparent
objects in 9 sets of scenes, the lineage's common cross-dataset test set.

Layout of the dataset root (the dataset's README)::

    set{N}/scene{M}/metadata.mat                 per-frame camera and object annotations
    set{N}/scene{M}/NNNNNN-color.png             RGB, 8-bit, 640x480
    set{N}/scene{M}/NNNNNN-depth.png             raw L515 depth, uint16, value / factor_depth = metres
    set{N}/scene{M}/NNNNNN-depth_true.png        ground truth, uint16, same units (rendered objects
                                                 over the raw depth)
    set{N}/scene{M}/NNNNNN-label.png             uint8 object ids, 0 = background
    set{N}/scene{M}/NNNNNN-normal_true.png       ground-truth normals (not read)

``metadata.mat`` (``scipy.io.loadmat``) holds one struct per frame, under the 6-digit frame
number: ``cls_indexes`` (object ids), ``camera_intrinsics`` (3x3, at 640x480),
``rotation_translation_matrix``, ``center`` and ``factor_depth`` (1000). The intrinsics and the
depth factor are read per frame from it.

Splits (the dataset's README): ``train`` = set1 scenes 1-4 and sets 4-7 scenes 1-5; the test
categories ``heavy-occlusion`` (sets 2 and 3, every scene), ``new-background`` (set1 scene5,
sets 4-7 scene6), ``opaque-objects`` (set8 scenes 1-3), ``translucent-cover`` (set8 scene4, set9
scenes 7-8), ``non-planar`` (set8 scene5, set9 scenes 11-12), ``filled-liquid`` (set8 scene6,
set9 scenes 9-10); ``test`` is all six together.

The object mask (where the metrics are computed, and the full-weight loss) is the pixels of the
transparent objects: every non-zero label id except ``opaque_ids``. Sets 8 and 9 also hold opaque
YCB / HOPE objects; list their ids in ``opaque_ids`` (the dataset's object list names them) to
leave them out of the mask.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import scipy.io

from htmnet.data.io import CorruptFileError, DatasetLayout, read_depth_png, read_label_map, read_rgb
from htmnet.data.real import FrameDataset, RealDataModule

SOURCE = "the ClearPose repository, github.com/opipari/ClearPose (Chen et al., ECCV 2022, 'ClearPose')"
EXPECTED = (
    "set1/ ... set9/, each with scene{M}/ folders holding metadata.mat and per frame NNNNNN-color.png, "
    "NNNNNN-depth.png, NNNNNN-depth_true.png and NNNNNN-label.png"
)
LAYOUT = DatasetLayout(
    "ClearPose", EXPECTED, SOURCE,
    markers=tuple(f"set{n}/" for n in range(1, 10)), absent="no set1/ ... set9/ folder is there",
)

ALL_SCENES = None
"""In a split's scene list: every scene folder of that set."""
TEST_CATEGORIES: dict[str, dict[int, tuple[int, ...] | None]] = {
    "heavy-occlusion": {2: ALL_SCENES, 3: ALL_SCENES},
    "new-background": {1: (5,), 4: (6,), 5: (6,), 6: (6,), 7: (6,)},
    "opaque-objects": {8: (1, 2, 3)},
    "translucent-cover": {8: (4,), 9: (7, 8)},
    "non-planar": {8: (5,), 9: (11, 12)},
    "filled-liquid": {8: (6,), 9: (9, 10)},
}
SPLITS: dict[str, tuple[tuple[int, tuple[int, ...] | None], ...]] = {
    "train": ((1, (1, 2, 3, 4)), *((set_id, (1, 2, 3, 4, 5)) for set_id in (4, 5, 6, 7))),
    **{name: tuple(sets.items()) for name, sets in TEST_CATEGORIES.items()},
    "test": tuple(item for sets in TEST_CATEGORIES.values() for item in sets.items()),
}
FILES = {"rgb": "color.png", "depth": "depth.png", "depth_gt": "depth_true.png", "label": "label.png"}


@dataclass(frozen=True)
class ClearPoseFrame:
    scene: Path
    frame_id: str

    @property
    def name(self) -> str:
        return f"{self.scene.parent.name}/{self.scene.name}/{self.frame_id}"


@dataclass(frozen=True)
class FrameCamera:
    """One frame's entry of ``metadata.mat``: 3x3 intrinsics and the depth PNG units per metre."""

    intrinsics: np.ndarray
    factor_depth: float


@lru_cache(maxsize=8)
def read_scene_metadata(path: Path) -> dict[str, FrameCamera]:
    """The intrinsics and depth factor of every frame in a scene's ``metadata.mat``."""
    if not path.is_file():
        raise FileNotFoundError(f"ClearPose metadata not found: {path}")
    try:
        content = scipy.io.loadmat(str(path), simplify_cells=True)
    except (ValueError, OSError, TypeError) as error:
        raise CorruptFileError(path, f"cannot read .mat ({error})") from error
    cameras = {}
    for frame_id, entry in content.items():
        if frame_id.startswith("__"):
            continue
        try:
            intrinsics = np.asarray(entry["camera_intrinsics"], dtype=np.float64)
            factor = float(np.asarray(entry["factor_depth"]).reshape(-1)[0])
        except (KeyError, TypeError, IndexError, ValueError) as error:
            raise CorruptFileError(
                path, f"frame {frame_id!r} lacks camera_intrinsics / factor_depth ({error})"
            ) from error
        if intrinsics.shape != (3, 3) or not factor > 0:
            raise CorruptFileError(
                path, f"frame {frame_id!r}: camera_intrinsics must be 3x3 and factor_depth > 0, "
                f"got shape {intrinsics.shape} and {factor}")
        cameras[frame_id] = FrameCamera(intrinsics, factor)
    return cameras


def transparent_mask(labels: np.ndarray, opaque_ids: Sequence[int]) -> np.ndarray:
    """Pixels of the transparent objects: label ids other than 0 (background) and ``opaque_ids``."""
    return (labels != 0) & ~np.isin(labels, np.asarray(opaque_ids, dtype=labels.dtype))


class ClearPoseDataset(FrameDataset):
    """One ClearPose split (``train``, a test category, or ``test`` = all test categories).

    Args:
        root: dataset root (see the module docstring).
        split: one of :data:`SPLITS`.
        opaque_ids: label ids of opaque objects, left out of the object mask.
        **settings: ``image_size``, ``depth_min``, ``depth_max``, ``augment``, ``skip_corrupt`` (see
            :class:`~htmnet.data.real.FrameDataset`).

    Frames are listed from the ``NNNNNN-color.png`` files of the split's scene folders; a scene
    folder the split lists but the root lacks is a layout error (an incomplete download would
    otherwise change the metrics silently).
    """

    layout = LAYOUT
    splits = tuple(SPLITS)

    def __init__(self, root: str | Path, split: str, opaque_ids: Sequence[int] = (), **settings: Any) -> None:
        super().__init__(root, split, **settings)
        self.opaque_ids = tuple(int(i) for i in opaque_ids)
        self.frames = self._index_frames()

    def _scene_folders(self) -> list[Path]:
        folders, missing = [], []
        for set_id, scenes in SPLITS[self.split]:
            set_folder = self.root / f"set{set_id}"
            if scenes is ALL_SCENES:
                found = sorted(
                    (p for p in set_folder.glob("scene*") if p.is_dir()), key=lambda p: (len(p.name), p.name)
                )
                folders += found
                if not found:
                    missing.append(f"set{set_id}/scene*")
                continue
            for scene in scenes:
                folder = set_folder / f"scene{scene}"
                if folder.is_dir():
                    folders.append(folder)
                else:
                    missing.append(f"set{set_id}/scene{scene}")
        if missing:
            shown = ", ".join(missing[:6]) + (" ..." if len(missing) > 6 else "")
            raise LAYOUT.error(self.root, f"the {self.split} split needs scene folders that are missing: {shown}")
        return folders

    def _index_frames(self) -> list[ClearPoseFrame]:
        frames = []
        for scene in self._scene_folders():
            stems = self.frame_stems(scene, "-color.png", "NNNNNN-color.png", f"{scene.relative_to(self.root)}/")
            frames += [ClearPoseFrame(scene, stem) for stem in stems]
        return frames

    def frame_paths(self, index: int) -> dict[str, Path]:
        """The rgb, depth, depth_gt and label files of frame ``index`` and its scene's metadata.mat."""
        frame = self.frames[index]
        paths = {key: frame.scene / f"{frame.frame_id}-{suffix}" for key, suffix in FILES.items()}
        return {**paths, "metadata": frame.scene / "metadata.mat"}

    def camera(self, index: int) -> FrameCamera:
        """Frame ``index``'s intrinsics and depth factor from its scene's ``metadata.mat``."""
        frame = self.frames[index]
        path = frame.scene / "metadata.mat"
        cameras = read_scene_metadata(path)
        if frame.frame_id not in cameras:
            raise CorruptFileError(path, f"no entry for frame {frame.frame_id} (it has {len(cameras)} frames)")
        return cameras[frame.frame_id]

    def load_frame(self, index: int) -> dict:
        paths = self.frame_paths(index)
        camera = self.camera(index)
        rgb = read_rgb(paths["rgb"])
        return self.sample_from_maps(
            index,
            rgb,
            read_depth_png(paths["depth"], camera.factor_depth),
            read_depth_png(paths["depth_gt"], camera.factor_depth),
            transparent_mask(read_label_map(paths["label"]), self.opaque_ids),
            camera.intrinsics,
            rgb.shape[:2],
        )


class ClearPoseDataModule(RealDataModule):
    """ClearPose loaders: train on the ``train`` split, validate and test on chosen splits.

    Args:
        root: dataset root (see :mod:`htmnet.data.clearpose`).
        split: the test split: ``test`` (all six test categories, default) or one category,
            e.g. ``new-background``; ``train`` evaluates on the training scenes.
        val_split: the validation split (default ``new-background``).
        opaque_ids: label ids of opaque objects, left out of the object mask.
        **settings: see :class:`~htmnet.data.real.RealDataModule` (the depth range 0 - 10 m, as
            the lineage's configs for real datasets other than the paper-era TransCG one).
    """

    dataset_class = ClearPoseDataset
    split_choices = tuple(SPLITS)

    def __init__(
        self,
        root: str | Path,
        split: str = "test",
        val_split: str = "new-background",
        opaque_ids: Sequence[int] = (),
        **settings: Any,
    ) -> None:
        super().__init__(root, val_split, split, **settings)
        self.opaque_ids = tuple(int(i) for i in opaque_ids)

    def dataset_options(self) -> dict:
        return {"opaque_ids": self.opaque_ids}
