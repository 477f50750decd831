"""Ray casting a whole synthetic scene: camera rays, the table / wall / floor planes, the objects.

:func:`cast_scene` returns the depth, surface ids and normals twice (a :class:`SceneGeometry`): of
the opaque scene (background and diffuse objects) and of the full scene (front-most surface,
transparent and specular objects included). Depth is exact: each object is cast inside its screen box only.
:func:`cast_back_walls` finds where the rays leave the transparent and specular objects (their
back walls, for the lidar's multipath returns).
"""
from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np

from htmnet.data.synthetic.geometry import F32
from htmnet.data.synthetic.scene import EMPTY, FIRST_OBJECT_ID, FLOOR, TABLE, WALL, TabletopObject, TabletopScene


@lru_cache(maxsize=8)
def pixel_grid(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    v, u = np.mgrid[0:height, 0:width].astype(F32)
    u.setflags(write=False)
    v.setflags(write=False)
    return u, v


def camera_rays(intrinsics: np.ndarray, height: int, width: int) -> np.ndarray:
    """(3, H, W) ray directions with unit z, so the ray parameter of a hit is its depth."""
    u, v = pixel_grid(height, width)
    fx, fy, cx, cy = intrinsics[0, 0], intrinsics[1, 1], intrinsics[0, 2], intrinsics[1, 2]
    return np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)])


def _cast_background(scene: TabletopScene, rays: np.ndarray):
    """Nearest of table rectangle, back wall, side wall and floor: depth (H, W), surface id, the
    surface's coordinates a, b (H, W) and unit normals (3, H, W)."""
    up, fwd, right, origin = scene.table_up, scene.table_forward, scene.table_right, scene.table_origin
    up_dot = np.tensordot(up, rays, 1)
    fwd_dot = np.tensordot(fwd, rays, 1)
    right_dot = np.tensordot(right, rays, 1)
    up_o, fwd_o, right_o = float(up @ origin), float(fwd @ origin), float(right @ origin)
    side_a = scene.side_wall_a
    with np.errstate(divide="ignore", invalid="ignore"):
        t_table = np.where(up_dot < 0, up_o / up_dot, np.inf)
        t_floor = np.where(up_dot < 0, (up_o - scene.floor_drop) / up_dot, np.inf)
        t_wall = np.where(fwd_dot > 0, (fwd_o + scene.wall_b) / fwd_dot, np.inf)
        t_side = np.full(up_dot.shape, np.inf)
        if math.isfinite(side_a):
            t_side = np.where(right_dot * math.copysign(1.0, side_a) > 0, (right_o + side_a) / right_dot, np.inf)
            t_side = np.where(t_side * up_dot - up_o > -scene.floor_drop, t_side, np.inf)
    a_lo, a_hi, b_lo, b_hi = scene.table_extent
    a_table, b_table = t_table * right_dot - right_o, t_table * fwd_dot - fwd_o
    on_table = (a_table > a_lo) & (a_table < a_hi) & (b_table > b_lo) & (b_table < b_hi)
    t_table = np.where(on_table, t_table, np.inf)
    t_wall = np.where(t_wall * up_dot - up_o > -scene.floor_drop, t_wall, np.inf)
    t_floor = np.where(t_floor * fwd_dot - fwd_o < scene.wall_b, t_floor, np.inf)
    depth = np.minimum(np.minimum(t_table, t_wall), np.minimum(t_floor, t_side))
    surface = np.full(depth.shape, EMPTY, np.int32)
    surface[t_floor == depth] = FLOOR
    surface[(t_wall == depth) | (t_side == depth)] = WALL
    surface[t_table == depth] = TABLE
    surface[~np.isfinite(depth)] = EMPTY
    side = np.isfinite(depth) & (t_side == depth)
    finite = np.where(np.isfinite(depth), depth, 0)
    a = np.where(side, finite * fwd_dot - fwd_o, finite * right_dot - right_o)
    b = np.where(surface == WALL, finite * up_dot - up_o, finite * fwd_dot - fwd_o)
    palette = np.stack([up, -fwd, up, up], axis=1)  # by id: TABLE, WALL, FLOOR, EMPTY
    normals = np.ascontiguousarray(palette[:, surface])
    normals[:, side] = -math.copysign(1.0, side_a) * right[:, None]
    return depth.astype(F32), surface, a.astype(F32), b.astype(F32), normals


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
    t, normal = obj.intersect(np.zeros((3, 1), F32), sub)
    t = t.reshape(v1 - v0, u1 - u0)
    nearer = t < depth[v0:v1, u0:u1]
    depth[v0:v1, u0:u1][nearer] = t[nearer]
    ids[v0:v1, u0:u1][nearer] = object_id
    normals[:, v0:v1, u0:u1][:, nearer] = normal.reshape(3, v1 - v0, u1 - u0)[:, nearer]


class SceneGeometry(NamedTuple):
    """What the camera rays meet, per pixel: (H, W) maps, normals (3, H, W).

    Attributes:
        depth_opaque, ids_opaque, normals_opaque: the opaque scene (background and diffuse
            objects): depth along the optical axis (inf where nothing), surface id, unit normal.
        depth_front, ids_front, normals_front: the full scene's front-most surface (transparent
            and specular objects included).
        table_a, table_b: the opaque background's surface coordinates in metres (along the
            table's right and forward axes; on the back wall, right and up; on a side wall,
            forward and up), for its textures.
    """

    depth_opaque: np.ndarray
    ids_opaque: np.ndarray
    normals_opaque: np.ndarray
    depth_front: np.ndarray
    ids_front: np.ndarray
    normals_front: np.ndarray
    table_a: np.ndarray
    table_b: np.ndarray


def cast_scene(scene: TabletopScene, rays: np.ndarray) -> SceneGeometry:
    """The :class:`SceneGeometry` of ``scene`` seen along ``rays`` (3, H, W)."""
    depth, ids, a, b, normals = _cast_background(scene, rays)
    for k, obj in enumerate(scene.objects):
        if obj.material == "diffuse":
            _composite(obj, FIRST_OBJECT_ID + k, rays, depth, ids, normals, scene.intrinsics)
    depth_front, ids_front, normals_front = depth.copy(), ids.copy(), normals.copy()
    for k, obj in enumerate(scene.objects):
        if obj.material != "diffuse":
            _composite(obj, FIRST_OBJECT_ID + k, rays, depth_front, ids_front, normals_front, scene.intrinsics)
    return SceneGeometry(depth_opaque=depth, ids_opaque=ids, normals_opaque=normals, depth_front=depth_front,
                         ids_front=ids_front, normals_front=normals_front, table_a=a, table_b=b)


def cast_back_walls(scene: TabletopScene, rays: np.ndarray, depth_front: np.ndarray, ids_front: np.ndarray,
                    depth_opaque: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where each pixel's ray leaves the transparent / specular object it meets first.

    The ray is cast backwards from beyond the object's bounding sphere: its nearest hit is the
    object's far (back) surface. Returns the depth of that exit (inf where the ray leaves
    through the table, i.e. no back surface lies before the opaque scene, and off the objects)
    and its unit normal, (H, W) and (3, H, W).
    """
    depth_back = np.full(depth_front.shape, np.inf, F32)
    normals_back = np.zeros((3, *depth_front.shape), F32)
    for k, obj in enumerate(scene.objects):
        pixels = (ids_front == FIRST_OBJECT_ID + k) & (depth_front < depth_opaque)
        if obj.material == "diffuse" or not pixels.any():
            continue
        centre, radius = obj.bounding_sphere
        far = float(centre[2]) + radius + 0.01
        sub = rays[:, pixels]
        s, normal = obj.intersect(far * sub, -sub)
        exit_depth = far - s
        found = np.isfinite(s) & (exit_depth > depth_front[pixels] + 1e-4) & (exit_depth < depth_opaque[pixels])
        depth_back[pixels] = np.where(found, exit_depth, np.inf)
        normals_back[:, pixels] = normal
    return depth_back, normals_back
