"""The synthetic tabletop dataset and its DataModule (``data=synthetic``)."""
from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from htmnet.core.errors import ArgumentError, UserInputError
from htmnet.data.datamodule import DepthDataModule, Stage
from htmnet.data.sample import build_sample
from htmnet.data.synthetic.casting import camera_rays, cast_scene
from htmnet.data.synthetic.pathtracing import PathTracedColour
from htmnet.data.synthetic.scene import SceneOptions, TabletopScene, sample_scene
from htmnet.data.synthetic.sensor import sensor_depth
from htmnet.data.synthetic.shading import shade

SPLIT_IDS = {"train": 0, "val": 1, "test": 2}


COLOUR_RENDERERS = ("raster", "pathtraced")
"""How :class:`SyntheticTabletopDataset` draws the colour image (``data.colour_renderer``): ``raster``,
the built-in shading (:mod:`~htmnet.data.synthetic.shading`), or ``pathtraced``, Mitsuba 3's path
tracer (:mod:`~htmnet.data.synthetic.pathtracing`); depth and masks are the ray caster's either way."""


def render_sample(scene: TabletopScene, rng: np.random.Generator, depth_min: float, depth_max: float,
                  colour=shade):
    """Render one scene: rgb (3, H, W), ground truth (H, W), raw depth (H, W), mask (H, W).

    ``colour(scene, rays, geometry, rng)`` draws the colour image (:func:`shade`, or a
    :class:`~htmnet.data.synthetic.pathtracing.PathTracedColour`); it draws from ``rng`` before
    the sensor model does, the same draws whichever it is, so the depth maps do not depend on it.
    """
    height, width = scene.image_size
    rays = camera_rays(scene.intrinsics, height, width)
    geometry = cast_scene(scene, rays)
    rgb = colour(scene, rays, geometry, rng)
    gt, raw, mask = sensor_depth(scene, rays, geometry, depth_min, depth_max, rng)
    return rgb, gt, raw, mask


class SyntheticTabletopDataset(Dataset):
    """Procedural tabletop RGB-D frames, generated in ``__getitem__``.

    Sample ``index`` of ``split`` is drawn from ``np.random.default_rng([seed, split_id, index])``:
    the same triple always gives the same arrays, and the three splits never share a stream.

    Args:
        num_samples: length of the split.
        image_size: ``(H, W)`` of every map; the scene is ray-cast at that size.
        split: ``"train"``, ``"val"`` or ``"test"``.
        seed: base seed of the dataset.
        depth_min, depth_max: valid depth range in metres; readings outside become 0.
        colour_renderer: one of :data:`COLOUR_RENDERERS`.
        samples_per_pixel, colour_cache: the path tracer's samples per pixel and the folder its
            images are cached in (``None``: not cached); used with ``colour_renderer="pathtraced"``.
        pathtraced_share: with ``colour_renderer="pathtraced"``, the share of the samples that are
            path-traced (the rest raster-shaded, the same scenes): sample ``index`` is path-traced when
            ``default_rng([seed, split, index, 1]).random() < pathtraced_share``, a stream of its own.
        **scene_options: fields of :class:`SceneOptions` (object count, material shares,
            shapes, camera ranges, depth noise, hole blobs).
    """

    def __init__(
        self,
        num_samples: int,
        image_size: tuple[int, int] = (240, 320),
        split: Stage = "train",
        seed: int = 0,
        depth_min: float = 0.3,
        depth_max: float = 1.5,
        colour_renderer: str = "raster",
        samples_per_pixel: int = 16,
        colour_cache: str | None = None,
        pathtraced_share: float = 1.0,
        **scene_options,
    ) -> None:
        if not 0 <= pathtraced_share <= 1:
            raise ArgumentError(f"SyntheticTabletopDataset: {{pathtraced_share}} must lie in [0, 1], got "
                                f"{pathtraced_share}", "pathtraced_share")
        if colour_renderer not in COLOUR_RENDERERS:
            raise ArgumentError(
                f"SyntheticTabletopDataset: {{colour_renderer}} must be one of {COLOUR_RENDERERS}, "
                f"got {colour_renderer!r}",
                "colour_renderer",
            )
        if split not in SPLIT_IDS:
            raise UserInputError(f"SyntheticTabletopDataset: split must be one of {tuple(SPLIT_IDS)}, got {split!r}")
        if int(num_samples) < 1:
            raise UserInputError(f"SyntheticTabletopDataset: num_samples must be >= 1, got {num_samples}")
        height, width = (int(s) for s in image_size)
        if height < 8 or width < 8:
            raise UserInputError(f"SyntheticTabletopDataset: image_size must be at least 8x8, got {image_size}")
        if not 0 < depth_min < depth_max:
            raise UserInputError(
                f"SyntheticTabletopDataset: need 0 < depth_min < depth_max, got {depth_min} and {depth_max}"
            )
        unknown = set(scene_options) - set(SceneOptions.__dataclass_fields__)
        if unknown:
            raise UserInputError(
                f"SyntheticTabletopDataset: unknown scene options {sorted(unknown)}; "
                f"valid ones are {sorted(SceneOptions.__dataclass_fields__)}"
            )
        for key in ("shapes", "shape_weights", "camera_distance", "camera_tilt_deg", "depth_noise_mm",
                    "lidar_backscatter", "lathe_kinds", "range_limit_m", "oblique_dropout", "glare_washout",
                    "glass_distortion", "table_albedo_scale"):
            if scene_options.get(key) is not None:
                scene_options[key] = tuple(scene_options[key])
        self.options = SceneOptions(**scene_options)
        self.num_samples = int(num_samples)
        self.image_size = (height, width)
        self.split = split
        self.seed = int(seed)
        self.depth_min = float(depth_min)
        self.depth_max = float(depth_max)
        self.colour_renderer = colour_renderer
        self.colour = shade if colour_renderer == "raster" else PathTracedColour(samples_per_pixel, colour_cache)
        self.pathtraced_share = float(pathtraced_share)

    def __len__(self) -> int:
        return self.num_samples

    def _rng(self, index: int) -> np.random.Generator:
        if not 0 <= index < self.num_samples:
            raise IndexError(f"SyntheticTabletopDataset[{self.split}]: index {index} out of range {self.num_samples}")
        return np.random.default_rng([self.seed, SPLIT_IDS[self.split], index])

    def scene(self, index: int) -> TabletopScene:
        """The scene behind sample ``index`` (camera, table, objects), as ``__getitem__`` draws it."""
        return sample_scene(self._rng(index), self.image_size, self.options)

    def colour_of(self, index: int):
        """What draws sample ``index``'s colour image (see ``pathtraced_share``)."""
        if self.colour is shade or self.pathtraced_share >= 1:
            return self.colour
        choice = np.random.default_rng([self.seed, SPLIT_IDS[self.split], index, 1]).random()
        return self.colour if choice < self.pathtraced_share else shade

    def __getitem__(self, index: int) -> dict:
        rng = self._rng(index)
        scene = sample_scene(rng, self.image_size, self.options)
        rgb, gt, raw, mask = render_sample(scene, rng, self.depth_min, self.depth_max, self.colour_of(index))
        name = f"synthetic-{self.split}-{index:06d}"
        return build_sample(torch.from_numpy(rgb), raw, gt, mask, mask & (gt > 0), scene.intrinsics, name)


class SyntheticDataModule(DepthDataModule):
    """Train / val / test splits of :class:`SyntheticTabletopDataset` (``data=synthetic``).

    Args:
        num_train, num_val, num_test: samples per split.
        seed: base seed; the split is part of every sample's seed, so splits are disjoint.
        image_size, depth_min, depth_max, batch_size, num_workers, pin_memory: see
            :class:`~htmnet.data.datamodule.DepthDataModule`.
        colour_renderer, samples_per_pixel, colour_cache, pathtraced_share: how the colour images are drawn (see
            :class:`SyntheticTabletopDataset`).
        aspect: how inference brings a camera frame of another aspect ratio to ``image_size``
            (stored in checkpoints; see :func:`htmnet.data.preprocess.working_size`): ``keep``, as
            the scenes are rendered unstretched, or ``stretch``.
        **scene_options: fields of :class:`SceneOptions`.
    """

    def __init__(
        self,
        num_train: int = 2000,
        num_val: int = 64,
        num_test: int = 128,
        seed: int = 0,
        image_size: tuple[int, int] = (96, 128),
        depth_min: float = 0.3,
        depth_max: float = 1.5,
        batch_size: int = 8,
        num_workers: int = 2,
        pin_memory: bool = False,
        aspect: str = "keep",
        colour_renderer: str = "raster",
        samples_per_pixel: int = 16,
        colour_cache: str | None = None,
        pathtraced_share: float = 1.0,
        **scene_options,
    ) -> None:
        super().__init__(image_size, depth_min, depth_max, batch_size, num_workers, pin_memory)
        if aspect not in ("keep", "stretch"):
            raise ArgumentError(f"{{aspect}} must be keep or stretch, got {aspect!r}", "aspect")
        self.aspect = aspect
        self.num_samples = {"train": int(num_train), "val": int(num_val), "test": int(num_test)}
        for split, count in self.num_samples.items():
            if count < 1:
                raise ArgumentError(f"SyntheticDataModule: {{num_{split}}} must be >= 1, got {count}", f"num_{split}")
        self.seed = int(seed)
        self.scene_options = dict(scene_options)
        self.colour_options = {"colour_renderer": colour_renderer, "samples_per_pixel": samples_per_pixel,
                               "colour_cache": colour_cache, "pathtraced_share": pathtraced_share}
        self.build_dataset("train")  # validates the options now rather than at the first batch

    def build_dataset(self, stage: Stage) -> SyntheticTabletopDataset:
        return SyntheticTabletopDataset(
            self.num_samples[stage],
            image_size=self.image_size,
            split=stage,
            seed=self.seed,
            depth_min=self.depth_min,
            depth_max=self.depth_max,
            **self.colour_options,
            **self.scene_options,
        )
