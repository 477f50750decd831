"""Colour of a synthetic scene: table textures, light and shadows, glass and metal, camera response.

Lambert + ambient shading with a Blinn-Phong highlight, a directional light and cast shadows,
on procedural table textures (wood, checker, noise, solid); glazed objects add a sharp highlight
and mirror the room off their clear coat. Transparent objects show the scene behind them
refracted (a normal-dependent displacement), tinted and veiled by their haze, and mirror the room
with its lamps and windows (Fresnel, brighter at grazing rims) with specular highlights; specular
objects mirror the same room.
A camera response (lens blur, exposure, white balance, noise, gamma, JPEG) ends the image.
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from htmnet.data.synthetic.casting import SceneGeometry, pixel_grid
from htmnet.data.synthetic.geometry import F32, cross, unit
from htmnet.data.synthetic.multipath import fresnel_reflectance
from htmnet.data.synthetic.scene import (
    EMPTY,
    FIRST_OBJECT_ID,
    FLOOR,
    MATERIALS,
    NOISE_GRID,
    TABLE,
    WALL,
    TabletopScene,
    object_table,
)

_SHADOW_OFFSET_M = 2e-3
GLASS_INDEX = 1.5
"""Refractive index of the glass faces and clear coats the colour image mirrors the room in (4% head-on)."""


def _noise(grid: np.ndarray, x: np.ndarray, y: np.ndarray, smooth: bool = True) -> np.ndarray:
    """Value noise in [0, 1] sampled at grid-cell coordinates ``(x, y)`` (finite), tiling.

    ``smooth`` interpolates bicubically; otherwise bilinearly (cheaper, for fine detail).
    """
    period = F32(NOISE_GRID)
    x = x - np.floor(x / period) * period
    y = y - np.floor(y / period) * period
    interpolation = cv2.INTER_CUBIC if smooth else cv2.INTER_LINEAR
    return cv2.remap(grid, x, y, interpolation, borderMode=cv2.BORDER_WRAP)


def _mix(c0: np.ndarray, c1: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """(3,) colours blended by an (H, W) weight -> (3, H, W)."""
    return c0[:, None, None] + (c1 - c0)[:, None, None] * weight[None]


def table_albedo(scene: TabletopScene, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, ...) linear albedo of the table's procedural texture at table coordinates ``(a, b)`` (metres)."""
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


def _shadow_factor(scene: TabletopScene, rays: np.ndarray, depth: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(H, W) light visibility of the surface points ``depth * rays``: 1 lit, lower behind objects.

    Each object is first tested against the light-direction cylinder around its bounding sphere,
    then the candidate shadow rays are cast exactly. Glass blocks a fraction of the light only.
    """
    light = scene.light_direction
    e1 = unit(cross(light, (0.0, 0.0, 1.0) if abs(light[2]) < 0.9 else (1.0, 0.0, 0.0)))
    e2 = cross(light, e1)
    p1, p2 = depth * np.tensordot(e1, rays, 1), depth * np.tensordot(e2, rays, 1)
    along = depth * np.tensordot(light, rays, 1)
    visibility = np.ones(depth.shape, F32)
    for obj in scene.objects:
        centre, radius = obj.bounding_sphere
        candidates = valid & ((p1 - e1 @ centre) ** 2 + (p2 - e2 @ centre) ** 2 < radius ** 2) \
            & (along < light @ centre + radius)
        if not candidates.any():
            continue
        origins = rays[:, candidates] * depth[candidates] + _SHADOW_OFFSET_M * light[:, None]
        t, _ = obj.intersect(origins, np.broadcast_to(light[:, None], origins.shape))
        opacity = {"diffuse": 1.0, "specular": 1.0, "transparent": 0.3}[obj.material]
        visibility[candidates] *= np.where(np.isfinite(t), 1.0 - opacity, 1.0).astype(F32)
    return cv2.GaussianBlur(visibility, (3, 3), 0.8)


def room_radiance(scene: TabletopScene, reflected: np.ndarray) -> np.ndarray:
    """(3, M) radiance of the room seen along reflected directions (3, M).

    A ceiling with bands of lamps and windows above (``scene.lamp_radiance``, brighter than any
    surface they light), lit walls around the horizon, the table below: the bands and panels
    that make curved mirrors and glass rims look like what they are, and glass lighter than
    the table it stands on.
    """
    elevation = scene.table_up @ reflected
    azimuth = np.arctan2(scene.table_forward @ reflected, scene.table_right @ reflected)
    lamps = np.where(np.sin(2 * azimuth + scene.room_phase) > 0.2, F32(scene.lamp_radiance), F32(0.6))
    ceiling = np.clip((elevation - 0.15) / 0.25, 0, 1)
    below = np.clip(-elevation / 0.25, 0, 1)
    walls = 1 - ceiling - below
    sky = np.array([0.97, 0.97, 1.0], F32)[:, None]
    table_mean = scene.table_colours.mean(axis=0)[:, None]
    return sky * (ceiling * lamps) + 0.6 * scene.wall_colour[:, None] * walls + 0.8 * table_mean * below


def _highlight(scene: TabletopScene, reflected: np.ndarray, shininess: np.ndarray) -> np.ndarray:
    """(3, M) Phong highlight of the light along reflected directions."""
    cos = np.clip(scene.light_direction @ reflected, 0, 1)
    return scene.light_colour[:, None] * (cos ** shininess)[None]


def _remap(plane: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return cv2.remap(plane, u.astype(F32), v.astype(F32), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def shade(scene: TabletopScene, rays, geometry: SceneGeometry, rng: np.random.Generator) -> np.ndarray:
    """(3, H, W) colour image in [0, 1]: :func:`shade_radiance` through :func:`camera_response`."""
    return camera_response(shade_radiance(scene, rays, geometry), scene.image_noise, rng)


def glare_radiance(scene: TabletopScene, geometry: SceneGeometry) -> np.ndarray:
    """(3, H, W) radiance the scene's glare adds on the surfaces behind the objects (0 without one)."""
    height, width = scene.image_size
    if scene.glare is None:
        return np.zeros((3, height, width), F32)
    behind_objects = geometry.ids_opaque < FIRST_OBJECT_ID
    return (scene.glare.radiance(height, width) * behind_objects)[None] * scene.light_colour[:, None, None]


def surface_materials(scene: TabletopScene, geometry: SceneGeometry):
    """Per pixel of the opaque scene (background and diffuse objects): albedo (3, H, W), gloss,
    Phong shininess and clear-coat glaze (H, W)."""
    height, width = scene.image_size
    ids_opaque, a, b = geometry.ids_opaque, geometry.table_a, geometry.table_b
    albedo = table_albedo(scene, a, b)
    gloss = np.full((height, width), scene.table_gloss, F32)
    shininess = np.full((height, width), 30.0, F32)
    if (ids_opaque != TABLE).any():
        wall_noise = _noise(scene.noise_grids[2], a / 0.2, b / 0.2, smooth=False)
        wall, floor = ids_opaque == WALL, ids_opaque == FLOOR
        albedo[:, wall] = _mix(scene.wall_colour * 0.95, scene.wall_colour * 1.05, wall_noise)[:, wall]
        albedo[:, floor] = _mix(scene.floor_colour * 0.7, scene.floor_colour, wall_noise)[:, floor]
        albedo[:, ids_opaque == EMPTY] = 0
        gloss[wall | floor] = 0
    glaze = np.zeros((height, width), F32)
    for k, obj in enumerate(scene.objects):
        if obj.material == "diffuse":
            on_object = ids_opaque == FIRST_OBJECT_ID + k
            albedo[:, on_object] = obj.colour[:, None]
            gloss[on_object] = 0.25 + 0.75 * obj.glaze
            shininess[on_object] = obj.shininess
            glaze[on_object] = obj.glaze
    return albedo, gloss, shininess, glaze


def shade_radiance(scene: TabletopScene, rays, geometry: SceneGeometry, glare: bool = True) -> np.ndarray:
    """(3, H, W) linear radiance of the raster shading (``glare``: with the scene's glare)."""
    height, width = scene.image_size
    depth_opaque, normals_opaque = geometry.depth_opaque, geometry.normals_opaque
    depth_front, ids_front, normals_front = geometry.depth_front, geometry.ids_front, geometry.normals_front
    albedo, gloss, shininess, glaze = surface_materials(scene, geometry)

    valid = np.isfinite(depth_opaque)
    visibility = _shadow_factor(scene, rays, np.where(valid, depth_opaque, 0), valid)
    light = scene.light_direction
    cos_light = np.tensordot(light, normals_opaque, 1)
    view = rays * (-1 / np.sqrt(rays[0] * rays[0] + rays[1] * rays[1] + 1))[None]
    # Blinn-Phong: n.h with h = (l + v) / |l + v|, |l + v| = sqrt(2 + 2 l.v).
    cos_half = (cos_light + (normals_opaque * view).sum(axis=0)) / np.sqrt(2 + 2 * np.tensordot(light, view, 1))
    spec = gloss * np.exp(shininess * np.log(np.clip(cos_half, F32(1e-6), 1))) * visibility
    shading = scene.ambient + (1 - scene.ambient) * np.clip(cos_light, 0, 1) * visibility
    image = albedo
    image *= shading[None]
    image += spec[None]
    image *= scene.light_colour[:, None, None]
    glazed = glaze > 0
    if glazed.any():  # a clear coat mirrors the room off its one face (Schlick, 4% head-on)
        normal, to_camera = normals_opaque[:, glazed], view[:, glazed]
        cos_view = np.clip((normal * to_camera).sum(axis=0), 0, 1)
        reflectance = glaze[glazed] * fresnel_reflectance(cos_view, GLASS_INDEX)
        mirrored = room_radiance(scene, 2 * cos_view * normal - to_camera)
        image[:, glazed] = (1 - reflectance) * image[:, glazed] + reflectance * mirrored
    if glare and scene.glare is not None:
        image += glare_radiance(scene, geometry)

    front = depth_front < depth_opaque
    if front.any():
        _shade_see_through(scene, image, front, ids_front, normals_front, view)
    return image


def camera_response(image: np.ndarray, image_noise: float, rng: np.random.Generator) -> np.ndarray:
    """What a colour camera makes of linear radiance (3, H, W): lens blur, exposure and white
    balance, sensor noise, a gamma curve (sRGB-like, the real frames' brightness) and, for half
    of the frames, JPEG compression."""
    sigma = rng.uniform(0.4, 1.2)
    for channel in image:
        cv2.GaussianBlur(channel, (5, 5), sigma, dst=channel)
    image *= (rng.uniform(0.55, 1.15) * rng.uniform(0.92, 1.08, (3, 1, 1))).astype(F32)
    noise = rng.random(image.shape, F32)
    noise -= F32(0.5)
    noise *= F32(image_noise * math.sqrt(12))
    image += noise
    np.clip(image, 0, 1, out=image)
    image **= F32(1 / rng.uniform(1.6, 2.4))
    if rng.random() < 0.5:
        bgr = (image[::-1].transpose(1, 2, 0) * 255).round().astype(np.uint8)
        encoded = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(40, 96))])[1]
        image = cv2.imdecode(encoded, cv2.IMREAD_COLOR)[..., ::-1].transpose(2, 0, 1).astype(F32) / F32(255)
    return np.ascontiguousarray(image)


def _shade_see_through(scene: TabletopScene, image, front, ids_front, normals_front, view) -> None:
    """Transparent pixels refract and tint the scene behind them, mirror the room off their
    faces (Fresnel) and scatter the light by their haze; specular pixels mirror their
    surroundings. Writes into ``image`` (3, H, W)."""
    table = object_table(scene.objects)
    rows, cols = np.flatnonzero(front.any(axis=1)), np.flatnonzero(front.any(axis=0))
    box = (slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1))
    inside = front[box]
    ids = ids_front[box][inside]
    normal = normals_front[(slice(None), *box)][:, inside]
    to_camera = view[(slice(None), *box)][:, inside]
    cos_view = np.clip((normal * to_camera).sum(axis=0), 0, 1)
    reflected = 2 * cos_view * normal - to_camera
    transparent = table.material[ids] == MATERIALS.index("transparent")

    # Glass bends the view towards the centre (a thick lens); a mirror shows what lies outside.
    shift = table.distortion[ids] * F32(scene.image_size[1]) * np.where(transparent, F32(-1), F32(1))
    u, v = pixel_grid(*scene.image_size)
    map_u, map_v = u[box].copy(), v[box].copy()
    map_u[inside] += shift * normal[0]
    map_v[inside] += shift * normal[1]
    behind = np.stack([_remap(channel, map_u, map_v)[inside] for channel in image])

    environment = room_radiance(scene, reflected)
    highlight = _highlight(scene, reflected, table.shininess[ids])
    tint = table.colour[:, ids]
    grazing = 1 - cos_view
    # Schlick's reflectance of one glass face (4% head-on), over the three faces a ray crosses
    # on its way through a thin wall and back out of the far one: ~11% of the room head-on.
    reflectance = 1 - (1 - fresnel_reflectance(cos_view, GLASS_INDEX)) ** 3
    rim_dark = 1 - 0.6 * np.clip(grazing / 0.7, 0, 1) ** 3
    crease = _creases(ids_front[box], normals_front[(slice(None), *box)])[inside]
    haze = table.haze[ids]
    lit = (scene.ambient + (1 - scene.ambient) * np.clip(scene.light_direction @ normal, 0, 1)) * scene.light_colour[
        :, None
    ]
    clear = (1 - reflectance) * (1 - haze) * tint * behind
    glass = (clear * rim_dark + haze * lit + reflectance * environment) * (1 - 0.4 * crease) + 1.2 * highlight
    rim_light = table.rim_light[ids]
    if rim_light.any():  # light outlines instead of dark ones (TabletopObject.rim_light)
        edge = np.maximum(crease, np.clip(grazing / 0.7, 0, 1) ** 3)
        undarkened = clear + haze * lit + reflectance * environment + 1.2 * highlight
        lightened = undarkened + rim_light * edge * (scene.light_colour[:, None] - undarkened)
        glass = np.where(rim_light > 0, lightened, glass)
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


