"""Path-traced colour images of the synthetic scenes (``data.colour_renderer=pathtraced``).

The built-in colour image (:mod:`~htmnet.data.synthetic.shading`) fakes glass: it displaces the
scene behind by a normal-dependent shift and adds the room's reflection. Real clear glass is
what light does through two thin faces: refraction at every face, total internal reflection in
the walls seen edge-on, caustics and the room mirrored with its true geometry. This module hands
the same :class:`~htmnet.data.synthetic.scene.TabletopScene` to Mitsuba 3's path tracer
(``scalar_rgb``, on the CPU): the table, back wall, floor and side wall as rectangles with the
scene's colours (the table's procedural texture as a bitmap), spheres as Mitsuba's own, boxes as
meshes, cylinders, cones and lathe profiles as closed meshes of revolution (a hollow open vessel
is a glass solid bounded by its outer wall, rim, inner wall and inner bottom; every other clear
object, a capped bottle, a lidded dish, a box, is a shell of glass round a cavity of air, as real
containers are: :func:`glass_profile`), each with a physical material: diffuse or glazed plastic,
glass of the object's refractive index and tint that scatters its haze (:func:`material`), rough
metal. The scene's light (a far disc, :func:`sun_direction`) and an environment map of its room
(lamps and windows in bands on the ceiling, :func:`~htmnet.data.synthetic.shading.room_radiance`)
light it.

Only the colour image changes: depth, raw readings and masks stay the ray caster's, and the
camera response (blur, exposure, noise, gamma, JPEG) is the raster path's, drawn from the same
random stream, so a path-traced sample has bit-identical depth maps to the raster one. The image is
brought to the raster image's mean brightness (the built-in scenes' exposure follows the real
frames') and the scene's glare is added as the raster path adds it.

Mitsuba is an optional dependency (``pip install "htmnet[pathtracing]"``). A path-traced image
costs about 0.55 s at 96x128 and 16 samples per pixel on two cores, so :class:`PathTracedColour`
caches each scene's radiance on disk, keyed by the scene itself (``scripts/prerender_pathtraced.py``
fills the cache of a run before it starts).
"""
from __future__ import annotations

import hashlib
import math
import os
import pickle
import tempfile
from pathlib import Path

import cv2
import numpy as np

from htmnet.core.errors import UserInputError
from htmnet.data.synthetic.casting import SceneGeometry
from htmnet.data.synthetic.geometry import F32, LatheProfile
from htmnet.data.synthetic.scene import TABLE, TabletopObject, TabletopScene
from htmnet.data.synthetic.shading import (
    camera_response,
    glare_radiance,
    room_radiance,
    shade_radiance,
    surface_materials,
    table_albedo,
)

RENDERER_VERSION = 5
"""Part of the cache key: bump it when the scene conversion changes what an image looks like."""
SUN_RADIUS_DEG = 10.0
"""Angular radius of the scene's light (a ceiling lamp's, seen from the table)."""
SUN_DISTANCE_M = 60.0
"""Distance of that disc's centre from the camera (beyond the room's walls, inside their extent)."""
AZIMUTH_STEPS = 48
"""Segments around a surface of revolution's axis."""
PRIMITIVE_WALL_M = 0.002
"""Wall of a clear box, cylinder, cone or sphere (a plastic container's, 1-3 mm): the scene gives
only a lathe profile a wall of its own."""
ENVIRONMENT_SIZE = (64, 128)
"""(rows, columns) of the room's latitude-longitude environment map."""
_FAR = 40.0  # half-size of the back wall, floor and side wall rectangles, metres


def _mitsuba():
    try:
        import mitsuba
    except ImportError as error:
        raise UserInputError(
            "data.colour_renderer=pathtraced needs Mitsuba 3: pip install 'htmnet[pathtracing]' "
            f"(or pip install mitsuba); import failed: {error}"
        ) from error
    if mitsuba.variant() != "scalar_rgb":
        mitsuba.set_variant("scalar_rgb")
    return mitsuba


def _world_scale(scene: TabletopScene) -> np.ndarray:
    """(4, 4) scale of the camera frame's y axis by ``fy / fx``: Mitsuba's pinhole has square
    pixels, so a camera with ``fy != fx`` is rendered as a square-pixel camera (focal ``fx``)
    looking at a world stretched along y."""
    scale = np.eye(4)
    scale[1, 1] = scene.intrinsics[1, 1] / scene.intrinsics[0, 0]
    return scale


def _frame(x_axis, y_axis, z_axis, origin) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, 0], matrix[:3, 1], matrix[:3, 2], matrix[:3, 3] = x_axis, y_axis, z_axis, origin
    return matrix


def _scaled(x: float, y: float, z: float) -> np.ndarray:
    return np.diag([x, y, z, 1.0])


def _shifted(x: float, y: float, z: float) -> np.ndarray:
    matrix = np.eye(4)
    matrix[:3, 3] = x, y, z
    return matrix


def revolve(points: np.ndarray, steps: int = AZIMUTH_STEPS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mesh of revolution about the z axis of a closed profile.

    ``points`` (K, 2) are ``(r, z)`` knots from the axis round to the axis, counter-clockwise in
    the ``(r, z)`` plane (so outward is to the right of the path): the solid they bound is
    revolved. Each segment is a band with its own vertices, smooth around the axis and sharp at
    the knots, as the ray caster casts each piece as an exact frustum. Returns vertices (V, 3),
    outward vertex normals (V, 3) and triangles (F, 3), wound counter-clockwise seen from outside.
    """
    phi = np.linspace(0.0, 2 * math.pi, steps + 1)
    cos, sin = np.cos(phi), np.sin(phi)
    vertices, normals, faces = [], [], []
    count = 0
    for (r0, z0), (r1, z1) in zip(points[:-1], points[1:]):
        if r0 == r1 == 0 or (r0 == r1 and z0 == z1):
            continue
        length = math.hypot(r1 - r0, z1 - z0)
        normal_r, normal_z = (z1 - z0) / length, -(r1 - r0) / length
        ring = [np.stack([r * cos, r * sin, np.full_like(phi, z)], axis=1) for r, z in ((r0, z0), (r1, z1))]
        vertices.extend(ring)
        normals.extend([np.stack([normal_r * cos, normal_r * sin, np.full_like(phi, normal_z)], axis=1)] * 2)
        lower = count + np.arange(steps)
        upper = lower + steps + 1
        faces.append(np.stack([lower, lower + 1, upper + 1], axis=1))
        faces.append(np.stack([lower, upper + 1, upper], axis=1))
        count += 2 * (steps + 1)
    return np.concatenate(vertices), np.concatenate(normals), np.concatenate(faces)


def solid_profile(obj: TabletopObject) -> np.ndarray:
    """(K, 2) closed ``(r, z)`` profile of a cylinder, cone or lathe object, for :func:`revolve`.

    An open lathe (glass, beaker, bowl, dish) is a wall: outer profile up, the rim, the inner
    wall down to the inner bottom at ``base``. A closed one (a capped bottle) is solid.
    """
    if obj.shape == "cylinder":
        radius, height = obj.size
        return np.array([(0, 0), (radius, 0), (radius, height), (0, height)], float)
    if obj.shape == "cone":
        radius, height = obj.size
        return np.array([(0, 0), (radius, 0), (0, height)], float)
    profile: LatheProfile = obj.profile
    outer = np.stack([profile.r, profile.z], axis=1).astype(float)
    points = [(0.0, 0.0), *outer]
    if profile.open:
        inner_z, inner_r = profile.inner()
        points += [(float(r), float(z)) for r, z in zip(inner_r[::-1], inner_z[::-1])]
        points.append((0.0, profile.base))
    else:
        points.append((0.0, profile.height))
    return np.array(points, float)


def glass_profile(obj: TabletopObject) -> np.ndarray:
    """(K, 2) closed ``(r, z)`` profile of the glass of a transparent cylinder, cone or lathe object.

    An open lathe's is :func:`solid_profile`'s, already a wall. Any other is hollow: a solid lump
    of glass is a thick lens that inverts and darkens the view through it (total internal
    reflection at its sides), where a capped bottle, a lidded Petri dish or a plastic container
    shows the table behind it nearly as it is, through two thin walls. The profile runs round the
    outline, then back round the cavity, ``wall`` inside it (the outline's radius less the wall,
    from ``wall`` above the bottom to ``wall`` below the top), so that :func:`revolve` winds the
    cavity's faces towards its air: Mitsuba's dielectric then has glass on the wall's side of
    both surfaces and air inside.
    """
    points = solid_profile(obj)
    if obj.shape == "lathe" and obj.profile.open:
        return points
    if obj.shape == "lathe":
        z, r, wall = np.asarray(obj.profile.z, float), np.asarray(obj.profile.r, float), obj.profile.wall
    else:
        radius, height = obj.size
        z, r, wall = np.array([0.0, height]), np.array([radius, radius if obj.shape == "cylinder" else 0.0]), \
            PRIMITIVE_WALL_M
    top = float(z[-1])
    wall = min(float(wall), 0.25 * top)
    inner_z = np.concatenate([[wall], z[(z > wall) & (z < top - wall)], [top - wall]])
    inner_r = np.maximum(np.interp(inner_z, z, r) - wall, 1e-3)
    cavity = [(0.0, top - wall), *zip(inner_r[::-1], inner_z[::-1]), (0.0, wall)]
    return np.concatenate([points, np.array(cavity, float)])


def _mesh(mi, name: str, vertices: np.ndarray, normals: np.ndarray, faces: np.ndarray, to_world: np.ndarray,
          bsdf: dict):
    """A Mitsuba mesh of ``bsdf`` in the world frame (positions by ``to_world``, normals by its inverse transpose)."""
    positions = vertices @ to_world[:3, :3].T + to_world[:3, 3]
    turned = normals @ np.linalg.inv(to_world[:3, :3])
    turned /= np.linalg.norm(turned, axis=1, keepdims=True)
    props = mi.Properties()
    props["bsdf"] = mi.load_dict(bsdf)
    mesh = mi.Mesh(name, len(positions), len(faces), props=props, has_vertex_normals=True)
    params = mi.traverse(mesh)
    params["vertex_positions"] = positions.astype(np.float32).ravel()
    params["vertex_normals"] = turned.astype(np.float32).ravel()
    params["faces"] = faces.astype(np.uint32).ravel()
    params.update()
    return mesh


def _rgb(value) -> dict:
    return {"type": "rgb", "value": [float(v) for v in np.clip(value, 0.0, None)]}


def _alpha(shininess: float) -> float:
    """Microfacet roughness with the spread of a Phong lobe of exponent ``shininess``."""
    return float(np.clip(math.sqrt(2.0 / (shininess + 2.0)), 0.01, 0.6))


SCATTER_ALBEDO = 0.9
"""Reflectance of the share of a clear object's light its walls scatter (its haze): a white
diffuse surface, as the raster path's ``haze * lit``, less the light it absorbs."""


def material(obj: TabletopObject) -> dict:
    """The Mitsuba BSDF of an object: diffuse and glazed objects a rough plastic (the glaze raises
    the clear coat's reflectance), specular ones a rough mirror of their tint, transparent ones a
    dielectric of their refractive index and tint whose walls scatter their haze diffusely (a
    blend with a white diffuse surface: the milky look of translucent plastic and frosted or
    dusty glass, lit by the room as the raster path's ``haze * lit`` is)."""
    if obj.material == "diffuse":
        return {"type": "roughplastic", "diffuse_reflectance": _rgb(obj.colour), "alpha": _alpha(obj.shininess),
                "specular_reflectance": {"type": "rgb", "value": [0.3 + 0.7 * obj.glaze] * 3}}
    if obj.material == "transparent":
        # the raster path tints the view through an object and scatters its haze once; a ray
        # crosses four surfaces of a hollow object (glass_profile), so each takes a fourth root
        crossings = 4
        glass = {"type": "dielectric", "int_ior": float(obj.refractive_index), "ext_ior": 1.0,
                 "specular_transmittance": _rgb(obj.colour ** (1 / crossings))}
        if obj.haze < 0.02:
            return glass
        scattered = {"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": _rgb([SCATTER_ALBEDO] * 3)}}
        return {"type": "blendbsdf", "weight": float(1 - (1 - obj.haze) ** (1 / crossings)), "clear": glass,
                "scattered": scattered}
    return {"type": "roughconductor", "material": "none", "alpha": _alpha(obj.shininess),
            "specular_reflectance": _rgb(obj.colour)}


def box_mesh(half: tuple[float, float, float], cavity: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A box of half-sizes ``half`` about the origin as :func:`revolve` returns a mesh (vertices
    (V, 3), outward normals, triangles wound counter-clockwise seen from outside), four vertices a
    face so that its edges stay sharp; with ``cavity`` > 0 also the box that much smaller inside
    it, wound and facing the other way (into its air): the glass between the two."""
    vertices, normals, faces = [], [], []
    half = np.asarray(half, float)
    for size, facing in [(half, 1.0)] + ([(half - cavity, -1.0)] if cavity > 0 else []):
        for axis in range(3):
            u, v = (axis + 1) % 3, (axis + 2) % 3
            for sign in (1.0, -1.0):
                normal = np.zeros(3)
                normal[axis] = sign
                corners = np.zeros((4, 3))
                corners[:, axis] = sign * size[axis]
                corners[:, u] = np.array([-1, 1, 1, -1]) * size[u]
                corners[:, v] = np.array([-1, -1, 1, 1]) * size[v] * sign  # counter-clockwise about the normal
                base = 4 * len(normals)
                vertices.append(corners)
                normals.append(np.tile(facing * normal, (4, 1)))
                quad = np.array([[0, 1, 2], [0, 2, 3]]) + base
                faces.append(quad if facing > 0 else quad[:, ::-1])
    return np.concatenate(vertices), np.concatenate(normals), np.concatenate(faces)


def _primitive_wall(smallest_half_size: float) -> float:
    """A clear box's or sphere's wall: :data:`PRIMITIVE_WALL_M`, at most a quarter of its smallest half-size."""
    return min(PRIMITIVE_WALL_M, 0.25 * smallest_half_size)


def _object_shapes(mi, obj: TabletopObject, name: str, world: np.ndarray) -> dict:
    """The Mitsuba shapes of an object by name. A clear one is hollow (:func:`glass_profile`; a box
    or a sphere :data:`PRIMITIVE_WALL_M` thick round its cavity, whose surface faces its air)."""
    pose = world @ _frame(obj.axes[:, 0], obj.axes[:, 1], obj.axes[:, 2], obj.origin)
    bsdf = material(obj)
    hollow = obj.material == "transparent"
    if obj.shape == "box":
        half_x, half_y, height = obj.size
        half = (half_x, half_y, height / 2)
        cavity = _primitive_wall(min(half)) if hollow else 0.0
        return {name: _mesh(mi, name, *box_mesh(half, cavity), pose @ _shifted(0, 0, height / 2), bsdf)}
    if obj.shape == "sphere":  # Mitsuba's spheres stay round: the world's y stretch (<= 2%) is left out
        radius = obj.size[0]
        centre = (pose @ np.array([0.0, 0.0, radius, 1.0]))[:3].tolist()
        shapes = {name: {"type": "sphere", "center": centre, "radius": radius, "bsdf": bsdf}}
        if hollow:  # a second sphere, not merged with the first (Mitsuba merges meshes only)
            shapes[f"{name}_cavity"] = {"type": "sphere", "center": centre, "flip_normals": True, "bsdf": bsdf,
                                        "radius": radius - _primitive_wall(radius)}
        return shapes
    profile = glass_profile(obj) if hollow else solid_profile(obj)
    return {name: _mesh(mi, name, *revolve(profile), pose, bsdf)}


def _texture(mi, image: np.ndarray) -> dict:
    """A linear-RGB bitmap texture from an (h, w, 3) array, row 0 at ``v = 0``."""
    return {"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(image, np.float32)), "raw": True,
            "filter_type": "bilinear", "wrap_mode": "clamp"}


def _table_texture(scene: TabletopScene, geometry: SceneGeometry, texels: int):
    """The table's albedo on a grid over the part of the table the camera sees (plus a margin for
    what glass and mirrors show), and that part's extent ``(a0, a1, b0, b1)``."""
    a_lo, a_hi, b_lo, b_hi = scene.table_extent
    seen = geometry.ids_opaque == TABLE
    if seen.any():
        a, b = geometry.table_a[seen], geometry.table_b[seen]
        margin_a, margin_b = 0.25 * (a.max() - a.min()) + 0.05, 0.25 * (b.max() - b.min()) + 0.05
        a0, a1 = max(a_lo, a.min() - margin_a), min(a_hi, a.max() + margin_a)
        b0, b1 = max(b_lo, b.min() - margin_b), min(b_hi, b.max() + margin_b)
    else:
        a0, a1, b0, b1 = a_lo, a_hi, max(b_lo, -1.0), b_hi
    columns = np.linspace(a0, a1, texels, dtype=F32)
    rows = np.linspace(b0, b1, texels, dtype=F32)
    grid_a, grid_b = np.meshgrid(columns, rows)
    albedo = table_albedo(scene, grid_a, grid_b)  # (3, rows, columns), row k at b = rows[k]
    return albedo.transpose(1, 2, 0), (a0, a1, b0, b1)


def environment_map(scene: TabletopScene, world: np.ndarray) -> np.ndarray:
    """(rows, columns, 3) latitude-longitude map of the room's radiance for Mitsuba's ``envmap``
    (its texel ``(u, v)`` looks along ``(sin v sin u, cos v, -sin v cos u)`` of the world frame,
    ``u`` in [0, 2 pi) across, ``v`` in [0, pi] down), scaled so that it lights a surface facing
    the table's up with ``ambient`` of the scene's white light, as the raster path's ambient term."""
    rows, columns = ENVIRONMENT_SIZE
    v = (np.arange(rows) + 0.5) / rows * math.pi
    u = (np.arange(columns) + 0.5) / columns * 2 * math.pi
    vv, uu = np.meshgrid(v, u, indexing="ij")
    directions = np.stack([np.sin(vv) * np.sin(uu), np.cos(vv), -np.sin(vv) * np.cos(uu)])
    camera = np.linalg.inv(world[:3, :3]) @ directions.reshape(3, -1)
    camera /= np.linalg.norm(camera, axis=0)
    radiance = room_radiance(scene, camera.astype(F32)).reshape(3, rows, columns)
    solid_angle = np.sin(vv) * (math.pi / rows) * (2 * math.pi / columns)
    facing = np.clip(np.tensordot(scene.table_up, camera.reshape(3, rows, columns), 1), 0, None)
    irradiance = (radiance.mean(axis=0) * facing * solid_angle).sum()
    target = math.pi * scene.ambient * float(scene.light_colour.mean())
    return (radiance * (target / max(irradiance, 1e-6))).transpose(1, 2, 0)


def sun_direction(scene: TabletopScene) -> np.ndarray:
    """The scene's light direction (towards the light), mirrored to the camera's side of the back
    wall and of a side wall where it comes from beyond them: the raster shading casts no shadows
    of the room's walls, so its light may stand behind a wall that the path tracer would let
    shadow the whole table."""
    light = np.asarray(scene.light_direction, float)
    forward, right = scene.table_forward, scene.table_right
    if light @ forward > 0:
        light = light - 2 * (light @ forward) * forward
    if math.isfinite(scene.side_wall_a) and (light @ right) * scene.side_wall_a > 0:
        light = light - 2 * (light @ right) * right
    return light


def _sun(direction: np.ndarray, strength: np.ndarray) -> dict:
    """The scene's light as a far sphere of :data:`SUN_RADIUS_DEG` angular radius towards ``direction``
    that lights a surface facing it as the raster path's light of colour ``strength`` does (a sphere of
    radiance L and angular radius r gives the irradiance pi L sin^2 r). Not a point: a path from the
    table through a glass must be able to find it, or the glass's shadow, and the table seen through
    the glass, would be lit only by the room where a real glass lets the light through."""
    sine = math.sin(math.radians(SUN_RADIUS_DEG))
    return {"type": "sphere", "center": (SUN_DISTANCE_M * direction).tolist(), "radius": SUN_DISTANCE_M * sine,
            "emitter": {"type": "area", "radiance": _rgb(strength / sine ** 2)}}


def mitsuba_scene(scene: TabletopScene, geometry: SceneGeometry, samples_per_pixel: int = 16, seed: int = 0,
                  integrator: dict | None = None, pixel_filter: str = "gaussian"):
    """The Mitsuba scene of ``scene``, seen by its camera (``integrator``: the path tracer unless given;
    ``pixel_filter``: Mitsuba's reconstruction filter, ``box`` for per-pixel geometry)."""
    mi = _mitsuba()
    height, width = scene.image_size
    fx, cx, cy = (float(scene.intrinsics[i, j]) for i, j in ((0, 0), (0, 2), (1, 2)))
    world = _world_scale(scene)
    up, forward, right, origin = scene.table_up, scene.table_forward, scene.table_right, scene.table_origin
    texels = int(min(1024, 4 * max(height, width)))
    albedo, (a0, a1, b0, b1) = _table_texture(scene, geometry, texels)
    table_frame = world @ _frame(right, forward, up, origin)
    gloss = float(np.clip(scene.table_gloss / 0.25, 0.0, 1.0))
    shapes = {
        "table": {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f(
                (table_frame @ _shifted((a0 + a1) / 2, (b0 + b1) / 2, 0) @ _scaled((a1 - a0) / 2, (b1 - b0) / 2, 1))
                .tolist()),
            "bsdf": {"type": "roughplastic", "alpha": 0.25, "diffuse_reflectance": _texture(mi, albedo),
                     "specular_reflectance": {"type": "rgb", "value": [gloss] * 3}},
        },
        "floor": {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f(
                (table_frame @ _shifted(0, scene.wall_b - _FAR, -scene.floor_drop) @ _scaled(_FAR, _FAR, 1)).tolist()),
            "bsdf": {"type": "diffuse", "reflectance": _rgb(0.85 * scene.floor_colour)},
        },
        "wall": {  # the back wall at b = wall_b, facing the camera, from the floor up
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f(
                (world @ _frame(right, up, -forward, origin + scene.wall_b * forward)
                 @ _shifted(0, _FAR - scene.floor_drop, 0) @ _scaled(_FAR, _FAR, 1)).tolist()),
            "bsdf": {"type": "diffuse", "reflectance": _rgb(scene.wall_colour)},
        },
    }
    if math.isfinite(scene.side_wall_a):
        facing = -math.copysign(1.0, scene.side_wall_a)
        shapes["side_wall"] = {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f(
                (world @ _frame(forward, up, facing * right, origin + scene.side_wall_a * right)
                 @ _shifted(0, _FAR - scene.floor_drop, 0) @ _scaled(_FAR, _FAR, 1)).tolist()),
            "bsdf": {"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": _rgb(scene.wall_colour)}},
        }
    for k, obj in enumerate(scene.objects):
        shapes.update(_object_shapes(mi, obj, f"object_{k}", world))
    light = world[:3, :3] @ sun_direction(scene)
    return mi.load_dict({
        "type": "scene",
        "integrator": integrator or {"type": "path", "max_depth": 12, "rr_depth": 6, "hide_emitters": True},
        "sensor": {
            "type": "perspective",
            "fov_axis": "x",
            "fov": math.degrees(2 * math.atan(width / (2 * fx))),
            # Mitsuba's offset moves the principal point the other way from the image's (cx, cy), and
            # its pixel k spans [k, k + 1] where the ray caster's pixel k is centred on k
            "principal_point_offset_x": -(cx + 0.5 - width / 2) / width,
            "principal_point_offset_y": -(cy + 0.5 - height / 2) / height,
            "near_clip": 0.01,
            "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 0], target=[0, 0, 1], up=[0, -1, 0]),
            "film": {"type": "hdrfilm", "width": width, "height": height, "pixel_format": "rgb",
                     "rfilter": {"type": pixel_filter}},
            "sampler": {"type": "multijitter", "sample_count": int(samples_per_pixel), "seed": int(seed)},
        },
        "sun": _sun(light / np.linalg.norm(light), (1 - scene.ambient) * scene.light_colour),
        "room": {"type": "envmap", "bitmap": mi.Bitmap(environment_map(scene, world).astype(np.float32))},
        **shapes,
    })


def path_traced_radiance(scene: TabletopScene, geometry: SceneGeometry, samples_per_pixel: int = 16,
                         seed: int = 0) -> np.ndarray:
    """(3, H, W) linear radiance of ``scene`` by Mitsuba's path tracer (no camera response)."""
    mi = _mitsuba()
    loaded = mitsuba_scene(scene, geometry, samples_per_pixel, seed)
    image = np.nan_to_num(np.array(mi.render(loaded), np.float32)[..., :3], nan=0.0, posinf=0.0)
    albedo = surface_materials(scene, geometry)[0].transpose(1, 2, 0)
    opaque = (geometry.ids_front == geometry.ids_opaque) & np.isfinite(geometry.depth_opaque)
    return np.ascontiguousarray(suppress_fireflies(smooth_lighting(image, albedo, opaque)).transpose(2, 0, 1))


def smooth_lighting(image: np.ndarray, albedo: np.ndarray, opaque: np.ndarray) -> np.ndarray:
    """(H, W, 3) radiance with the light on the opaque surfaces (``opaque`` (H, W)) median-filtered
    over 5x5 pixels, their texture kept (the radiance over the albedo, filtered, times the albedo),
    and the glass and metal median-filtered over 3x3 pixels.
    Light that reaches the table through glass or off a mirror is found by few of the samples
    (the sun is a point: only the room's lamps are met, by chance), which sprinkles a glass's
    shadow, its surroundings and the table seen through it with bright dots where a real camera
    sees a smooth caustic."""
    lighting = image / np.maximum(albedo, 0.02)
    smoothed = _median(lighting, 5) * np.maximum(albedo, 0.02)
    return np.where(opaque[..., None], smoothed, _median(image, 3))


def _median(image: np.ndarray, size: int) -> np.ndarray:
    return np.stack([cv2.medianBlur(np.ascontiguousarray(channel), size) for channel in image.transpose(2, 0, 1)],
                    axis=-1)


def suppress_fireflies(image: np.ndarray, ratio: float = 2.0) -> np.ndarray:
    """(H, W, 3) radiance with its fireflies scaled down: pixels brighter than ``ratio`` times the
    median of their 5x5 neighbourhood (plus a floor) are brought to that level. A few samples
    that find a bright lamp through glass or a mirror make isolated white dots; a real camera's
    pixel integrates far more light paths and shows a caustic as a smooth patch."""
    luminance = np.ascontiguousarray(image @ np.array([0.2126, 0.7152, 0.0722], np.float32))
    limit = ratio * cv2.medianBlur(luminance, 5) + 0.05 * float(np.median(luminance)) + 1e-6
    scale = np.minimum(1.0, limit / np.maximum(luminance, 1e-12))
    return image * scale[..., None]


def scene_key(scene: TabletopScene, samples_per_pixel: int) -> str:
    """A digest of everything the path-traced image depends on (the scene, the samples, the renderer)."""
    return hashlib.sha1(pickle.dumps((RENDERER_VERSION, samples_per_pixel, scene), protocol=4)).hexdigest()


class PathTracedColour:
    """The colour image of a scene path-traced (``shade``'s drop-in for ``render_sample``).

    Args:
        samples_per_pixel: Monte-Carlo samples per pixel (16: 0.55 s a scene at 96x128 on two cores
            of an AMD EPYC; the remaining noise is filtered out by :func:`smooth_lighting`).
        cache_dir: where each scene's radiance is kept (``<digest>.npy``, float16, written
            atomically so that several loader workers can share it); ``None``: not kept.
    """

    def __init__(self, samples_per_pixel: int = 16, cache_dir: str | os.PathLike | None = None) -> None:
        if int(samples_per_pixel) < 1:
            raise UserInputError(f"data.samples_per_pixel must be >= 1, got {samples_per_pixel}")
        self.samples_per_pixel = int(samples_per_pixel)
        self.cache_dir = None if cache_dir is None else Path(cache_dir).expanduser()

    def radiance(self, scene: TabletopScene, rays: np.ndarray, geometry: SceneGeometry) -> np.ndarray:
        """(3, H, W) path-traced radiance at the mean brightness of the raster shading without glare,
        from the cache when there (the brightness is matched before caching, so a cached scene is
        not shaded again)."""
        key = scene_key(scene, self.samples_per_pixel)
        path = None if self.cache_dir is None else self.cache_dir / f"{key}.npy"
        if path is not None and path.is_file():
            try:
                return np.load(path).astype(F32)
            except (OSError, ValueError):
                pass  # a torn or foreign file: render it again and replace it
        seed = int(key[:8], 16)
        image = path_traced_radiance(scene, geometry, self.samples_per_pixel, seed)
        raster = shade_radiance(scene, rays, geometry, glare=False)
        image *= F32(float(raster.mean()) / max(float(image.mean()), 1e-6))
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".tmp", delete=False) as handle:
                np.save(handle, image.astype(np.float16))
            os.replace(handle.name, path)
        return image

    def __call__(self, scene: TabletopScene, rays: np.ndarray, geometry: SceneGeometry,
                 rng: np.random.Generator) -> np.ndarray:
        """(3, H, W) colour image in [0, 1]: path-traced radiance, the raster image's mean
        brightness, the scene's glare, then the camera response drawn from ``rng``."""
        image = self.radiance(scene, rays, geometry)
        if scene.glare is not None:
            image += glare_radiance(scene, geometry)
        return camera_response(image, scene.image_noise, rng)

