"""TransCG (Fang et al. 2022): 57,715 real RGB-D frames of 130 scenes from two cameras.

Layout of the dataset root::

    metadata.json                         train / test scene ids, sample counts
    camera_intrinsics/1-camIntrinsics-D435.npy, 2-camIntrinsics-L515.npy   (3x3 at 1280x720)
    scene{S}/metadata.json                type (cluttered / isolated), split,
                                          D435_valid_perspective_list, L515_valid_perspective_list
    scene{S}/{perspective}/rgb{c}.png, depth{c}.png, depth{c}-gt.png, depth{c}-gt-mask.png

with camera ``c`` = 1 for the RealSense D435 (depth PNG value / 1000 = metres) and 2 for the
L515 (value / 4000). The gt mask holds 0/1 object pixels. The loss mask is the object pixels
with valid ground truth in every scene (``treat_all_cluttered=True``, the default: TDCNet and
TODE hard-code ``scene_type = "cluttered"`` in ``datasets/transcg.py``); with
``treat_all_cluttered=False`` it follows the official TransCG loader, which trains isolated
scenes on every valid ground-truth pixel. The default depth range 0 - 10 m is TDCNet's TransCG
config (``configs/train_transcg_val_transcg.yaml``).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from htmnet.core.camera import read_camera_npy
from htmnet.data.io import CorruptFileError, DatasetLayout, read_depth_png, read_json, read_mask, read_rgb
from htmnet.data.real import FrameDataset, RealDataModule, chosen_subset

SOURCE = "the TransCG project page, graspnet.net/transcg (Fang et al. 2022, 'TransCG')"
EXPECTED = (
    "metadata.json; camera_intrinsics/1-camIntrinsics-D435.npy and 2-camIntrinsics-L515.npy; "
    "scene1/ ... scene130/, each with metadata.json and one folder per perspective id holding "
    "rgb1.png, depth1.png, depth1-gt.png, depth1-gt-mask.png (camera 1, D435) and the same with 2 (L515)"
)


@dataclass(frozen=True)
class TransCGCamera:
    """One of TransCG's two cameras: its file index, depth PNG units per metre and intrinsics file."""

    index: int
    depth_scale: float
    intrinsics_file: str


CAMERAS = {
    "D435": TransCGCamera(1, 1000.0, "1-camIntrinsics-D435.npy"),
    "L515": TransCGCamera(2, 4000.0, "2-camIntrinsics-L515.npy"),
}
INTRINSICS_HW = (720, 1280)
FILES = {"rgb": "rgb{c}.png", "depth": "depth{c}.png", "depth_gt": "depth{c}-gt.png", "mask": "depth{c}-gt-mask.png"}
"""A frame's files in its perspective folder, for camera index ``c``."""
SPLITS = ("train", "test")


@dataclass(frozen=True)
class TransCGFrame:
    scene: int
    perspective: int
    camera: str
    isolated: bool

    @property
    def name(self) -> str:
        return f"scene{self.scene}/{self.perspective}/{self.camera}"


LAYOUT = DatasetLayout("TransCG", EXPECTED, SOURCE, markers=("metadata.json",), absent="metadata.json is missing")


def _load_intrinsics(root: Path, camera: TransCGCamera) -> np.ndarray:
    path = root / "camera_intrinsics" / camera.intrinsics_file
    if not path.is_file():
        raise LAYOUT.error(root, f"camera_intrinsics/{camera.intrinsics_file} is missing")
    return read_camera_npy(path)


class TransCGDataset(FrameDataset):
    """One split of TransCG, for some or both cameras.

    Frames are listed from the root and scene metadata at construction (no image is opened);
    the listing is checked against the sample counts of the root metadata.json, as the official
    loader does.

    Args:
        root: dataset root (see the module docstring).
        split: ``"train"`` or ``"test"`` (TransCG has no validation split).
        cameras: which cameras' frames to use, among ``"D435"`` and ``"L515"``.
        **settings: ``image_size``, ``depth_min``, ``depth_max``, ``augment``, ``skip_corrupt`` (see
            :class:`~htmnet.data.real.FrameDataset`).
        treat_all_cluttered: use the object mask for the loss in isolated scenes too (TDCNet /
            TODE, default); False follows the official TransCG loader.
    """

    layout = LAYOUT
    splits = SPLITS
    split_hint = " (TransCG has no validation split)"

    def __init__(
        self,
        root: str | Path,
        split: str,
        cameras: Sequence[str] = ("D435", "L515"),
        treat_all_cluttered: bool = True,
        **settings: Any,
    ) -> None:
        super().__init__(root, split, **settings)
        self.cameras = chosen_subset("TransCG cameras", cameras, tuple(CAMERAS))
        self.treat_all_cluttered = bool(treat_all_cluttered)
        self.intrinsics = {camera: _load_intrinsics(self.root, CAMERAS[camera]) for camera in self.cameras}
        self.frames = self._index_frames()

    def _index_frames(self) -> list[TransCGFrame]:
        metadata_path = self.root / "metadata.json"
        metadata = read_json(metadata_path)
        if not isinstance(metadata, dict) or self.split not in metadata:
            raise CorruptFileError(metadata_path, f"no {self.split!r} scene list; expected keys 'train' and 'test'")
        scenes = metadata[self.split]
        missing = [scene for scene in scenes if not (self.root / f"scene{scene}" / "metadata.json").is_file()]
        if missing:
            shown = ", ".join(f"scene{scene}" for scene in missing[:5]) + (" ..." if len(missing) > 5 else "")
            problem = f"{len(missing)} {self.split} scene folders or their metadata.json are missing ({shown})"
            raise LAYOUT.error(self.root, problem)
        frames = []
        for scene in scenes:
            scene_path = self.root / f"scene{scene}" / "metadata.json"
            scene_meta = read_json(scene_path)
            scene_type = scene_meta.get("type") if isinstance(scene_meta, dict) else None
            if scene_type not in ("cluttered", "isolated"):
                raise CorruptFileError(scene_path, f"'type' must be 'cluttered' or 'isolated', found {scene_type!r}")
            if scene_meta.get("split", self.split) != self.split:
                problem = f"scene listed as {self.split} in metadata.json but its split is {scene_meta['split']!r}"
                raise CorruptFileError(scene_path, problem)
            for camera in self.cameras:
                key = f"{camera}_valid_perspective_list"
                if key not in scene_meta:
                    raise CorruptFileError(scene_path, f"missing {key!r}")
                isolated = scene_type == "isolated"
                frames += [TransCGFrame(int(scene), int(view), camera, isolated) for view in scene_meta[key]]
        if not frames:
            raise LAYOUT.error(self.root, f"the {self.split} scenes list no frames for cameras {self.cameras}")
        for camera in self.cameras:
            expected = metadata.get(f"{self.split}_{camera}_samples")
            found = sum(frame.camera == camera for frame in frames)
            if expected is not None and found != expected:
                raise LAYOUT.error(
                    self.root,
                    f"the scene metadata list {found} {self.split} {camera} frames but metadata.json says {expected} "
                    "(an incomplete or mixed-up download)",
                )
        return frames

    def frame_paths(self, index: int) -> dict[str, Path]:
        """The rgb, depth, depth_gt and mask files of frame ``index``."""
        frame = self.frames[index]
        folder = self.root / f"scene{frame.scene}" / str(frame.perspective)
        return {key: folder / name.format(c=CAMERAS[frame.camera].index) for key, name in FILES.items()}

    def load_frame(self, index: int) -> dict:
        frame = self.frames[index]
        paths = self.frame_paths(index)
        scale = CAMERAS[frame.camera].depth_scale
        mask = read_mask(paths["mask"])
        loss_region = np.ones_like(mask) if frame.isolated and not self.treat_all_cluttered else None
        return self.sample_from_maps(
            index,
            read_rgb(paths["rgb"]),
            read_depth_png(paths["depth"], scale),
            read_depth_png(paths["depth_gt"], scale),
            mask,
            self.intrinsics[frame.camera],
            INTRINSICS_HW,
            loss_mask=loss_region,
        )


class TransCGDataModule(RealDataModule):
    """TransCG train / val / test loaders.

    TransCG has no validation split: ``val`` is the test split unless ``val_split="train"``.
    ``augment`` applies the official train-time augmentation to the train split only.

    Args:
        root: dataset root (see :mod:`htmnet.data.transcg`).
        cameras: cameras to use, among ``"D435"`` and ``"L515"``.
        treat_all_cluttered: object-mask loss in isolated scenes too (TDCNet / TODE, default);
            False: every valid pixel of isolated scenes (official TransCG).
        val_split: TransCG split used for validation, ``"test"`` or ``"train"``.
        **settings: see :class:`~htmnet.data.real.RealDataModule` (the depth range 0 - 10 m is
            TDCNet's TransCG config; TransCG's early default config is 0.3 - 1.5).
    """

    dataset_class = TransCGDataset
    split_choices = SPLITS

    def __init__(
        self,
        root: str | Path,
        cameras: Sequence[str] = ("D435", "L515"),
        treat_all_cluttered: bool = True,
        val_split: str = "test",
        **settings: Any,
    ) -> None:
        super().__init__(root, val_split, "test", **settings)
        self.cameras = tuple(str(camera) for camera in cameras)
        self.treat_all_cluttered = bool(treat_all_cluttered)

    def dataset_options(self) -> dict:
        return {"cameras": self.cameras, "treat_all_cluttered": self.treat_all_cluttered}
