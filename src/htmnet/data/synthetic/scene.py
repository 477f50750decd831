"""What a synthetic scene holds and how one is drawn: objects, scene options, camera, table, light.

:func:`sample_scene` draws a :class:`TabletopScene` from a numpy ``Generator``: a pinhole camera
looking down at a table of random tilt, roll and distance, a wall and floor beyond it, a
procedural table texture, a directional light, the sensor kind (stereo pair or lidar) and one
to six :class:`TabletopObject` resting on visible, free table spots, each glass, metal or an
opaque distractor. The order of the random draws is part of the dataset's contract: a fixed
``(seed, split, index)`` gives the same scene.
"""
from __future__ import annotations

import colorsys
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from htmnet.core.camera import camera_matrix
from htmnet.core.errors import ArgumentError
from htmnet.data.synthetic.geometry import (
    F32,
    LATHE_KINDS,
    LatheProfile,
    cross,
    intersect_shape,
    lathe_profile,
    unit,
)

SHAPES = ("box", "cylinder", "sphere", "cone", "lathe")
MATERIALS = ("diffuse", "transparent", "specular")
TABLE_TEXTURES = ("wood", "checker", "noise", "solid")

TABLE, WALL, FLOOR, EMPTY = 0, 1, 2, 3
FIRST_OBJECT_ID = 4
"""Surface ids of the id maps: background planes first, object ``k`` is ``FIRST_OBJECT_ID + k``."""

NOISE_GRID = 64


class Glare(NamedTuple):
    """A bright patch of light on the surfaces behind the objects: a lamp's pool of light on the
    table, an under-cabinet strip washing a wall, a window's sheen. A strip with a Gaussian
    cross-section and round ends (:meth:`radiance`); lengths in image widths. It lights the colour
    image; where it outshines a stereo pair's projected pattern, ``washout`` of the readings are lost.

    Attributes:
        u, v: centre, as fractions of the image width and height.
        angle: direction of the strip, radians from the image's x axis.
        half_length: half the length of the strip's core (0: a round spot).
        half_width: the Gaussian's standard deviation across the strip.
        peak: added radiance at the core, relative to a white surface under the scene's light
            (above about 1 the camera saturates there: a white, unread-looking blaze).
        washout: share of a stereo pair's readings lost, in patches, where the added radiance is 3
            or more, falling linearly to none at 1 (:func:`~htmnet.data.synthetic.sensor.sensor_depth`).
    """

    u: float
    v: float
    angle: float
    half_length: float
    half_width: float
    peak: float
    washout: float = 0.0

    def radiance(self, height: int, width: int) -> np.ndarray:
        """(H, W) radiance the glare adds: ``peak * exp(-d^2 / (2 half_width^2))`` with ``d`` the
        distance, in image widths, from the pixel to the strip's core (a segment of half-length
        ``half_length`` through the centre along ``angle``)."""
        v, u = np.mgrid[0:height, 0:width].astype(F32)
        du = (u + F32(0.5)) / F32(width) - F32(self.u)
        dv = (v + F32(0.5)) / F32(width) - F32(self.v * height / width)
        along = du * F32(math.cos(self.angle)) + dv * F32(math.sin(self.angle))
        across = dv * F32(math.cos(self.angle)) - du * F32(math.sin(self.angle))
        beyond = np.maximum(np.abs(along) - F32(self.half_length), F32(0))
        return F32(self.peak) * np.exp((beyond * beyond + across * across) * F32(-0.5 / self.half_width ** 2))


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
        read_through: where a stereo pair (and a lidar, on a specular object) has a reading,
            the fraction of the way from its surface to the surface behind it that it reads (1:
            the table through the glass; small: a few millimetres to centimetres behind).
        profile: the :class:`LatheProfile` of a ``lathe``.
        refractive_index, backscatter, absorption: what a lidar's returns on a transparent
            object depend on (:mod:`htmnet.data.synthetic.multipath`): the refractive index,
            the surface's diffuse back-scatter at the lidar's wavelength (clean glass: well
            under 1%; plastic, dust, frosting: a few to tens of percent) and the material's
            absorption coefficient (1/m).
        haze: share of the light crossing a transparent object that its walls scatter diffusely
            in the visible (clear glass ~0, frosted glass and translucent plastic up to 0.5): it
            lightens and greys the object in the colour image (:mod:`~htmnet.data.synthetic.shading`).
        read_behind_m: when > 0 (a mildly transparent object seen by a stereo pair: thick glass,
            plastic containers), the reading lies this many metres behind the surface instead of
            ``read_through`` of the way (at most on the surface behind), varied across the object.
        rim_light: how far a transparent object's outline, creases and edge-on rims are lightened
            towards the lamp's colour (0-1): thin walls seen edge-on guide the room's light along
            them, so clear labware under a bright ceiling shows light outlines; 0 (the default) darkens
            them instead, as glass against a bright backdrop refracts the light away.
        lying: a lathe lying on its side (a tube, pipette, syringe or funnel): its local z axis
            runs along the table, tilted up by the slope of its resting line
            (:meth:`LatheProfile.resting_line`: 0 for a tube, which rests on its barrel; a funnel
            rests on its rim and its stem's end), ``origin`` is the centre of its bottom disc, raised
            so that the resting line lies on the table; its footprint is centred on the table spot.
        glaze: a diffuse object's clear coat (0: none; up to 1): glazed ceramics, fruit skin,
            lacquered wood and glossy plastic mirror the room off their surface (one face's Fresnel
            reflectance, 4% head-on) with a sharp highlight of shininess ``shininess``, over their
            colour; a depth camera reads them as it reads any opaque surface (they are not in the mask).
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
    refractive_index: float = 1.5
    backscatter: float = 0.0
    absorption: float = 0.0
    haze: float = 0.0
    read_behind_m: float = 0.0
    lying: bool = False
    rim_light: float = 0.0
    glaze: float = 0.0

    @property
    def footprint_radius(self) -> float:
        """Radius of the smallest disc on the table around its table spot that covers the object."""
        if self.lying:
            return math.hypot(self.size[0], self.size[1] / 2)
        return math.hypot(self.size[0], self.size[1]) if self.shape == "box" else self.size[0]

    @property
    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        """Centre (camera frame) and radius of a sphere enclosing the object."""
        if self.shape == "sphere":
            radius = self.size[0]
            return self.origin + self.axes[:, 2] * radius, radius
        half_height = self.size[-1] / 2
        radius = self.size[0] if self.lying else self.footprint_radius
        return self.origin + self.axes[:, 2] * half_height, math.hypot(radius, half_height)

    def intersect(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cast rays ``origins + t * directions`` (camera frame; (3, 1) or (3, N) and (3, N)).

        Returns ``t`` (N,) (inf where the ray misses) and unit normals (3, N) in the camera frame.
        """
        o = self.axes.T @ (origins - self.origin[:, None])
        d = self.axes.T @ directions
        t, normal = intersect_shape(self.shape, self.size, self.profile, o, d)
        return t, (self.axes @ normal).astype(F32)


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
    mild_transparent_prob: float = 0.0
    lidar_backscatter: tuple[float, float] = (0.003, 0.3)
    lathe_kinds: tuple[str, ...] = LATHE_KINDS
    lying_prob: float = 0.0
    side_wall_prob: float = 0.0
    range_limit_prob: float = 0.0
    range_limit_m: tuple[float, float] = (0.8, 2.5)
    oblique_dropout: tuple[float, float] = (0.0, 0.0)
    oblique_dropout_grain: int = 1
    glare_prob: float = 0.0
    glare_washout: tuple[float, float] = (0.0, 0.0)
    glass_distortion: tuple[float, float] = (0.03, 0.08)
    glass_light_rims_prob: float = 0.0
    glazed_prob: float = 0.0
    frosted_prob: float = 0.0
    table_albedo_scale: tuple[float, float] = (1.0, 1.0)

    def __post_init__(self) -> None:
        if not 0 <= self.min_objects <= self.max_objects:
            raise ArgumentError(
                f"SceneOptions: need 0 <= {{min_objects}} <= {{max_objects}}, got {self.min_objects} and "
                f"{self.max_objects}", "min_objects", "max_objects"
            )
        if not (0 <= self.transparent_prob <= 1 and 0 <= self.specular_prob <= 1
                and self.transparent_prob + self.specular_prob <= 1):
            raise ArgumentError(
                f"SceneOptions: {{transparent_prob}} ({self.transparent_prob}) and {{specular_prob}} "
                f"({self.specular_prob}) must lie in [0, 1] and sum to at most 1", "transparent_prob", "specular_prob"
            )
        for key, allowed in (("shapes", SHAPES), ("lathe_kinds", LATHE_KINDS)):
            chosen = getattr(self, key)
            if not chosen or any(value not in allowed for value in chosen):
                raise ArgumentError(f"SceneOptions: {{{key}}} must be a non-empty subset of {allowed}, got {chosen}",
                                    key)
        weights = self.shape_weights
        if weights is not None and (len(weights) != len(self.shapes) or min(weights) < 0 or sum(weights) <= 0):
            raise ArgumentError(
                f"SceneOptions: {{shape_weights}} must give one weight >= 0 per entry of {{shapes}} {self.shapes} "
                f"(not all 0), got {weights}", "shape_weights", "shapes"
            )
        for key in ("lidar_prob", "mild_transparent_prob", "lying_prob", "side_wall_prob", "range_limit_prob",
                    "glare_prob", "glass_light_rims_prob", "glazed_prob", "frosted_prob"):
            if not 0 <= getattr(self, key) <= 1:
                raise ArgumentError(f"SceneOptions: {{{key}}} must lie in [0, 1], got {getattr(self, key)}", key)
        for key in ("camera_distance", "camera_tilt_deg", "depth_noise_mm", "range_limit_m"):
            lo, hi = getattr(self, key)
            if not 0 <= lo <= hi:
                raise ArgumentError(f"SceneOptions: {{{key}}} must be a range [low, high] with 0 <= low <= high", key)
        for key, what in (("oblique_dropout", "on a surface seen edge-on"), ("glare_washout", "under a glare")):
            low, high = getattr(self, key)
            if not 0 <= low <= high <= 1:
                raise ArgumentError(
                    f"SceneOptions: {{{key}}} must be a range [low, high] with 0 <= low <= high <= 1 (the share of a "
                    f"stereo pair's readings lost {what}), got {getattr(self, key)}", key
                )
        low, high = self.glass_distortion
        if not 0 <= low <= high <= 0.2:
            raise ArgumentError(
                f"SceneOptions: {{glass_distortion}} must be a range [low, high] with 0 <= low <= high <= 0.2 (how "
                f"far glass displaces the view behind it, a fraction of the image width), got {self.glass_distortion}",
                "glass_distortion"
            )
        for key, what in (("lidar_backscatter", "the glass's diffuse back-scatter"),
                          ("table_albedo_scale", "a factor on the table's colours")):
            low, high = getattr(self, key)
            if not 0 < low <= high <= 1:
                raise ArgumentError(
                    f"SceneOptions: {{{key}}} must be a range [low, high] with 0 < low <= high <= 1 ({what}, drawn "
                    f"log-uniform), got {getattr(self, key)}", key
                )
        if not (isinstance(self.oblique_dropout_grain, int) and self.oblique_dropout_grain >= 1):
            raise ArgumentError(
                f"SceneOptions: {{oblique_dropout_grain}} must be a whole number of pixels >= 1 (1: pixel by pixel), "
                f"got {self.oblique_dropout_grain}", "oblique_dropout_grain"
            )
        if self.hole_blobs < 0:
            raise ArgumentError(f"SceneOptions: {{hole_blobs}} must be >= 0, got {self.hole_blobs}", "hole_blobs")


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
    infrared_albedo: float = 0.5
    """Diffuse reflectance of the opaque surfaces at the lidar's wavelength (its multipath returns)."""
    lamp_radiance: float = 1.0
    """Radiance of the room's lamps and windows in the environment that glass and metal mirror,
    relative to a white surface under the scene's light (:mod:`~htmnet.data.synthetic.shading`)."""
    side_wall_a: float = math.inf
    """Table coordinate ``a`` of a wall beside the table, in the room's paint (its plane runs along
    ``table_forward`` and ``table_up``, from the floor up, on the right where > 0, the left where
    < 0); ``inf``: none."""
    range_limit_m: float = math.inf
    """The depth camera reads nothing beyond this depth (a driver's threshold filter, or a
    dataset's range: ClearGrasp's real D435 frames read nothing beyond about 1 m)."""
    oblique_dropout: float = 0.0
    """Share of a stereo pair's readings lost on an opaque surface seen edge-on (the projector's
    pattern spreads and the matcher fails: the speckled holes of a plain wall beside the table),
    falling to none at incidence angles below 45 degrees."""
    oblique_dropout_grain: int = 1
    """Size in pixels of the clumps in which :attr:`oblique_dropout` loses readings: 1 pixel by
    pixel; larger, in clumps about that wide, as a block matcher's failures spread over its window."""
    glare: Glare | None = None
    """A bright patch of light on the table, wall or floor (colour only: the readings there are
    as without it); ``None``: none. Real frames have them (a lamp's pool, a lit wall, a window)
    and glass is the only other thing of the built-in scenes that is both light and grey."""

    @property
    def camera_height(self) -> float:
        """Distance from the camera centre to the table plane."""
        return float(-self.table_up @ self.table_origin)


FROSTED_HAZE = (0.4, 0.8)
"""The haze of a frosted transparent object (``SceneOptions.frosted_prob``), uniform: translucent, milky."""


def _random_colour(rng: np.random.Generator, saturation: tuple[float, float], value: tuple[float, float]):
    rgb = colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(*saturation), rng.uniform(*value))
    return np.array(rgb, F32)


def _sample_object(rng, options: SceneOptions, origin, axes, material: str, sensor: str) -> TabletopObject:
    weights = None if options.shape_weights is None else np.asarray(options.shape_weights, float)
    shape = options.shapes[rng.choice(len(options.shapes), p=None if weights is None else weights / weights.sum())]
    profile = None
    lying = False
    if shape == "lathe":
        profile = lathe_profile(rng, options.lathe_kinds)
        size = (max(profile.r), profile.height)
        if profile.bottom and options.lying_prob > 0 and rng.random() < options.lying_prob:
            lying = True  # along the table (axes[:, 0], the object's yawed x), on its resting line
            along, up = axes[:, 0], axes[:, 2]
            rest_z, rest_r, slope = profile.resting_line()
            cos, sin = math.cos(math.atan(slope)), math.sin(math.atan(slope))
            axes = np.stack([cos * up - sin * along, cross(along, up), cos * along + sin * up], axis=1)
            origin = origin + up * (rest_r * cos - rest_z * sin) - along * (size[1] / 2 * cos)
    elif shape == "box":
        size = (rng.uniform(0.02, 0.07), rng.uniform(0.02, 0.07), rng.uniform(0.04, 0.15))
    elif shape == "cylinder":
        size = (rng.uniform(0.025, 0.06), rng.uniform(0.05, 0.16))
    elif shape == "sphere":
        size = (rng.uniform(0.03, 0.065),)
    else:
        size = (rng.uniform(0.03, 0.07), rng.uniform(0.06, 0.15))
    # Share of missing readings: a stereo pair (D4xx) loses most of the glass, a lidar (L515)
    # little of it; where a stereo pair reads, it reads behind the surface by ``read_through``,
    # a lidar by the mix of its returns (``optics``, :mod:`htmnet.data.synthetic.multipath`).
    lidar = sensor == "lidar"
    read_through = rng.uniform(0.1, 0.9)
    read_behind = 0.0
    optics = (1.5, 0.0, 0.0)  # refractive index, back-scatter, absorption: transparent objects only
    haze = rim_light = glaze = 0.0
    if material == "diffuse":
        colour = _random_colour(rng, (0.3, 0.9), (0.3, 0.95))
        shininess, distortion, missing = rng.uniform(5, 40), 0.0, 0.0
        if options.glazed_prob > 0 and rng.random() < options.glazed_prob:
            glaze, shininess = rng.uniform(0.5, 1.0), rng.uniform(200, 2000)
    elif material == "transparent":
        colour = (1.0 - rng.uniform(0.0, 0.25, 3) * rng.uniform()).astype(F32)
        # thin-walled labware barely displaces the view behind it; a thick lens-like body does
        shininess, distortion = rng.uniform(400, 2000), rng.uniform(*options.glass_distortion)
        missing = rng.uniform(0.0, 0.15) if lidar else rng.uniform(0.1, 0.9)
        if not lidar and options.mild_transparent_prob > 0 and rng.random() < options.mild_transparent_prob:
            # mildly transparent (plastic, thick glass): a D435 reads 41-88% of it, 0.5-3 cm behind
            missing, read_behind = rng.uniform(0.12, 0.6), rng.uniform(0.005, 0.03)
        if lidar:  # glass 1.45-1.55, acrylic 1.49, PET / polycarbonate 1.57-1.59; back-scatter
            # log-uniform from polished glass to frosted or dusty plastic; clear to tinted glass
            low, high = options.lidar_backscatter
            optics = (rng.uniform(1.45, 1.6), np.exp(rng.uniform(np.log(low), np.log(high))), rng.uniform(0.5, 20))
        haze = rng.uniform(0.0, 0.6) * rng.uniform()  # mostly clear; frosted and plastic in the tail
        if options.frosted_prob > 0 and rng.random() < options.frosted_prob:
            haze = rng.uniform(*FROSTED_HAZE)  # frosted glass, translucent plastic labware (a funnel, a beaker)
        if options.glass_light_rims_prob > 0 and rng.random() < options.glass_light_rims_prob:
            rim_light = rng.uniform(0.3, 0.8)
    else:
        metals = np.array([[0.92, 0.92, 0.95], [1.0, 0.8, 0.45], [0.95, 0.62, 0.48]], F32)
        colour = metals[rng.integers(3)] * rng.uniform(0.75, 1.0)
        shininess, distortion = rng.uniform(60, 300), rng.uniform(0.04, 0.1)
        missing = rng.uniform(0.1, 0.6) if lidar else rng.uniform(0.4, 1.0)
    return TabletopObject(shape, tuple(float(s) for s in size), origin.astype(F32), axes.astype(F32),
                          material, colour.astype(F32), float(shininess), float(distortion), float(missing),
                          float(read_through), profile, *(float(value) for value in optics), float(haze),
                          read_behind_m=float(read_behind), lying=lying, rim_light=float(rim_light),
                          glaze=float(glaze))


def _place_objects(rng, options: SceneOptions, image_size, intrinsics, origin, up, forward, right, extent, sensor):
    """Objects on visible table spots, without overlaps; at least one non-diffuse when any."""
    count = int(rng.integers(options.min_objects, options.max_objects + 1))
    diffuse_prob = max(0.0, 1.0 - options.transparent_prob - options.specular_prob)  # 1 - 0.8 - 0.2 < 0 in floats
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
            ray = np.array([(u - cx) / fx, (v - cy) / fy, 1.0], F32)
            depth = float(up @ origin) / min(float(up @ ray), -1e-6)
            point = depth * ray - origin
            a, b = float(right @ point), float(forward @ point)
            yaw = rng.uniform(0, 2 * math.pi)
            x_axis = math.cos(yaw) * right + math.sin(yaw) * forward
            axes = np.stack([x_axis, cross(up, x_axis), up], axis=1)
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
    intrinsics = camera_matrix(fx, fy, cx, cy).astype(F32)

    tilt = math.radians(rng.uniform(*options.camera_tilt_deg))
    roll = math.radians(rng.uniform(-8, 8))
    roll_matrix = np.array([[math.cos(roll), -math.sin(roll), 0], [math.sin(roll), math.cos(roll), 0], [0, 0, 1]])
    up = unit(roll_matrix @ [0.0, -math.sin(tilt), -math.cos(tilt)])
    forward = unit(roll_matrix @ [0.0, -math.cos(tilt), math.sin(tilt)])
    right = unit(roll_matrix @ [1.0, 0.0, 0.0])
    origin = np.array([0.0, 0.0, rng.uniform(*options.camera_distance)], F32)
    extent = (-rng.uniform(0.35, 1.0), rng.uniform(0.35, 1.0), -2.0, rng.uniform(0.2, 0.9))
    side_wall_a = _side_wall(rng, options.side_wall_prob, float(origin[2]))
    if math.isfinite(side_wall_a):  # the table stands against the wall, or short of it
        extent = (max(extent[0], side_wall_a), extent[1], *extent[2:]) if side_wall_a < 0 else \
            (extent[0], min(extent[1], side_wall_a), *extent[2:])

    texture = TABLE_TEXTURES[rng.integers(len(TABLE_TEXTURES))]
    if texture == "wood":
        dark = np.array(colorsys.hsv_to_rgb(rng.uniform(0.04, 0.1), rng.uniform(0.5, 0.85), rng.uniform(0.2, 0.5)))
        table_colours = np.stack([dark, np.clip(dark * rng.uniform(1.4, 2.0), 0, 1)])
    else:
        table_colours = np.stack([_random_colour(rng, (0.0, 0.7), (0.2, 0.9)) for _ in range(2)])

    elevation = math.radians(rng.uniform(35, 75))
    azimuth = rng.uniform(0, 2 * math.pi)
    light = unit(math.cos(elevation) * (math.cos(azimuth) * right + math.sin(azimuth) * forward)
                  + math.sin(elevation) * up)
    warmth = rng.uniform(-0.08, 0.08)
    light_colour = np.array([1 + warmth, 1.0, 1 - warmth], F32) * rng.uniform(0.75, 1.0)

    sensor = "lidar" if rng.random() < options.lidar_prob else "stereo"
    objects = _place_objects(rng, options, image_size, intrinsics, origin, up, forward, right, extent, sensor)
    scene = TabletopScene(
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
        table_colours=table_colours.astype(F32),
        texture_scale=float(rng.uniform(0.03, 0.12)),
        wall_colour=_random_colour(rng, (0.0, 0.3), (0.6, 0.95)),
        floor_colour=_random_colour(rng, (0.1, 0.5), (0.15, 0.5)),
        noise_grids=rng.random((3, NOISE_GRID, NOISE_GRID), dtype=F32),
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
        # paper, wood, cloth and paint at ~860 nm: from dark cloth to white paint
        infrared_albedo=float(rng.uniform(0.15, 0.9)) if sensor == "lidar" else 0.5,
        # lamps and windows are brighter than anything they light: 4% of them off glass shows
        lamp_radiance=float(np.exp(rng.uniform(np.log(2.0), np.log(12.0)))),
        side_wall_a=side_wall_a,
        # drawn last, and only when asked for, so scenes without them are drawn as before
        range_limit_m=(float(rng.uniform(*options.range_limit_m))
                       if options.range_limit_prob > 0 and rng.random() < options.range_limit_prob else math.inf),
        oblique_dropout=(float(rng.uniform(*options.oblique_dropout))
                         if sensor == "stereo" and options.oblique_dropout[1] > 0 else 0.0),
        glare=_glare(rng, options.glare_prob, options.glare_washout),
        oblique_dropout_grain=options.oblique_dropout_grain,
    )
    return _scale_table_albedo(rng, scene, options.table_albedo_scale)


def _scale_table_albedo(rng: np.random.Generator, scene: TabletopScene, scale: tuple[float, float]) -> TabletopScene:
    """``scene`` with its table's colours times a factor drawn log-uniform from ``scale`` (drawn
    last, and no draw at the default [1, 1], so scenes without it are drawn as before). Real
    tables are often much darker than the room around them (dark wood, black plastic, dark cloth
    under white walls and ceiling lamps): on them clear glass, which shows the room it mirrors
    and the light its walls scatter, is lighter than its surroundings, as on the real frames
    (docs/real-frames-round3.md, section 19)."""
    low, high = scale
    if low == high == 1.0:
        return scene
    factor = float(np.exp(rng.uniform(math.log(low), math.log(high))))
    return replace(scene, table_colours=(scene.table_colours * factor).astype(F32))


def _glare(rng: np.random.Generator, prob: float, washout: tuple[float, float]) -> Glare | None:
    """A :class:`Glare` anywhere in the image with chance ``prob`` (no draw when 0): a spot or a
    strip up to the image's width, 1-8% of it thick, from a soft sheen to a saturated blaze, with
    a washout share uniform in ``washout`` (no draw when its top is 0)."""
    if prob <= 0 or rng.random() >= prob:
        return None
    glare = Glare(u=float(rng.uniform(0, 1)), v=float(rng.uniform(0, 1)), angle=float(rng.uniform(0, math.pi)),
                  half_length=float(rng.uniform(0, 0.5)), half_width=float(rng.uniform(0.01, 0.08)),
                  peak=float(np.exp(rng.uniform(np.log(0.5), np.log(6.0)))))
    return glare._replace(washout=float(rng.uniform(*washout))) if washout[1] > 0 else glare


def _side_wall(rng: np.random.Generator, prob: float, camera_distance: float) -> float:
    """Table coordinate ``a`` of a wall beside the table, with chance ``prob`` (no draw when 0):
    left or right of the optical axis by 10-50% of the camera's distance, so that the image sees
    it; ``inf``: none."""
    if prob <= 0 or rng.random() >= prob:
        return math.inf
    return float(rng.choice([-1.0, 1.0]) * rng.uniform(0.1, 0.5) * camera_distance)


class ObjectTable(NamedTuple):
    """Per-id lookup arrays of the objects' parameters, indexed by the id maps of
    :mod:`~htmnet.data.synthetic.casting` (background ids first, with neutral values)."""

    colour: np.ndarray
    shininess: np.ndarray
    distortion: np.ndarray
    missing: np.ndarray
    material: np.ndarray
    read_through: np.ndarray
    haze: np.ndarray
    read_behind: np.ndarray
    rim_light: np.ndarray


def object_table(objects: Sequence[TabletopObject]) -> ObjectTable:
    """The :class:`ObjectTable` of ``objects``."""
    pad = FIRST_OBJECT_ID
    table = ObjectTable(
        colour=np.ones((3, pad + len(objects)), F32),
        shininess=np.ones(pad + len(objects), F32),
        distortion=np.zeros(pad + len(objects), F32),
        missing=np.zeros(pad + len(objects), F32),
        material=np.zeros(pad + len(objects), np.int32),
        read_through=np.ones(pad + len(objects), F32),
        haze=np.zeros(pad + len(objects), F32),
        read_behind=np.zeros(pad + len(objects), F32),
        rim_light=np.zeros(pad + len(objects), F32),
    )
    for k, obj in enumerate(objects):
        table.colour[:, pad + k] = obj.colour
        table.shininess[pad + k] = obj.shininess
        table.distortion[pad + k] = obj.distortion
        table.missing[pad + k] = obj.missing_fraction
        table.material[pad + k] = MATERIALS.index(obj.material)
        table.read_through[pad + k] = obj.read_through
        table.haze[pad + k] = obj.haze
        table.read_behind[pad + k] = obj.read_behind_m
        table.rim_light[pad + k] = obj.rim_light
    return table


