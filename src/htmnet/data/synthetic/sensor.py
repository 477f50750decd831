"""What the depth camera of a synthetic scene reads: a stereo pair (D4xx) or a lidar (L515).

Raw depth is the ground truth with depth-dependent noise (sigma ~ k z^2), 1 mm quantisation,
stereo-occlusion shadows beside foreground edges (stereo only), dropped pixels on depth
discontinuities, a few hole blobs and far-range speckle; optionally, a stereo pair's speckled
holes on surfaces seen edge-on, patches lost under a bright glare and a far limit beyond which
nothing is read. On transparent and
specular objects the reading fails in the two ways of the paper's Fig. 1, at per-object rates:
it is missing, or it reads behind the surface. A stereo pair (and a lidar on metal) reads a per-object
fraction of the way to the surface behind along the same ray; a lidar on glass reads the mix of
its returns from the glass's front and back walls and the surface behind
(:mod:`htmnet.data.synthetic.multipath`). With ``gt_from_readings`` the ground truth is built as
ClearPose builds it: the reading wherever there is one off the transparent / specular objects.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from htmnet.data.preprocess import zero_outside_range
from htmnet.data.synthetic.casting import SceneGeometry, cast_back_walls
from htmnet.data.synthetic.geometry import F32
from htmnet.data.synthetic.multipath import lidar_glass_depth
from htmnet.data.synthetic.scene import FIRST_OBJECT_ID, MATERIALS, TabletopScene, object_table

_DEPTH_QUANTUM_M = 1e-3


def sensor_depth(scene: TabletopScene, rays: np.ndarray, geometry: SceneGeometry, depth_min: float, depth_max: float,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ground truth, raw reading and object mask, each (H, W)."""
    height, width = scene.image_size
    depth_opaque, normals_opaque = geometry.depth_opaque, geometry.normals_opaque
    depth_front, ids_front, normals_front = geometry.depth_front, geometry.ids_front, geometry.normals_front
    table = object_table(scene.objects)

    gt = zero_outside_range(depth_front, depth_min, depth_max).astype(F32, copy=False)
    mask = depth_front < depth_opaque

    # What the sensor reads through glass and mirrors: a point between the surface and the one
    # behind it, at the object's read-through fraction, varied smoothly across the object
    # (nothing where nothing lies behind).
    through = random_field(rng, height, width, 16)
    fraction = np.clip(table.read_through[ids_front] * (0.6 + 0.8 * through), 0, 1)
    behind = np.where(np.isfinite(depth_opaque), depth_opaque, np.inf)
    offset = np.where(table.read_behind[ids_front] > 0,  # a mildly transparent object: a fixed distance
                      np.minimum(table.read_behind[ids_front] * (0.6 + 0.8 * through), behind - depth_front),
                      fraction * (behind - depth_front))
    sensed = np.where(mask, depth_front + offset, depth_front)
    if scene.sensor == "lidar":
        glass = mask & (table.material[ids_front] == MATERIALS.index("transparent"))
        sensed[glass] = _lidar_glass(scene, rays, glass, depth_opaque, normals_opaque, depth_front, ids_front,
                                     normals_front)
    sensed = np.where(np.isfinite(sensed), sensed, 0).astype(F32)
    noisy = sensed + scene.depth_noise_m * sensed ** 2 * rng.standard_normal(sensed.shape, F32)
    raw = np.round(noisy / _DEPTH_QUANTUM_M) * _DEPTH_QUANTUM_M
    holes = np.zeros((height, width), bool)

    # Missing patches on transparent / specular objects (smooth field against the object's share).
    patch_field = random_field(rng, height, width, 12)
    holes |= mask & (patch_field < table.missing[ids_front])

    # Stereo occlusion (stereo sensors only): pixel x is hidden from the second view when a
    # pixel x + k to its right has a disparity larger by >= k. Step edges do that, so the
    # largest step bounds k (a surface whose disparity climbs >= 1 px per px, seen at grazing
    # angles, is left out).
    fx = float(scene.intrinsics[0, 0])
    disparity = np.where(sensed > 0, fx * scene.stereo_baseline_m / np.maximum(sensed, 1e-3), 0)
    largest_step = float(np.diff(disparity, axis=1).max())
    span = int(min(max(1, math.ceil(largest_step) + 1), max(2, width // 24))) if scene.sensor == "stereo" else 0
    for k in range(1, span + 1):
        holes[:, :-k] |= disparity[:, k:] - disparity[:, :-k] >= k

    # Dropped pixels on depth discontinuities (including object outlines).
    jump_v = np.abs(np.diff(gt, axis=0)) > 0.03 * np.maximum(gt[1:], gt[:-1])
    jump_u = np.abs(np.diff(gt, axis=1)) > 0.03 * np.maximum(gt[:, 1:], gt[:, :-1])
    edges = np.zeros((height, width), np.uint8)
    edges[1:] |= jump_v
    edges[:, 1:] |= jump_u
    edges = cv2.dilate(edges, np.ones((3, 3), np.uint8)).astype(bool)
    holes |= edges & (rng.random((height, width), dtype=F32) < scene.edge_dropout)

    # A few blobs and far-range speckle.
    blobs = np.zeros((height, width), np.uint8)
    for _ in range(scene.hole_blob_count):
        centre = (int(rng.integers(width)), int(rng.integers(height)))
        axes = (max(1, int(rng.uniform(0.005, 0.03) * width)), max(1, int(rng.uniform(0.005, 0.03) * width)))
        cv2.ellipse(blobs, centre, axes, rng.uniform(0, 180), 0, 360, 1, -1)
    speckle = random_field(rng, height, width, 4, cv2.INTER_LINEAR)
    holes |= blobs.astype(bool) | (speckle < 0.35 * np.clip((sensed - 1.0) / 0.6, 0, 1))
    if scene.oblique_dropout > 0:
        holes |= ~mask & (_grained_uniform(rng, height, width, scene.oblique_dropout_grain)
                          < _edge_on_dropout(scene, rays, normals_opaque))
    if scene.glare is not None and scene.glare.washout > 0 and scene.sensor == "stereo":
        holes |= ~mask & _glare_washout(scene, rng)
    holes |= sensed > scene.range_limit_m

    raw = zero_outside_range(np.where(holes, 0, raw), depth_min, depth_max).astype(F32, copy=False)
    if scene.gt_from_readings:  # as ClearPose's depth_true: the objects rendered over the reading
        gt = np.where(~mask & (raw > 0), raw, gt)
    return gt, raw, mask


def _glare_washout(scene: TabletopScene, rng: np.random.Generator) -> np.ndarray:
    """(H, W) bool: the readings a stereo pair loses where a glare outshines its projected pattern:
    patches of a smooth random field below the local share, ``washout`` where the glare adds a
    radiance of 3 or more (the camera long saturated), falling linearly to none at 1."""
    height, width = scene.image_size
    share = scene.glare.washout * np.clip((scene.glare.radiance(height, width) - 1) / 2, 0, 1)
    field = random_field(rng, height, width, 8, cv2.INTER_LINEAR)  # stays in [0, 1): a share of 1 loses every reading
    return field < share


def random_field(rng: np.random.Generator, height: int, width: int, cell: int,
                  interpolation: int = cv2.INTER_CUBIC) -> np.ndarray:
    """(H, W) float32 random field smooth over about ``cell`` pixels: uniform values on a grid of
    ``cell``-pixel cells (at least 2 x 2), resized up with ``interpolation``."""
    coarse = rng.random((max(2, height // cell), max(2, width // cell)), dtype=F32)
    return cv2.resize(coarse, (width, height), interpolation=interpolation)


def _grained_uniform(rng: np.random.Generator, height: int, width: int, grain: int) -> np.ndarray:
    """(H, W) values uniform in [0, 1): independent per pixel for ``grain`` 1; else a random field
    smooth over about ``grain`` pixels, ranked back to uniform (so that ``field < chance`` still
    loses the share ``chance``, in clumps)."""
    if grain == 1:
        return rng.random((height, width), dtype=F32)
    field = random_field(rng, height, width, grain).ravel()
    ranks = np.empty(field.size, F32)
    ranks[field.argsort(kind="stable")] = np.arange(field.size, dtype=F32) / F32(field.size)
    return ranks.reshape(height, width)


def _edge_on_dropout(scene: TabletopScene, rays: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(H, W) chance that a stereo pair loses the reading of an opaque surface: ``oblique_dropout``
    where it is seen edge-on, falling linearly with the cosine of the incidence angle to none
    at 45 degrees (cosine 0.7) and beyond."""
    cosine = np.abs((normals * rays).sum(axis=0)) / np.linalg.norm(rays, axis=0)
    return (scene.oblique_dropout * np.clip((0.7 - cosine) / 0.5, 0, 1)).astype(F32)


def _lidar_glass(scene: TabletopScene, rays, glass, depth_opaque, normals_opaque, depth_front, ids_front,
                 normals_front):
    """The lidar's reading on the ``glass`` pixels (N,): its multipath mix along each ray."""
    depth_back, normals_back = cast_back_walls(scene, rays, depth_front, ids_front, depth_opaque)
    view = rays[:, glass] / np.linalg.norm(rays[:, glass], axis=0)

    def cosine(normals):
        return np.abs((normals[:, glass] * view).sum(axis=0))

    optics = np.array([(o.refractive_index, o.shininess, o.backscatter, o.absorption,
                        o.profile.wall if o.profile is not None else 0.0) for o in scene.objects], F32)
    index, shininess, backscatter, absorption, wall = optics[ids_front[glass] - FIRST_OBJECT_ID].T
    return lidar_glass_depth(depth_front[glass], cosine(normals_front), depth_back[glass], cosine(normals_back),
                             depth_opaque[glass], cosine(normals_opaque), refractive_index=index,
                             shininess=shininess, backscatter=backscatter, absorption=absorption, wall=wall,
                             infrared_albedo=scene.infrared_albedo)
