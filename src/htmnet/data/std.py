"""STD (Dai et al. 2022, released with DREDS): real RealSense D415 frames of specular,
transparent and diffuse objects, ~27K frames in 30 scenes.

Layout of the dataset root::

    STD-CatKnown/<scene>/NNNN_color.png     scenes of known categories (train_* and test_* folders)
    STD-CatNovel/<scene>/NNNN_color.png     scenes of novel categories (test only)

and beside each ``NNNN_color.png``: ``NNNN_depth_415.exr`` (raw D415 depth, metres),
``NNNN_gt_depth.exr`` (ground truth, metres), ``NNNN_mask.png`` (instance ids, 255 =
background), ``NNNN_meta.txt`` (one line per instance: index, label, folder, name, scale,
material, pose; material 2 = transparent, 3 = specular, 0 / 1 = diffuse) and ``NNNN_coord.png``.

Frames are found by the glob ``<scene>/*_color.png``. Depth EXRs are read as their first
channel. Each map is resized to the working size on its own, whatever its stored resolution
(the ground truth may be stored at half size). Intrinsics: RealSense D415 at 1280x720,
fx 918.295, fy 917.544, cx = W/2 - 0.5, cy = H/2 - 0.5, rescaled to the working size.

The object mask holds the instances whose material is enabled; by default all of them, since
the paper trains on all categories. The paper trains on STD-CatKnown and tests on the test
scenes of STD-CatKnown and on STD-CatNovel. STD has no official list of CatKnown training
scenes; which scenes train and which test is set by ``catknown_train_scenes`` /
``catknown_test_scenes`` (a glob pattern on the scene folder names or a list of names;
default: folders named ``train_*`` train, folders named ``test_*`` test).
"""
from __future__ import annotations

import fnmatch
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from htmnet.core.camera import camera_matrix
from htmnet.core.errors import UserInputError
from htmnet.data.io import CorruptFileError, DatasetLayout, read_exr_depth, read_label_map, read_rgb
from htmnet.data.real import FrameDataset, RealDataModule, chosen_subset

SOURCE = (
    "the DREDS / STD project page, github.com/PKU-EPIC/DREDS "
    "(Dai et al. 2022, 'Domain Randomization-Enhanced Depth Simulation')"
)
EXPECTED = (
    "STD-CatKnown/<scene>/ and STD-CatNovel/<scene>/ folders holding NNNN_color.png, NNNN_depth_415.exr, "
    "NNNN_gt_depth.exr, NNNN_mask.png and NNNN_meta.txt per frame"
)
SUBSETS = {"catknown-train": "STD-CatKnown", "catknown-test": "STD-CatKnown", "catnovel-test": "STD-CatNovel"}
SPLITS = tuple(SUBSETS)
MATERIAL_CODES = {"transparent": (2,), "specular": (3,), "diffuse": (0, 1)}
D415_INTRINSICS = camera_matrix(918.295, 917.544, 1280 / 2 - 0.5, 720 / 2 - 0.5)
D415_HW = (720, 1280)
ScenesSpec = str | Sequence[str]


@dataclass(frozen=True)
class STDFrame:
    """One frame: the path prefix of its files (``<scene>/NNNN``) and its name."""

    prefix: Path
    name: str


LAYOUT = DatasetLayout(
    "STD", EXPECTED, SOURCE, markers=("STD-CatKnown/", "STD-CatNovel/"),
    absent="neither STD-CatKnown/ nor STD-CatNovel/ is there",
)


def natural_key(name: str) -> list:
    """Sort key that orders ``test_2`` before ``test_10``."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name)]


def select_scenes(available: Sequence[str], spec: ScenesSpec) -> list[str]:
    """The scene names of ``available`` chosen by ``spec``: a glob pattern or a list of names."""
    if isinstance(spec, str):
        return [name for name in available if fnmatch.fnmatchcase(name, spec)]
    wanted = [str(name) for name in spec]
    missing = sorted(set(wanted) - set(available))
    if missing:
        raise UserInputError(f"STD scenes {missing} are not in the subset (it has {list(available)})")
    return sorted(wanted, key=natural_key)


def _plain_scenes(spec: ScenesSpec) -> ScenesSpec:
    """A pattern string as it is, a list (or Hydra ListConfig) of names as a plain list."""
    return spec if isinstance(spec, str) else [str(name) for name in spec]


def parse_meta(path: Path) -> list[tuple[int, int]]:
    """``(instance index, material)`` per line of a STD ``NNNN_meta.txt``.

    A full line is ``index label folder name scale material qw qx qy qz tx ty tz``; DREDS'
    loader also accepts short lines ``index label material``, and so does this one.
    """
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found")
    instances = []
    for number, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), start=1):
        words = line.split()
        if not words:
            continue
        try:
            instances.append((int(words[0]), int(words[5] if len(words) > 5 else words[2])))
        except (IndexError, ValueError) as error:
            problem = f"line {number} is not 'index label folder name scale material ...' ({line!r})"
            raise CorruptFileError(path, problem) from error
    return instances


class STDDataset(FrameDataset):
    """One STD split.

    Args:
        root: folder holding ``STD-CatKnown/`` and / or ``STD-CatNovel/``.
        split: ``"catknown-train"``, ``"catknown-test"`` or ``"catnovel-test"``.
        catknown_train_scenes, catknown_test_scenes: which STD-CatKnown scene folders form the
            train and test splits: a glob pattern on the folder names or a list of names.
        materials: materials whose instances form the object mask, among ``"transparent"``,
            ``"specular"`` and ``"diffuse"`` (default all: the paper trains on all categories).
        **settings: ``image_size``, ``depth_min``, ``depth_max``, ``augment``, ``skip_corrupt`` (see
            :class:`~htmnet.data.real.FrameDataset`).
    """

    layout = LAYOUT
    splits = SPLITS

    def __init__(
        self,
        root: str | Path,
        split: str,
        catknown_train_scenes: ScenesSpec = "train_*",
        catknown_test_scenes: ScenesSpec = "test_*",
        materials: Sequence[str] = ("transparent", "specular", "diffuse"),
        **settings: Any,
    ) -> None:
        super().__init__(root, split, **settings)
        self.materials = chosen_subset("STD materials", materials, tuple(MATERIAL_CODES))
        self.material_codes = frozenset(code for material in self.materials for code in MATERIAL_CODES[material])
        scenes_spec = {"catknown-train": catknown_train_scenes, "catknown-test": catknown_test_scenes}.get(split, "*")
        self.frames = self._index_frames(scenes_spec)

    def _index_frames(self, scenes_spec: ScenesSpec) -> list[STDFrame]:
        subset = SUBSETS[self.split]
        subset_folder = self.root / subset
        if not subset_folder.is_dir():
            raise LAYOUT.error(self.root, f"{subset}/ is missing (needed for split {self.split!r})")
        available = sorted((path.name for path in subset_folder.iterdir() if path.is_dir()), key=natural_key)
        scenes = select_scenes(available, scenes_spec)
        if not scenes:
            raise LAYOUT.error(
                self.root,
                f"no scene folder of {subset}/ matches {scenes_spec!r} for split {self.split!r} (it has {available}); "
                "set data.catknown_train_scenes / data.catknown_test_scenes",
            )
        frames = []
        for scene in scenes:
            where = f"{subset}/{scene}/"
            stems = self.frame_stems(subset_folder / scene, "_color.png", "NNNN_color.png", where, natural_key)
            frames += [STDFrame(subset_folder / scene / stem, f"{subset}/{scene}/{stem}") for stem in stems]
        return frames

    def frame_paths(self, index: int) -> dict[str, Path]:
        """The rgb, depth, depth_gt, mask and meta files of frame ``index``."""
        prefix = self.frames[index].prefix
        return {
            key: prefix.with_name(prefix.name + suffix)
            for key, suffix in (
                ("rgb", "_color.png"),
                ("depth", "_depth_415.exr"),
                ("depth_gt", "_gt_depth.exr"),
                ("mask", "_mask.png"),
                ("meta", "_meta.txt"),
            )
        }

    def object_mask(self, instance_ids: np.ndarray, meta: list[tuple[int, int]]) -> np.ndarray:
        """Pixels of the instances whose material is enabled."""
        enabled = [index for index, material in meta if material in self.material_codes]
        return np.isin(instance_ids, enabled)

    def load_frame(self, index: int) -> dict:
        paths = self.frame_paths(index)
        mask = self.object_mask(read_label_map(paths["mask"]), parse_meta(paths["meta"]))
        return self.sample_from_maps(
            index,
            read_rgb(paths["rgb"]),
            read_exr_depth(paths["depth"]),
            read_exr_depth(paths["depth_gt"]),
            mask,
            D415_INTRINSICS,
            D415_HW,
        )


class STDDataModule(RealDataModule):
    """STD loaders: train on STD-CatKnown's train scenes, validate / test on chosen splits.

    Args:
        root: folder holding ``STD-CatKnown/`` and ``STD-CatNovel/``.
        catknown_train_scenes, catknown_test_scenes: see :class:`STDDataset`.
        materials: materials forming the object mask (default all).
        val_split, split: the ``"catknown-test"`` or ``"catnovel-test"`` (or ``"catknown-train"``).
        **settings: see :class:`~htmnet.data.real.RealDataModule` (STD gives no depth range;
            0 - 10 m as in the TransCG-lineage configs for other datasets).
    """

    dataset_class = STDDataset
    split_choices = SPLITS
    train_split = "catknown-train"

    def __init__(
        self,
        root: str | Path,
        catknown_train_scenes: ScenesSpec = "train_*",
        catknown_test_scenes: ScenesSpec = "test_*",
        materials: Sequence[str] = ("transparent", "specular", "diffuse"),
        val_split: str = "catknown-test",
        split: str = "catknown-test",
        **settings: Any,
    ) -> None:
        super().__init__(root, val_split, split, **settings)
        self.catknown_train_scenes = _plain_scenes(catknown_train_scenes)
        self.catknown_test_scenes = _plain_scenes(catknown_test_scenes)
        self.materials = tuple(str(material) for material in materials)

    def dataset_options(self) -> dict:
        return {
            "catknown_train_scenes": self.catknown_train_scenes,
            "catknown_test_scenes": self.catknown_test_scenes,
            "materials": self.materials,
        }
