"""Procedural RGB-D tabletop scenes with transparent and specular objects.

The built-in dataset (``data=synthetic``) stands in for TransCG / ClearGrasp / STD where those
cannot be downloaded. Every sample is generated on the fly, deterministically from
``(seed, split, index)``:

* **Geometry.** A pinhole camera looks down at a table plane of random tilt, roll and distance;
  beyond the table's far edge stand a wall and, lower down, the floor. One to six objects rest
  on the table, close together or touching: primitives (boxes, cylinders, spheres, cones) and,
  most often, surfaces of revolution from random profiles (:class:`LatheProfile`: bottles, wine
  glasses, tumblers, flasks, bowls, jars; containers open at the top with thin walls, a rim, an
  inner wall and bottom), each glass, metal or an opaque distractor. Ground-truth depth is
  exact: analytic ray casting against every primitive and every cone-frustum piece of a
  profile, vectorised over the pixels of the object's screen box.
* **Sensor.** A scene is seen by a stereo pair (D4xx) or, with ``lidar_prob``, a lidar (L515).
  Raw depth is the ground truth with depth-dependent noise (sigma ~ k z^2), 1 mm quantisation,
  stereo-occlusion shadows beside foreground edges (stereo only), dropped pixels on depth
  discontinuities and a few hole blobs. On transparent and specular objects the reading fails
  in the two ways of the paper's Fig. 1, at per-object rates: it is missing (0; most of the
  glass for stereo, little for a lidar) or it reads behind the surface, a per-object fraction
  of the way to the surface behind it along the same ray (table, wall or an opaque object),
  varied smoothly across the object. The rates follow the real frames'
  statistics (``scripts/sensor_statistics.py``). With ``gt_from_readings`` the ground truth
  is built as real datasets build it (ClearPose: the objects rendered over the raw depth): the
  reading wherever there is one off the transparent / specular objects.
* **Colour.** Lambert + ambient shading with a random directional light and cast shadows on
  procedural textures (wood, checker, noise, solid). Transparent objects show the scene behind
  them refracted (a normal-dependent displacement), tinted, with Fresnel rims and specular
  highlights; specular objects mirror their surroundings and a room with light panels. A camera
  response follows (lens blur, exposure, white balance, noise, gamma, JPEG for half of the
  frames). The colour image therefore carries a real cue of where the objects are and of their
  shape.

The sample follows :mod:`htmnet.data.sample`; ``mask`` marks the visible transparent and
specular pixels.
"""
from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from htmnet.data.datamodule import DepthDataModule, Stage
from htmnet.core.errors import UserInputError

SPLIT_IDS = {"train": 0, "val": 1, "test": 2}
SHAPES = ("box", "cylinder", "sphere", "cone", "lathe")
MATERIALS = ("diffuse", "transparent", "specular")
TABLE_TEXTURES = ("wood", "checker", "noise", "solid")

TABLE, WALL, FLOOR, EMPTY = 0, 1, 2, 3
FIRST_OBJECT_ID = 4
"""Surface ids of the id maps: background planes first, object ``k`` is ``FIRST_OBJECT_ID + k``."""

_HIT_EPS = 1e-4
_DEPTH_QUANTUM_M = 1e-3
_SHADOW_OFFSET_M = 2e-3
_NOISE_GRID = 64
_F32 = np.float32


# ----------------------------------------------------------------------------- ray casting
def _intersect_box(o: np.ndarray, d: np.ndarray, half_x: float, half_y: float, height: float):
    """Slab test against the box ``|x|<=half_x, |y|<=half_y, 0<=z<=height`` (local frame).

    ``o`` is (3, 1) or (3, N), ``d`` is (3, N). Returns the ray parameter ``t`` (inf on a miss)
    and the outward normal at the entry point, (3, N).
    """
    lo = np.array([-half_x, -half_y, 0.0], _F32)[:, None]
    hi = np.array([half_x, half_y, height], _F32)[:, None]
    inv = 1.0 / np.where(np.abs(d) < 1e-12, _F32(1e-12), d)
    t1 = (lo - o) * inv
    t2 = (hi - o) * inv
    t_entry = np.minimum(t1, t2)
    axis = t_entry.argmax(axis=0)
    columns = np.arange(d.shape[1])
    t_near = t_entry[axis, columns]
    t_far = np.maximum(t1, t2).min(axis=0)
    hit = (t_near <= t_far) & (t_near > _HIT_EPS)
    normal = np.zeros_like(d)
    normal[axis, columns] = -np.sign(d[axis, columns])
    return np.where(hit, t_near, np.inf).astype(_F32), normal


def _intersect_cylinder(o: np.ndarray, d: np.ndarray, radius: float, height: float):
    """Upright cylinder ``x^2+y^2<=radius^2, 0<=z<=height``: side wall and top cap (the base
    stands on the table and is never seen)."""
    ox, oy, oz = o
    dx, dy, dz = d
    a = dx * dx + dy * dy
    b = ox * dx + oy * dy
    c = ox * ox + oy * oy - radius * radius
    disc = b * b - a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        t_side = (-b - np.sqrt(disc)) / a
        t_cap = (height - oz) / dz
    z_side = oz + t_side * dz
    side = (disc >= 0) & (a > 1e-12) & (t_side > _HIT_EPS) & (z_side >= 0) & (z_side <= height)
    x_cap, y_cap = ox + t_cap * dx, oy + t_cap * dy
    cap = (t_cap > _HIT_EPS) & (x_cap * x_cap + y_cap * y_cap <= radius * radius)
    t = np.where(side, t_side, np.inf)
    use_cap = cap & (t_cap < t)
    t = np.where(use_cap, t_cap, t)
    tf = np.where(np.isfinite(t), t, 0)
    normal = np.stack([(ox + tf * dx) / radius, (oy + tf * dy) / radius, np.zeros_like(tf)])
    normal[:, use_cap] = np.array([[0.0], [0.0], [1.0]], _F32)
    return t.astype(_F32), normal.astype(_F32)


def _intersect_sphere(o: np.ndarray, d: np.ndarray, radius: float):
    """Sphere of ``radius`` resting on the table: centre at local ``(0, 0, radius)``."""
    oc = o - np.array([0.0, 0.0, radius], _F32)[:, None]
    a = (d * d).sum(axis=0)
    b = (oc * d).sum(axis=0)
    c = (oc * oc).sum(axis=0) - radius * radius
    disc = b * b - a * c
    with np.errstate(invalid="ignore"):
        t = (-b - np.sqrt(disc)) / a
    t = np.where((disc >= 0) & (t > _HIT_EPS), t, np.inf).astype(_F32)
    normal = (oc + np.where(np.isfinite(t), t, 0) * d) / radius
    return t, normal.astype(_F32)


def _intersect_cone(o: np.ndarray, d: np.ndarray, radius: float, height: float):
    """Upright cone, base of ``radius`` on the table, apex at local ``(0, 0, height)``.

    Solves ``x^2 + y^2 = k^2 (height - z)^2`` (``k = radius / height``) for both roots and keeps
    the nearest one on the lower nappe ``0 <= z <= height`` (the base stands on the table).
    """
    ox, oy, oz = o
    dx, dy, dz = d
    k2 = (radius / height) ** 2
    w = height - oz
    a = dx * dx + dy * dy - k2 * dz * dz
    b = ox * dx + oy * dy + k2 * w * dz
    c = ox * ox + oy * oy - k2 * w * w
    disc = b * b - a * c
    t = np.full(d.shape[1], np.inf, _F32)
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(disc)
        for t_root in ((-b - root) / a, (-b + root) / a):
            z = oz + t_root * dz
            ok = (disc >= 0) & (np.abs(a) > 1e-12) & (t_root > _HIT_EPS) & (z >= 0) & (z <= height)
            t = np.where(ok & (t_root < t), t_root, t)
    tf = np.where(np.isfinite(t), t, 0)
    x, y, z = ox + tf * dx, oy + tf * dy, oz + tf * dz
    normal = np.stack([x, y, k2 * (height - z) * np.ones_like(x)])
    normal /= np.linalg.norm(normal, axis=0) + 1e-12
    return t.astype(_F32), normal.astype(_F32)


def _frustum_hits(o: np.ndarray, d: np.ndarray, z: np.ndarray, r: np.ndarray):
    """Ray parameters of the hits with the frusta between consecutive knots of a profile.

    Segment ``j`` is the surface ``x^2 + y^2 = rho(z)^2`` with ``rho`` linear from ``r[j]`` at
    ``z[j]`` to ``r[j+1]`` at ``z[j+1]``. Both roots of the quadratic are kept where they lie on
    the segment; returns ``t`` (2, J, N) (inf elsewhere) and the slopes ``drho/dz`` (J, 1).
    """
    ox, oy, oz = o
    dx, dy, dz = d
    z0, z1 = z[:-1, None], z[1:, None]
    slope = (r[1:, None] - r[:-1, None]) / (z1 - z0)
    rho_o = r[:-1, None] + slope * (oz - z0)
    a = dx * dx + dy * dy - slope * slope * dz * dz
    b = ox * dx + oy * dy - rho_o * slope * dz
    c = ox * ox + oy * oy - rho_o * rho_o
    disc = b * b - a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(np.maximum(disc, 0))
        linear = np.abs(a) < 1e-12
        roots = np.stack([np.where(linear, -c / (2 * b), (-b - root) / a), np.where(linear, -c / (2 * b), (-b + root) / a)])
        hit_z = oz + roots * dz
        ok = (disc >= 0) & (roots > _HIT_EPS) & (hit_z >= z0) & (hit_z <= z1) & (rho_o + slope * roots * dz >= 0)
    return np.where(ok, roots, np.inf), slope


def _disc_hit(o: np.ndarray, d: np.ndarray, height: float, r_lo: float, r_hi: float) -> np.ndarray:
    """Ray parameter of the hit with the annulus ``r_lo <= rho <= r_hi`` at ``z = height`` (inf: miss)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (height - o[2]) / d[2]
    x, y = o[0] + t * d[0], o[1] + t * d[1]
    rho2 = x * x + y * y
    return np.where((t > _HIT_EPS) & (rho2 <= r_hi * r_hi) & (rho2 >= r_lo * r_lo), t, np.inf)


@dataclass(frozen=True)
class LatheProfile:
    """A surface of revolution about the local z axis: glassware, bottles, bowls.

    Args:
        z, r: (K+1,) knots of the outer profile, ``z`` rising from 0 (the table) to the height;
            the radius is linear between knots (each piece a cone frustum, cast exactly).
        open: a container open at the top (glass, cup, bowl, flask): the rim, the inner wall
            ``r - wall`` above ``base`` and the inner bottom at ``base`` are surfaces too;
            otherwise a closed top (a cap).
        wall: wall thickness, metres.
        base: height of the inner bottom (the solid foot / stem / base lies below it).
    """

    z: tuple[float, ...]
    r: tuple[float, ...]
    open: bool = False
    wall: float = 0.0
    base: float = 0.0

    @property
    def height(self) -> float:
        return self.z[-1]

    def inner(self) -> tuple[np.ndarray, np.ndarray]:
        """Knots of the inner wall, from ``base`` to the rim."""
        z, r = np.asarray(self.z, _F32), np.asarray(self.r, _F32)
        above = z > self.base
        inner_z = np.concatenate([[self.base], z[above]]).astype(_F32)
        inner_r = np.concatenate([[np.interp(self.base, z, r)], r[above]]) - self.wall
        return inner_z, np.maximum(inner_r, 1e-3).astype(_F32)

    def solid(self, x: np.ndarray, y: np.ndarray, height: np.ndarray) -> np.ndarray:
        """True where local points lie inside the glass / material (for the brute-force check)."""
        rho = np.sqrt(x * x + y * y)
        inside = (height >= 0) & (height <= self.height) & (rho <= np.interp(height, self.z, self.r))
        if self.open:
            inner_z, inner_r = self.inner()
            inside &= ~((height >= self.base) & (rho < np.interp(height, inner_z, inner_r)))
        return inside


def _intersect_lathe(o: np.ndarray, d: np.ndarray, profile: LatheProfile):
    """Nearest hit with a :class:`LatheProfile` and the normal there, facing the ray."""
    z, r = np.asarray(profile.z, _F32), np.asarray(profile.r, _F32)
    t_outer, slope_outer = _frustum_hits(o, d, z, r)
    pieces = [t_outer.min(axis=0)]
    slopes = [slope_outer]
    if profile.open:
        inner_z, inner_r = profile.inner()
        t_inner, slope_inner = _frustum_hits(o, d, inner_z, inner_r)
        pieces.append(t_inner.min(axis=0))
        slopes.append(slope_inner)
        caps = [_disc_hit(o, d, profile.height, float(inner_r[-1]), float(r[-1])),
                _disc_hit(o, d, profile.base, 0.0, float(inner_r[0]))]
    else:
        caps = [_disc_hit(o, d, profile.height, 0.0, float(r[-1]))]
    walls = np.concatenate(pieces)  # (J, N): every frustum segment, outer then inner
    slope = np.concatenate(slopes)[:, 0]
    candidates = np.concatenate([walls, np.stack(caps)])
    which = candidates.argmin(axis=0)
    columns = np.arange(d.shape[1])
    t = candidates[which, columns]
    tf = np.where(np.isfinite(t), t, 0)
    x, y, hz = o[0] + tf * d[0], o[1] + tf * d[1], o[2] + tf * d[2]
    on_wall = which < len(walls)
    rho = np.sqrt(x * x + y * y)
    k = slope[np.minimum(which, len(walls) - 1)]
    normal = np.stack([x, y, -k * rho])
    normal = np.where(on_wall[None], normal, np.array([[0.0], [0.0], [1.0]], _F32))
    normal /= np.linalg.norm(normal, axis=0) + 1e-12
    normal *= -np.sign((normal * d).sum(axis=0) + 1e-12)
    return t.astype(_F32), normal.astype(_F32)


LATHE_KINDS = ("bottle", "wine_glass", "tumbler", "flask", "bowl", "jar")


def _lathe_profile(rng: np.random.Generator) -> LatheProfile:
    """A random glass / bottle / bowl profile (metres)."""
    kind = LATHE_KINDS[rng.integers(len(LATHE_KINDS))]
    radius = rng.uniform(0.025, 0.055)
    wall = rng.uniform(0.0015, 0.004)
    if kind == "bottle":
        height = rng.uniform(0.14, 0.26)
        body, shoulder = rng.uniform(0.45, 0.65) * height, rng.uniform(0.08, 0.18) * height
        neck = rng.uniform(0.25, 0.4) * radius
        z = (0.0, body, body + shoulder, height)
        r = (radius, radius, neck, neck * rng.uniform(0.9, 1.15))
        return LatheProfile(z, r, open=bool(rng.random() < 0.5), wall=wall, base=rng.uniform(0.004, 0.01))
    if kind == "wine_glass":
        height = rng.uniform(0.13, 0.22)
        stem_top = rng.uniform(0.3, 0.5) * height
        stem = rng.uniform(0.06, 0.12) * radius
        widest = stem_top + rng.uniform(0.45, 0.7) * (height - stem_top)
        z = (0.0, 0.006, 0.02, stem_top, stem_top + 0.012, widest, height)
        r = (rng.uniform(0.6, 0.9) * radius, 0.5 * radius, stem, stem, 0.45 * radius, radius,
             rng.uniform(0.75, 1.0) * radius)
        return LatheProfile(z, r, open=True, wall=min(wall, 0.0025), base=stem_top + 0.008)
    if kind == "tumbler":
        height = rng.uniform(0.07, 0.15)
        z = (0.0, height)
        r = (rng.uniform(0.72, 0.97) * radius, radius)
        return LatheProfile(z, r, open=True, wall=wall, base=rng.uniform(0.005, 0.015))
    if kind == "flask":
        height = rng.uniform(0.12, 0.22)
        neck = rng.uniform(0.2, 0.35) * radius
        z = (0.0, 0.01, rng.uniform(0.6, 0.75) * height, height)
        r = (radius * 0.95, radius, neck, neck)
        return LatheProfile(z, r, open=True, wall=wall, base=rng.uniform(0.003, 0.008))
    if kind == "bowl":
        radius = rng.uniform(0.05, 0.09)
        height = rng.uniform(0.04, 0.08)
        z = (0.0, 0.3 * height, height)
        r = (rng.uniform(0.35, 0.5) * radius, rng.uniform(0.75, 0.85) * radius, radius)
        return LatheProfile(z, r, open=True, wall=wall, base=rng.uniform(0.004, 0.01))
    height = rng.uniform(0.08, 0.18)
    z = (0.0, 0.85 * height, 0.9 * height, height)
    r = (radius, radius, 0.82 * radius, 0.82 * radius)
    return LatheProfile(z, r)


@dataclass(frozen=True)
class TabletopObject:
    """One primitive resting on the table, with its material.

    Args:
        shape: one of :data:`SHAPES`.
        size: box ``(half_x, half_y, height)``; cylinder and cone ``(radius, height)``;
            sphere ``(radius,)``; lathe ``(largest radius, height)`` of its ``profile``; metres.
        origin: (3,) centre of the footprint on the table, camera frame.
        axes: (3, 3) columns = the object's local x, y, z axes in the camera frame (z = table up).
        material: one of :data:`MATERIALS`.
        colour: (3,) albedo (diffuse) or tint (transparent, specular), linear RGB in [0, 1].
        shininess: Phong exponent of the highlight.
        distortion: refraction / reflection displacement, as a fraction of the image width.
        missing_fraction: share of the object's pixels whose raw depth is missing (0); the rest
            read the surface behind it (only transparent / specular objects).
        read_through: where such an object has a reading, the fraction of the way from its
            surface to the surface behind it that the sensor reads (1: the table through the
            glass; small: a few millimetres to centimetres behind the surface).
        profile: the :class:`LatheProfile` of a ``lathe``.
    """

    shape: str
    size: tuple[float, ...]
    origin: np.ndarray
    axes: np.ndarray
    material: str
    colour: np.ndarray
    shininess: float
    distortion: float
    missing_fraction: float
    read_through: float = 1.0
    profile: LatheProfile | None = None

    @property
    def footprint_radius(self) -> float:
        """Radius of the smallest disc on the table around the origin that covers the object."""
        return math.hypot(self.size[0], self.size[1]) if self.shape == "box" else self.size[0]

    @property
    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        """Centre (camera frame) and radius of a sphere enclosing the object."""
        if self.shape == "sphere":
            radius = self.size[0]
            return self.origin + self.axes[:, 2] * radius, radius
        half_height = self.size[-1] / 2
        return self.origin + self.axes[:, 2] * half_height, math.hypot(self.footprint_radius, half_height)

    def intersect(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cast rays ``origins + t * directions`` (camera frame; (3, 1) or (3, N) and (3, N)).

        Returns ``t`` (N,) (inf where the ray misses) and unit normals (3, N) in the camera frame.
        """
        o = self.axes.T @ (origins - self.origin[:, None])
        d = self.axes.T @ directions
        if self.shape == "box":
            t, normal = _intersect_box(o, d, *self.size)
        elif self.shape == "cylinder":
            t, normal = _intersect_cylinder(o, d, *self.size)
        elif self.shape == "sphere":
            t, normal = _intersect_sphere(o, d, *self.size)
        elif self.shape == "cone":
            t, normal = _intersect_cone(o, d, *self.size)
        else:
            t, normal = _intersect_lathe(o, d, self.profile)
        return t, (self.axes @ normal).astype(_F32)


# ----------------------------------------------------------------------------- scene
@dataclass(frozen=True)
class SceneOptions:
    """What :func:`sample_scene` draws from (see ``conf/data/synthetic.yaml``)."""

    min_objects: int = 1
    max_objects: int = 6
    transparent_prob: float = 0.5
    specular_prob: float = 0.2
    shapes: tuple[str, ...] = SHAPES
    shape_weights: tuple[float, ...] | None = None
    camera_distance: tuple[float, float] = (0.55, 1.0)
    camera_tilt_deg: tuple[float, float] = (10.0, 40.0)
    depth_noise_mm: tuple[float, float] = (1.0, 2.0)
    hole_blobs: float = 2.0
    lidar_prob: float = 0.0
    gt_from_readings: bool = False

    def __post_init__(self) -> None:
        where = "SyntheticTabletopDataset / conf/data/synthetic.yaml"
        if not 0 <= self.min_objects <= self.max_objects:
            raise UserInputError(
                f"{where}: need 0 <= min_objects <= max_objects, got {self.min_objects} and "
                f"{self.max_objects}"
            )
        if not (0 <= self.transparent_prob <= 1 and 0 <= self.specular_prob <= 1
                and self.transparent_prob + self.specular_prob <= 1):
            raise UserInputError(
                f"{where}: transparent_prob ({self.transparent_prob}) and specular_prob "
                f"({self.specular_prob}) must lie in [0, 1] and sum to at most 1"
            )
        unknown = [s for s in self.shapes if s not in SHAPES]
        if unknown or not self.shapes:
            raise UserInputError(f"{where}: shapes must be a non-empty subset of {SHAPES}, got {self.shapes}")
        weights = self.shape_weights
        if weights is not None and (len(weights) != len(self.shapes) or min(weights) < 0 or sum(weights) <= 0):
            raise UserInputError(
                f"{where}: shape_weights must give one weight >= 0 per entry of shapes {self.shapes} "
                f"(not all 0), got {weights}"
            )
        if not 0 <= self.lidar_prob <= 1:
            raise UserInputError(f"{where}: lidar_prob must lie in [0, 1], got {self.lidar_prob}")
        for key in ("camera_distance", "camera_tilt_deg", "depth_noise_mm"):
            lo, hi = getattr(self, key)
            if not 0 <= lo <= hi:
                raise UserInputError(f"{where}: {key} must be a range [low, high] with 0 <= low <= high")
        if self.hole_blobs < 0:
            raise UserInputError(f"{where}: hole_blobs must be >= 0, got {self.hole_blobs}")


@dataclass(frozen=True)
class TabletopScene:
    """Everything :func:`render_sample` needs; all vectors in the camera frame (x right, y down,
    z forward, metres).

    The table frame has its origin ``table_origin`` where the optical axis meets the table,
    ``table_up`` (towards the camera), ``table_forward`` (along the table, away from the camera)
    and ``table_right``; table coordinates ``(a, b)`` run along right and forward.
    """

    image_size: tuple[int, int]
    intrinsics: np.ndarray
    table_origin: np.ndarray
    table_up: np.ndarray
    table_forward: np.ndarray
    table_right: np.ndarray
    table_extent: tuple[float, float, float, float]
    wall_b: float
    floor_drop: float
    table_texture: str
    table_colours: np.ndarray
    texture_scale: float
    wall_colour: np.ndarray
    floor_colour: np.ndarray
    noise_grids: np.ndarray
    light_direction: np.ndarray
    light_colour: np.ndarray
    room_phase: float
    ambient: float
    table_gloss: float
    objects: tuple[TabletopObject, ...]
    depth_noise_m: float
    gt_from_readings: bool
    sensor: str
    stereo_baseline_m: float
    edge_dropout: float
    hole_blob_count: int
    image_noise: float

    @property
    def camera_height(self) -> float:
        """Distance from the camera centre to the table plane."""
        return float(-self.table_up @ self.table_origin)


def _unit(v: np.ndarray) -> np.ndarray:
    return (v / np.linalg.norm(v)).astype(_F32)


def _cross(a: np.ndarray, b: Sequence[float]) -> np.ndarray:
    """Cross product of two 3-vectors (``np.cross`` costs tens of microseconds per call)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]], _F32)


def _random_colour(rng: np.random.Generator, saturation: tuple[float, float], value: tuple[float, float]):
    rgb = colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(*saturation), rng.uniform(*value))
    return np.array(rgb, _F32)


def _sample_object(rng, options: SceneOptions, origin, axes, material: str, sensor: str) -> TabletopObject:
    weights = None if options.shape_weights is None else np.asarray(options.shape_weights, float)
    shape = options.shapes[rng.choice(len(options.shapes), p=None if weights is None else weights / weights.sum())]
    profile = None
    if shape == "lathe":
        profile = _lathe_profile(rng)
        size = (max(profile.r), profile.height)
    elif shape == "box":
        size = (rng.uniform(0.02, 0.07), rng.uniform(0.02, 0.07), rng.uniform(0.04, 0.15))
    elif shape == "cylinder":
        size = (rng.uniform(0.025, 0.06), rng.uniform(0.05, 0.16))
    elif shape == "sphere":
        size = (rng.uniform(0.03, 0.065),)
    else:
        size = (rng.uniform(0.03, 0.07), rng.uniform(0.06, 0.15))
    # Share of missing readings: a stereo pair (D4xx) loses most of the glass, a lidar (L515)
    # little of it; where either reads, it reads behind the surface by ``read_through``.
    lidar = sensor == "lidar"
    read_through = rng.uniform(0.1, 0.9)
    if material == "diffuse":
        colour = _random_colour(rng, (0.3, 0.9), (0.3, 0.95))
        shininess, distortion, missing = rng.uniform(5, 40), 0.0, 0.0
    elif material == "transparent":
        colour = (1.0 - rng.uniform(0.0, 0.25, 3) * rng.uniform()).astype(_F32)
        shininess, distortion = rng.uniform(400, 2000), rng.uniform(0.03, 0.08)
        missing = rng.uniform(0.0, 0.15) if lidar else rng.uniform(0.1, 0.9)
    else:
        metals = np.array([[0.92, 0.92, 0.95], [1.0, 0.8, 0.45], [0.95, 0.62, 0.48]], _F32)
        colour = metals[rng.integers(3)] * rng.uniform(0.75, 1.0)
        shininess, distortion = rng.uniform(60, 300), rng.uniform(0.04, 0.1)
        missing = rng.uniform(0.1, 0.6) if lidar else rng.uniform(0.4, 1.0)
    return TabletopObject(shape, tuple(float(s) for s in size), origin.astype(_F32), axes.astype(_F32),
                          material, colour.astype(_F32), float(shininess), float(distortion), float(missing),
                          float(read_through), profile)


def _place_objects(rng, options: SceneOptions, image_size, intrinsics, origin, up, forward, right, extent, sensor):
    """Objects on visible table spots, without overlaps; at least one non-diffuse when any."""
    count = int(rng.integers(options.min_objects, options.max_objects + 1))
    diffuse_prob = 1.0 - options.transparent_prob - options.specular_prob
    materials = list(rng.choice(MATERIALS, size=count,
                                p=[diffuse_prob, options.transparent_prob, options.specular_prob]))
    if count and all(m == "diffuse" for m in materials) and diffuse_prob < 1:
        materials[rng.integers(count)] = "transparent" if options.transparent_prob > 0 else "specular"
    fx, fy, cx, cy = intrinsics[0, 0], intrinsics[1, 1], intrinsics[0, 2], intrinsics[1, 2]
    height, width = image_size
    a_lo, a_hi, b_lo, b_hi = extent
    placed: list[tuple[float, float, float]] = []
    objects = []
    for material in materials:
        for _ in range(20):
            u, v = rng.uniform(0.12, 0.88) * width, rng.uniform(0.2, 0.92) * height
            ray = np.array([(u - cx) / fx, (v - cy) / fy, 1.0], _F32)
            depth = float(up @ origin) / min(float(up @ ray), -1e-6)
            point = depth * ray - origin
            a, b = float(right @ point), float(forward @ point)
            yaw = rng.uniform(0, 2 * math.pi)
            x_axis = math.cos(yaw) * right + math.sin(yaw) * forward
            axes = np.stack([x_axis, _cross(up, x_axis), up], axis=1)
            candidate = _sample_object(rng, options, origin + a * right + b * forward, axes, material, sensor)
            r = candidate.footprint_radius
            inside = a_lo + r < a < a_hi - r and b_lo + r < b < b_hi - r
            free = all(math.hypot(a - pa, b - pb) > r + pr + 0.002 for pa, pb, pr in placed)
            if inside and free:
                placed.append((a, b, r))
                objects.append(candidate)
                break
    return tuple(objects)


def sample_scene(rng: np.random.Generator, image_size: tuple[int, int], options: SceneOptions) -> TabletopScene:
    """Draw camera, table, background, light, objects and sensor parameters."""
    height, width = image_size
    fx = width * rng.uniform(0.9, 1.1)
    fy = fx * rng.uniform(0.98, 1.02)
    cx = width / 2 + rng.uniform(-0.02, 0.02) * width
    cy = height / 2 + rng.uniform(-0.02, 0.02) * height
    intrinsics = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1]], _F32)

    tilt = math.radians(rng.uniform(*options.camera_tilt_deg))
    roll = math.radians(rng.uniform(-8, 8))
    roll_matrix = np.array([[math.cos(roll), -math.sin(roll), 0], [math.sin(roll), math.cos(roll), 0], [0, 0, 1]])
    up = _unit(roll_matrix @ [0.0, -math.sin(tilt), -math.cos(tilt)])
    forward = _unit(roll_matrix @ [0.0, -math.cos(tilt), math.sin(tilt)])
    right = _unit(roll_matrix @ [1.0, 0.0, 0.0])
    origin = np.array([0.0, 0.0, rng.uniform(*options.camera_distance)], _F32)
    extent = (-rng.uniform(0.35, 1.0), rng.uniform(0.35, 1.0), -2.0, rng.uniform(0.2, 0.9))

    texture = TABLE_TEXTURES[rng.integers(len(TABLE_TEXTURES))]
    if texture == "wood":
        dark = np.array(colorsys.hsv_to_rgb(rng.uniform(0.04, 0.1), rng.uniform(0.5, 0.85), rng.uniform(0.2, 0.5)))
        table_colours = np.stack([dark, np.clip(dark * rng.uniform(1.4, 2.0), 0, 1)])
    else:
        table_colours = np.stack([_random_colour(rng, (0.0, 0.7), (0.2, 0.9)) for _ in range(2)])

    elevation = math.radians(rng.uniform(35, 75))
    azimuth = rng.uniform(0, 2 * math.pi)
    light = _unit(math.cos(elevation) * (math.cos(azimuth) * right + math.sin(azimuth) * forward)
                  + math.sin(elevation) * up)
    warmth = rng.uniform(-0.08, 0.08)
    light_colour = np.array([1 + warmth, 1.0, 1 - warmth], _F32) * rng.uniform(0.75, 1.0)

    sensor = "lidar" if rng.random() < options.lidar_prob else "stereo"
    objects = _place_objects(rng, options, image_size, intrinsics, origin, up, forward, right, extent, sensor)
    return TabletopScene(
        image_size=(int(height), int(width)),
        intrinsics=intrinsics,
        table_origin=origin,
        table_up=up,
        table_forward=forward,
        table_right=right,
        table_extent=tuple(float(e) for e in extent),
        wall_b=float(extent[3] + rng.uniform(0.02, 1.8)),
        floor_drop=float(rng.uniform(0.45, 0.8)),
        table_texture=texture,
        table_colours=table_colours.astype(_F32),
        texture_scale=float(rng.uniform(0.03, 0.12)),
        wall_colour=_random_colour(rng, (0.0, 0.3), (0.6, 0.95)),
        floor_colour=_random_colour(rng, (0.1, 0.5), (0.15, 0.5)),
        noise_grids=rng.random((3, _NOISE_GRID, _NOISE_GRID), dtype=_F32),
        light_direction=light,
        light_colour=light_colour,
        room_phase=float(azimuth),
        ambient=float(rng.uniform(0.15, 0.4)),
        table_gloss=float(rng.uniform(0.0, 0.25)),
        objects=objects,
        depth_noise_m=float(rng.uniform(*options.depth_noise_mm) * 1e-3),
        gt_from_readings=options.gt_from_readings,
        sensor=sensor,
        stereo_baseline_m=float(rng.uniform(0.035, 0.055)),
        edge_dropout=float(rng.uniform(0.0, 0.15 if sensor == "lidar" else 0.35)),
        hole_blob_count=int(rng.poisson(options.hole_blobs)),
        image_noise=float(rng.uniform(0.004, 0.02)),
    )


# ----------------------------------------------------------------------------- rendering
@lru_cache(maxsize=8)
def _pixel_grid(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    v, u = np.mgrid[0:height, 0:width].astype(_F32)
    u.setflags(write=False)
    v.setflags(write=False)
    return u, v


def _camera_rays(intrinsics: np.ndarray, height: int, width: int) -> np.ndarray:
    """(3, H, W) ray directions with unit z, so the ray parameter of a hit is its depth."""
    u, v = _pixel_grid(height, width)
    fx, fy, cx, cy = intrinsics[0, 0], intrinsics[1, 1], intrinsics[0, 2], intrinsics[1, 2]
    return np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)])


def _noise(grid: np.ndarray, x: np.ndarray, y: np.ndarray, smooth: bool = True) -> np.ndarray:
    """Value noise in [0, 1] sampled at grid-cell coordinates ``(x, y)`` (finite), tiling.

    ``smooth`` interpolates bicubically; otherwise bilinearly (cheaper, for fine detail).
    """
    period = _F32(_NOISE_GRID)
    x = x - np.floor(x / period) * period
    y = y - np.floor(y / period) * period
    interpolation = cv2.INTER_CUBIC if smooth else cv2.INTER_LINEAR
    return cv2.remap(grid, x, y, interpolation, borderMode=cv2.BORDER_WRAP)


def _mix(c0: np.ndarray, c1: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """(3,) colours blended by an (H, W) weight -> (3, H, W)."""
    return c0[:, None, None] + (c1 - c0)[:, None, None] * weight[None]


def _table_albedo(scene: TabletopScene, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    s = scene.texture_scale
    c0, c1 = scene.table_colours
    grids = scene.noise_grids
    coarse = _noise(grids[0], a / s, b / s)
    fine = _noise(grids[1], a / (0.15 * s), b / (0.15 * s), smooth=False)
    if scene.table_texture == "wood":
        # Planks along a: growth rings across b bent by noise stretched along a, fine grain,
        # dark seams between planks.
        bend = _noise(grids[2], a / (6 * s), b / (1.5 * s))
        rings = 0.5 + 0.5 * np.sin(2 * math.pi * (b / (0.35 * s) + 1.2 * bend))
        plank = b / (2.5 * s)
        seam = np.clip(np.abs(plank - np.round(plank)) * 40, 0, 1)
        return _mix(c0, c1, (0.55 * rings ** 2 + 0.45 * fine) * (0.4 + 0.6 * seam))
    if scene.table_texture == "checker":
        parity = (np.floor(a / (2 * s)) + np.floor(b / (2 * s))) % 2
        return _mix(c0, c1, parity) * (0.92 + 0.16 * fine)[None]
    if scene.table_texture == "noise":
        return _mix(c0, c1, np.clip(1.6 * (0.7 * coarse + 0.3 * fine) - 0.3, 0, 1))
    return c0[:, None, None] * (0.94 + 0.12 * (0.5 * coarse + 0.5 * fine))[None]


def _cast_background(scene: TabletopScene, rays: np.ndarray):
    """Nearest of table rectangle, wall and floor: depth (H, W), surface id, table coords a, b."""
    up, fwd, right, origin = scene.table_up, scene.table_forward, scene.table_right, scene.table_origin
    up_dot = np.tensordot(up, rays, 1)
    fwd_dot = np.tensordot(fwd, rays, 1)
    right_dot = np.tensordot(right, rays, 1)
    up_o, fwd_o, right_o = float(up @ origin), float(fwd @ origin), float(right @ origin)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_table = np.where(up_dot < 0, up_o / up_dot, np.inf)
        t_floor = np.where(up_dot < 0, (up_o - scene.floor_drop) / up_dot, np.inf)
        t_wall = np.where(fwd_dot > 0, (fwd_o + scene.wall_b) / fwd_dot, np.inf)
    a_lo, a_hi, b_lo, b_hi = scene.table_extent
    a_table, b_table = t_table * right_dot - right_o, t_table * fwd_dot - fwd_o
    on_table = (a_table > a_lo) & (a_table < a_hi) & (b_table > b_lo) & (b_table < b_hi)
    t_table = np.where(on_table, t_table, np.inf)
    t_wall = np.where(t_wall * up_dot - up_o > -scene.floor_drop, t_wall, np.inf)
    t_floor = np.where(t_floor * fwd_dot - fwd_o < scene.wall_b, t_floor, np.inf)
    depth = np.minimum(np.minimum(t_table, t_wall), t_floor)
    surface = np.full(depth.shape, EMPTY, np.int32)
    surface[t_floor == depth] = FLOOR
    surface[t_wall == depth] = WALL
    surface[t_table == depth] = TABLE
    surface[~np.isfinite(depth)] = EMPTY
    finite = np.where(np.isfinite(depth), depth, 0)
    a = finite * right_dot - right_o
    b = np.where(surface == WALL, finite * up_dot - up_o, finite * fwd_dot - fwd_o)
    return depth.astype(_F32), surface, a.astype(_F32), b.astype(_F32)


def _screen_box(centre: np.ndarray, radius: float, intrinsics: np.ndarray, height: int, width: int):
    """Pixel rectangle ``(v0, v1, u0, u1)`` that contains the projection of a sphere."""
    x, y, z = (float(c) for c in centre)
    if z - radius <= 1e-3:
        return 0, height, 0, width
    fx, fy, cx, cy = intrinsics[0, 0], intrinsics[1, 1], intrinsics[0, 2], intrinsics[1, 2]
    depths = (z - radius, z + radius)
    us = [fx * (x + s * radius) / zz + cx for s in (-1, 1) for zz in depths]
    vs = [fy * (y + s * radius) / zz + cy for s in (-1, 1) for zz in depths]
    u0, u1 = max(0, math.floor(min(us)) - 1), min(width, math.ceil(max(us)) + 2)
    v0, v1 = max(0, math.floor(min(vs)) - 1), min(height, math.ceil(max(vs)) + 2)
    return v0, max(v0, v1), u0, max(u0, u1)


def _composite(obj: TabletopObject, object_id: int, rays, depth, ids, normals, intrinsics) -> None:
    """Ray-cast one object inside its screen box and keep it where it is nearer (in place)."""
    height, width = depth.shape
    v0, v1, u0, u1 = _screen_box(*obj.bounding_sphere, intrinsics, height, width)
    if v1 <= v0 or u1 <= u0:
        return
    sub = rays[:, v0:v1, u0:u1].reshape(3, -1)
    t, normal = obj.intersect(np.zeros((3, 1), _F32), sub)
    t = t.reshape(v1 - v0, u1 - u0)
    nearer = t < depth[v0:v1, u0:u1]
    depth[v0:v1, u0:u1][nearer] = t[nearer]
    ids[v0:v1, u0:u1][nearer] = object_id
    normals[:, v0:v1, u0:u1][:, nearer] = normal.reshape(3, v1 - v0, u1 - u0)[:, nearer]


def _shadow_factor(scene: TabletopScene, rays: np.ndarray, depth: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(H, W) light visibility of the surface points ``depth * rays``: 1 lit, lower behind objects.

    Each object is first tested against the light-direction cylinder around its bounding sphere,
    then the candidate shadow rays are cast exactly. Glass blocks a fraction of the light only.
    """
    light = scene.light_direction
    e1 = _unit(_cross(light, (0.0, 0.0, 1.0) if abs(light[2]) < 0.9 else (1.0, 0.0, 0.0)))
    e2 = _cross(light, e1)
    p1, p2 = depth * np.tensordot(e1, rays, 1), depth * np.tensordot(e2, rays, 1)
    along = depth * np.tensordot(light, rays, 1)
    visibility = np.ones(depth.shape, _F32)
    for obj in scene.objects:
        centre, radius = obj.bounding_sphere
        candidates = valid & ((p1 - e1 @ centre) ** 2 + (p2 - e2 @ centre) ** 2 < radius ** 2) \
            & (along < light @ centre + radius)
        if not candidates.any():
            continue
        origins = rays[:, candidates] * depth[candidates] + _SHADOW_OFFSET_M * light[:, None]
        t, _ = obj.intersect(origins, np.broadcast_to(light[:, None], origins.shape))
        opacity = {"diffuse": 1.0, "specular": 1.0, "transparent": 0.3}[obj.material]
        visibility[candidates] *= np.where(np.isfinite(t), 1.0 - opacity, 1.0).astype(_F32)
    return cv2.GaussianBlur(visibility, (3, 3), 0.8)


def _environment(scene: TabletopScene, reflected: np.ndarray) -> np.ndarray:
    """(3, M) radiance of the room seen along reflected directions (3, M).

    A ceiling with bright light panels above, dim walls around the horizon, the table below:
    the bands and panels that make curved mirrors and glass rims look like what they are.
    """
    elevation = scene.table_up @ reflected
    azimuth = np.arctan2(scene.table_forward @ reflected, scene.table_right @ reflected)
    panels = 0.55 + 0.45 * (np.sin(2 * azimuth + scene.room_phase) > 0.2)
    ceiling = np.clip((elevation - 0.15) / 0.25, 0, 1)
    below = np.clip(-elevation / 0.25, 0, 1)
    walls = 1 - ceiling - below
    sky = np.array([0.97, 0.97, 1.0], _F32)[:, None]
    table_mean = scene.table_colours.mean(axis=0)[:, None]
    return sky * (ceiling * panels) + 0.35 * scene.wall_colour[:, None] * walls + 0.8 * table_mean * below


def _highlight(scene: TabletopScene, reflected: np.ndarray, shininess: np.ndarray) -> np.ndarray:
    """(3, M) Phong highlight of the light along reflected directions."""
    cos = np.clip(scene.light_direction @ reflected, 0, 1)
    return scene.light_colour[:, None] * (cos ** shininess)[None]


def _remap(plane: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return cv2.remap(plane, u.astype(_F32), v.astype(_F32), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def _object_table(objects: Sequence[TabletopObject]):
    """Per-id lookup arrays (background ids first) of material parameters."""
    pad = FIRST_OBJECT_ID
    colour = np.ones((3, pad + len(objects)), _F32)
    shininess = np.ones(pad + len(objects), _F32)
    distortion = np.zeros(pad + len(objects), _F32)
    missing = np.zeros(pad + len(objects), _F32)
    read_through = np.ones(pad + len(objects), _F32)
    material = np.zeros(pad + len(objects), np.int32)
    for k, obj in enumerate(objects):
        colour[:, pad + k] = obj.colour
        shininess[pad + k] = obj.shininess
        distortion[pad + k] = obj.distortion
        missing[pad + k] = obj.missing_fraction
        read_through[pad + k] = obj.read_through
        material[pad + k] = MATERIALS.index(obj.material)
    return colour, shininess, distortion, missing, material, read_through


def _shade(scene: TabletopScene, rays, geometry, rng: np.random.Generator) -> np.ndarray:
    """(3, H, W) colour image in [0, 1]."""
    height, width = scene.image_size
    depth_opaque, ids_opaque, normals_opaque, depth_front, ids_front, normals_front, a, b = geometry

    albedo = _table_albedo(scene, a, b)
    gloss = np.full((height, width), scene.table_gloss, _F32)
    shininess = np.full((height, width), 30.0, _F32)
    if (ids_opaque != TABLE).any():
        wall_noise = _noise(scene.noise_grids[2], a / 0.2, b / 0.2, smooth=False)
        wall, floor = ids_opaque == WALL, ids_opaque == FLOOR
        albedo[:, wall] = _mix(scene.wall_colour * 0.95, scene.wall_colour * 1.05, wall_noise)[:, wall]
        albedo[:, floor] = _mix(scene.floor_colour * 0.7, scene.floor_colour, wall_noise)[:, floor]
        albedo[:, ids_opaque == EMPTY] = 0
        gloss[wall | floor] = 0
    for k, obj in enumerate(scene.objects):
        if obj.material == "diffuse":
            on_object = ids_opaque == FIRST_OBJECT_ID + k
            albedo[:, on_object] = obj.colour[:, None]
            gloss[on_object] = 0.25
            shininess[on_object] = obj.shininess

    valid = np.isfinite(depth_opaque)
    visibility = _shadow_factor(scene, rays, np.where(valid, depth_opaque, 0), valid)
    light = scene.light_direction
    cos_light = np.tensordot(light, normals_opaque, 1)
    view = rays * (-1 / np.sqrt(rays[0] * rays[0] + rays[1] * rays[1] + 1))[None]
    # Blinn-Phong: n.h with h = (l + v) / |l + v|, |l + v| = sqrt(2 + 2 l.v).
    cos_half = (cos_light + (normals_opaque * view).sum(axis=0)) / np.sqrt(2 + 2 * np.tensordot(light, view, 1))
    spec = gloss * np.exp(shininess * np.log(np.clip(cos_half, _F32(1e-6), 1))) * visibility
    shading = scene.ambient + (1 - scene.ambient) * np.clip(cos_light, 0, 1) * visibility
    image = albedo
    image *= shading[None]
    image += spec[None]
    image *= scene.light_colour[:, None, None]

    front = depth_front < depth_opaque
    if front.any():
        _shade_see_through(scene, image, front, ids_front, normals_front, view)
    return _camera_response(image, scene.image_noise, rng)


def _camera_response(image: np.ndarray, image_noise: float, rng: np.random.Generator) -> np.ndarray:
    """What a colour camera makes of linear radiance (3, H, W): lens blur, exposure and white
    balance, sensor noise, a gamma curve (sRGB-like, the real frames' brightness) and, for half
    of the frames, JPEG compression."""
    sigma = rng.uniform(0.4, 1.2)
    for channel in image:
        cv2.GaussianBlur(channel, (5, 5), sigma, dst=channel)
    image *= (rng.uniform(0.55, 1.15) * rng.uniform(0.92, 1.08, (3, 1, 1))).astype(_F32)
    noise = rng.random(image.shape, _F32)
    noise -= _F32(0.5)
    noise *= _F32(image_noise * math.sqrt(12))
    image += noise
    np.clip(image, 0, 1, out=image)
    image **= _F32(1 / rng.uniform(1.6, 2.4))
    if rng.random() < 0.5:
        bgr = (image[::-1].transpose(1, 2, 0) * 255).round().astype(np.uint8)
        encoded = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(40, 96))])[1]
        image = cv2.imdecode(encoded, cv2.IMREAD_COLOR)[..., ::-1].transpose(2, 0, 1).astype(_F32) / _F32(255)
    return np.ascontiguousarray(image)


def _shade_see_through(scene: TabletopScene, image, front, ids_front, normals_front, view) -> None:
    """Transparent pixels refract and tint the scene behind them, with Fresnel rims and
    highlights; specular pixels mirror their surroundings. Writes into ``image`` (3, H, W)."""
    colour_of, shininess_of, distortion_of, _, material_of, _ = _object_table(scene.objects)
    rows, cols = np.flatnonzero(front.any(axis=1)), np.flatnonzero(front.any(axis=0))
    box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
    inside = front[box]
    ids = ids_front[box][inside]
    normal = normals_front[(slice(None), *box)][:, inside]
    to_camera = view[(slice(None), *box)][:, inside]
    cos_view = np.clip((normal * to_camera).sum(axis=0), 0, 1)
    reflected = 2 * cos_view * normal - to_camera
    transparent = material_of[ids] == MATERIALS.index("transparent")

    # Glass bends the view towards the centre (a thick lens); a mirror shows what lies outside.
    shift = distortion_of[ids] * _F32(scene.image_size[1]) * np.where(transparent, _F32(-1), _F32(1))
    u, v = _pixel_grid(*scene.image_size)
    map_u, map_v = u[box].copy(), v[box].copy()
    map_u[inside] += shift * normal[0]
    map_v[inside] += shift * normal[1]
    behind = np.stack([_remap(channel, map_u, map_v)[inside] for channel in image])

    environment = _environment(scene, reflected)
    highlight = _highlight(scene, reflected, shininess_of[ids])
    tint = colour_of[:, ids]
    grazing = 1 - cos_view
    fresnel = 0.05 + 0.95 * grazing ** 5
    rim_dark = 1 - 0.6 * np.clip(grazing / 0.7, 0, 1) ** 3
    crease = _creases(ids_front[box], normals_front[(slice(None), *box)])[inside]
    glass = ((1 - fresnel) * tint * behind * rim_dark + fresnel * environment) * (1 - 0.4 * crease) + 1.2 * highlight
    metal = tint * (0.35 * behind + 0.65 * environment) + 1.5 * highlight
    image[(slice(None), *box)][:, inside] = np.where(transparent[None], glass, metal)


def _creases(ids: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(h, w) bool: pixels next to an outline (id change) or a crease (normal jump); glass
    edges refract light away and read darker."""
    edge = np.zeros(ids.shape, bool)
    for axis in (0, 1):
        jump = (np.diff(ids, axis=axis) != 0) | (np.abs(np.diff(normals, axis=axis + 1)).sum(axis=0) > 0.3)
        lead = (slice(None, -1), slice(None)) if axis == 0 else (slice(None), slice(None, -1))
        trail = (slice(1, None), slice(None)) if axis == 0 else (slice(None), slice(1, None))
        edge[lead] |= jump
        edge[trail] |= jump
    return edge


def _sensor_depth(scene: TabletopScene, geometry, depth_min: float, depth_max: float,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ground truth, raw reading and object mask, each (H, W)."""
    height, width = scene.image_size
    depth_opaque, _, _, depth_front, ids_front, _, _, _ = geometry
    _, _, _, missing_of, _, read_through_of = _object_table(scene.objects)

    def in_range(d):
        return np.where(np.isfinite(d) & (d >= depth_min) & (d <= depth_max), d, 0).astype(_F32)

    gt = in_range(depth_front)
    mask = depth_front < depth_opaque

    # What the sensor reads through glass and mirrors: a point between the surface and the one
    # behind it, at the object's read-through fraction, varied smoothly across the object
    # (nothing where nothing lies behind).
    through = cv2.resize(rng.random((max(2, height // 16), max(2, width // 16)), dtype=_F32),
                         (width, height), interpolation=cv2.INTER_CUBIC)
    fraction = np.clip(read_through_of[ids_front] * (0.6 + 0.8 * through), 0, 1)
    behind = np.where(np.isfinite(depth_opaque), depth_opaque, np.inf)
    sensed = np.where(mask, depth_front + fraction * (behind - depth_front), depth_front)
    sensed = np.where(np.isfinite(sensed), sensed, 0).astype(_F32)
    noisy = sensed + scene.depth_noise_m * sensed ** 2 * rng.standard_normal(sensed.shape, _F32)
    raw = np.round(noisy / _DEPTH_QUANTUM_M) * _DEPTH_QUANTUM_M
    holes = np.zeros((height, width), bool)

    # Missing patches on transparent / specular objects (smooth field against the object's share).
    patch_field = cv2.resize(rng.random((max(2, height // 12), max(2, width // 12)), dtype=_F32),
                             (width, height), interpolation=cv2.INTER_CUBIC)
    holes |= mask & (patch_field < missing_of[ids_front])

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
    holes |= edges & (rng.random((height, width), dtype=_F32) < scene.edge_dropout)

    # A few blobs and far-range speckle.
    blobs = np.zeros((height, width), np.uint8)
    for _ in range(scene.hole_blob_count):
        centre = (int(rng.integers(width)), int(rng.integers(height)))
        axes = (max(1, int(rng.uniform(0.005, 0.03) * width)), max(1, int(rng.uniform(0.005, 0.03) * width)))
        cv2.ellipse(blobs, centre, axes, rng.uniform(0, 180), 0, 360, 1, -1)
    speckle = cv2.resize(rng.random((max(2, height // 4), max(2, width // 4)), dtype=_F32),
                         (width, height), interpolation=cv2.INTER_LINEAR)
    holes |= blobs.astype(bool) | (speckle < 0.35 * np.clip((sensed - 1.0) / 0.6, 0, 1))

    raw = in_range(np.where(holes, 0, raw))
    if scene.gt_from_readings:  # as ClearPose's depth_true: the objects rendered over the reading
        gt = np.where(~mask & (raw > 0), raw, gt)
    return gt, raw, mask


def _cast_scene(scene: TabletopScene, rays: np.ndarray):
    """Depth, surface ids and normals of the opaque scene (background + diffuse objects) and of
    the full scene (front-most surface, transparent and specular objects included)."""
    depth, ids, a, b = _cast_background(scene, rays)
    up, fwd = scene.table_up, scene.table_forward
    palette = np.stack([up, -fwd, up, up], axis=1)
    normals = np.ascontiguousarray(palette[:, ids])
    for k, obj in enumerate(scene.objects):
        if obj.material == "diffuse":
            _composite(obj, FIRST_OBJECT_ID + k, rays, depth, ids, normals, scene.intrinsics)
    depth_front, ids_front, normals_front = depth.copy(), ids.copy(), normals.copy()
    for k, obj in enumerate(scene.objects):
        if obj.material != "diffuse":
            _composite(obj, FIRST_OBJECT_ID + k, rays, depth_front, ids_front, normals_front, scene.intrinsics)
    return depth, ids, normals, depth_front, ids_front, normals_front, a, b


def render_sample(scene: TabletopScene, rng: np.random.Generator, depth_min: float, depth_max: float):
    """Render one scene: rgb (3, H, W), ground truth (H, W), raw depth (H, W), mask (H, W)."""
    height, width = scene.image_size
    rays = _camera_rays(scene.intrinsics, height, width)
    geometry = _cast_scene(scene, rays)
    rgb = _shade(scene, rays, geometry, rng)
    gt, raw, mask = _sensor_depth(scene, geometry, depth_min, depth_max, rng)
    return rgb, gt, raw, mask


# ----------------------------------------------------------------------------- dataset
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
        **scene_options,
    ) -> None:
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
        for key in ("shapes", "shape_weights", "camera_distance", "camera_tilt_deg", "depth_noise_mm"):
            if scene_options.get(key) is not None:
                scene_options[key] = tuple(scene_options[key])
        self.options = SceneOptions(**scene_options)
        self.num_samples = int(num_samples)
        self.image_size = (height, width)
        self.split = split
        self.seed = int(seed)
        self.depth_min = float(depth_min)
        self.depth_max = float(depth_max)

    def __len__(self) -> int:
        return self.num_samples

    def _rng(self, index: int) -> np.random.Generator:
        if not 0 <= index < self.num_samples:
            raise IndexError(f"SyntheticTabletopDataset[{self.split}]: index {index} out of range {self.num_samples}")
        return np.random.default_rng([self.seed, SPLIT_IDS[self.split], index])

    def scene(self, index: int) -> TabletopScene:
        """The scene behind sample ``index`` (camera, table, objects), as ``__getitem__`` draws it."""
        return sample_scene(self._rng(index), self.image_size, self.options)

    def __getitem__(self, index: int) -> dict:
        rng = self._rng(index)
        scene = sample_scene(rng, self.image_size, self.options)
        rgb, gt, raw, mask = render_sample(scene, rng, self.depth_min, self.depth_max)
        mask_t = torch.from_numpy(mask)[None]
        gt_t = torch.from_numpy(gt)[None]
        return {
            "rgb": torch.from_numpy(rgb),
            "depth": torch.from_numpy(raw)[None],
            "depth_gt": gt_t,
            "mask": mask_t,
            "loss_mask": mask_t & (gt_t > 0),
            "intrinsics": torch.from_numpy(scene.intrinsics.copy()),
            "name": f"synthetic-{self.split}-{index:06d}",
        }


class SyntheticDataModule(DepthDataModule):
    """Train / val / test splits of :class:`SyntheticTabletopDataset` (``data=synthetic``).

    Args:
        num_train, num_val, num_test: samples per split.
        seed: base seed; the split is part of every sample's seed, so splits are disjoint.
        image_size, depth_min, depth_max, batch_size, num_workers, pin_memory: see
            :class:`~htmnet.data.datamodule.DepthDataModule`.
        aspect: how inference brings a camera frame of another aspect ratio to ``image_size``
            (stored in checkpoints; see :func:`htmnet.infer.completer.working_size`): ``keep``, as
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
        **scene_options,
    ) -> None:
        super().__init__(image_size, depth_min, depth_max, batch_size, num_workers, pin_memory)
        if aspect not in ("keep", "stretch"):
            raise UserInputError(f"data.aspect must be keep or stretch (conf/data/synthetic.yaml), got {aspect!r}")
        self.aspect = aspect
        self.num_samples = {"train": int(num_train), "val": int(num_val), "test": int(num_test)}
        for split, count in self.num_samples.items():
            if count < 1:
                raise UserInputError(
                    f"SyntheticDataModule: num_{split} must be >= 1 (conf/data/synthetic.yaml), got {count}"
                )
        self.seed = int(seed)
        self.scene_options = dict(scene_options)
        self.build_dataset("train")  # validates the options now rather than at the first batch

    def build_dataset(self, stage: Stage) -> SyntheticTabletopDataset:
        return SyntheticTabletopDataset(
            self.num_samples[stage],
            image_size=self.image_size,
            split=stage,
            seed=self.seed,
            depth_min=self.depth_min,
            depth_max=self.depth_max,
            **self.scene_options,
        )
