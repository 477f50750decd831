"""Depth map -> coloured point cloud, and a PLY writer that Open3D and MeshLab read.

Back-projection with the pinhole model (the same as the surface normals of the loss, see the
evaluation spec): pixel ``(u, v)`` with depth ``z`` becomes
``X = ((u - cx) z / fx, (v - cy) z / fy, z)`` in the camera frame (x right, y down, z forward,
metres), ``u`` the column and ``v`` the row index.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from htmnet.core.errors import UserInputError
from htmnet.core.files import atomic_open


def depth_to_points(
    depth: np.ndarray, intrinsics: np.ndarray, rgb: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Back-project the valid pixels (finite depth > 0) of a depth map.

    Args:
        depth: ``(H, W)`` metres; 0, negative, NaN or Inf = no point.
        intrinsics: ``(3, 3)`` camera matrix for this ``(H, W)``.
        rgb: optional ``(H, W, 3)`` uint8 colours.

    Returns:
        ``points`` ``(N, 3)`` float32 metres in row-major pixel order, and ``colors`` ``(N, 3)``
        uint8 (``None`` without ``rgb``), N = number of valid pixels.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise UserInputError(f"depth_to_points: depth must be (H, W), got shape {depth.shape}")
    intrinsics = np.asarray(intrinsics, dtype=np.float64)
    if intrinsics.shape != (3, 3):
        raise UserInputError(f"depth_to_points: intrinsics must be a 3x3 matrix, got shape {intrinsics.shape}")
    if rgb is not None and (rgb.shape != depth.shape + (3,) or rgb.dtype != np.uint8):
        raise UserInputError(f"depth_to_points: rgb must be {depth.shape + (3,)} uint8, got {rgb.dtype} {rgb.shape}")
    rows, cols = np.nonzero(np.isfinite(depth) & (depth > 0))
    z = depth[rows, cols].astype(np.float64)
    fx, fy, cx, cy = intrinsics[0, 0], intrinsics[1, 1], intrinsics[0, 2], intrinsics[1, 2]
    points = np.stack([(cols - cx) * z / fx, (rows - cy) * z / fy, z], axis=1).astype(np.float32)
    colors = None if rgb is None else np.ascontiguousarray(rgb[rows, cols])
    return points, colors


def write_ply(path: str | Path, points: np.ndarray, colors: np.ndarray | None = None) -> Path:
    """Write a binary little-endian PLY point cloud (``float x, y, z`` [+ ``uchar red, green, blue``]).

    The file is written under a temporary name and moved into place, so a reader never sees a
    half-written cloud.
    """
    path = Path(path)
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise UserInputError(f"write_ply({path}): points must be (N, 3), got shape {points.shape}")
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if colors is not None:
        colors = np.asarray(colors)
        if colors.shape != points.shape or colors.dtype != np.uint8:
            raise UserInputError(
                f"write_ply({path}): colors must be {points.shape} uint8, got {colors.dtype} {colors.shape}"
            )
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vertices = np.empty(len(points), dtype=fields)
    for axis, name in enumerate("xyz"):
        vertices[name] = points[:, axis]
    if colors is not None:
        for channel, name in enumerate(("red", "green", "blue")):
            vertices[name] = colors[:, channel]
    types = {"<f4": "float", "u1": "uchar"}
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(points)}"]
    header += [f"property {types[kind]} {name}" for name, kind in fields]
    header.append("end_header")
    with atomic_open(path, "wb") as handle:
        handle.write(("\n".join(header) + "\n").encode("ascii"))
        handle.write(vertices.tobytes())
    return path

