"""Exact ray casting against the shapes of the synthetic scenes, in an object's local frame.

Every shape stands on the plane ``z = 0`` of its local frame (the table, z = table up): boxes,
upright cylinders, spheres and cones, and surfaces of revolution (:class:`LatheProfile`:
glassware, bottles, bowls, labware) whose profile is a chain of cone frusta, each cast
analytically. A tube or funnel lying on its side is the same shape turned in the scene, its z axis
along the table, tilted up by its resting line (``TabletopObject.lying``).
A cast takes ray origins ``o`` ((3, 1) or (3, N)) and directions ``d`` ((3, N)) and returns the
ray parameter of the nearest hit (inf on a miss) and the unit normal there.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

_HIT_EPS = 1e-4
F32 = np.float32


def unit(v: np.ndarray) -> np.ndarray:
    return (v / np.linalg.norm(v)).astype(F32)


def cross(a: np.ndarray, b: Sequence[float]) -> np.ndarray:
    """Cross product of two 3-vectors (``np.cross`` costs tens of microseconds per call)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]], F32)


def _intersect_box(o: np.ndarray, d: np.ndarray, half_x: float, half_y: float, height: float):
    """Slab test against the box ``|x|<=half_x, |y|<=half_y, 0<=z<=height`` (local frame).

    ``o`` is (3, 1) or (3, N), ``d`` is (3, N). Returns the ray parameter ``t`` (inf on a miss)
    and the outward normal at the entry point, (3, N).
    """
    lo = np.array([-half_x, -half_y, 0.0], F32)[:, None]
    hi = np.array([half_x, half_y, height], F32)[:, None]
    inv = 1.0 / np.where(np.abs(d) < 1e-12, F32(1e-12), d)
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
    return np.where(hit, t_near, np.inf).astype(F32), normal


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
    normal[:, use_cap] = np.array([[0.0], [0.0], [1.0]], F32)
    return t.astype(F32), normal.astype(F32)


def _intersect_sphere(o: np.ndarray, d: np.ndarray, radius: float):
    """Sphere of ``radius`` resting on the table: centre at local ``(0, 0, radius)``."""
    oc = o - np.array([0.0, 0.0, radius], F32)[:, None]
    a = (d * d).sum(axis=0)
    b = (oc * d).sum(axis=0)
    c = (oc * oc).sum(axis=0) - radius * radius
    disc = b * b - a * c
    with np.errstate(invalid="ignore"):
        t = (-b - np.sqrt(disc)) / a
    t = np.where((disc >= 0) & (t > _HIT_EPS), t, np.inf).astype(F32)
    normal = (oc + np.where(np.isfinite(t), t, 0) * d) / radius
    return t, normal.astype(F32)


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
    t = np.full(d.shape[1], np.inf, F32)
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
    return t.astype(F32), normal.astype(F32)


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
        roots = np.stack(
            [np.where(linear, -c / (2 * b), (-b - root) / a), np.where(linear, -c / (2 * b), (-b + root) / a)]
        )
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
        bottom: the outer bottom disc at ``z = 0`` is a surface too: a profile that may lie on
            its side (a tube), whose bottom is then seen; an upright one stands on it.
    """

    z: tuple[float, ...]
    r: tuple[float, ...]
    open: bool = False
    wall: float = 0.0
    base: float = 0.0
    bottom: bool = False

    @property
    def height(self) -> float:
        return self.z[-1]

    def resting_line(self) -> tuple[float, float, float]:
        """How the profile lies on its side: on the edge of its convex hull through its top knot (a
        tube's or a funnel's rim, a round flask's lip) that keeps every knot inside. Returns the top
        knot's ``z`` and ``r`` and the edge's slope ``dr / dz``: 0 for a tube, which lies along its
        barrel; positive for a funnel, on its rim and its stem's end, its axis rising by
        ``atan(slope)`` towards the mouth; negative for a round flask, on its lip and its bulb, its
        axis falling towards the mouth."""
        z, r = np.asarray(self.z, float), np.asarray(self.r, float)
        top = len(r) - 1
        slope = float(np.min((r[top] - r[:top]) / (z[top] - z[:top]))) if top else 0.0
        return float(z[top]), float(r[top]), slope

    def inner(self) -> tuple[np.ndarray, np.ndarray]:
        """Knots of the inner wall, from ``base`` to the rim."""
        z, r = np.asarray(self.z, F32), np.asarray(self.r, F32)
        base = F32(self.base)
        above = z > base  # in float32: a knot at the base (a funnel's stem top) makes no empty piece
        inner_z = np.concatenate([[base], z[above]]).astype(F32)
        inner_r = np.concatenate([[np.interp(self.base, z, r)], r[above]]) - self.wall
        return inner_z, np.maximum(inner_r, 1e-3).astype(F32)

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
    z, r = np.asarray(profile.z, F32), np.asarray(profile.r, F32)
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
    if profile.bottom:
        caps.append(_disc_hit(o, d, 0.0, 0.0, float(r[0])))
    walls = np.concatenate(pieces)  # (J, N): every frustum segment, outer then inner
    slope = np.concatenate(slopes)[:, 0]
    candidates = np.concatenate([walls, np.stack(caps)])
    which = candidates.argmin(axis=0)
    columns = np.arange(d.shape[1])
    t = candidates[which, columns]
    tf = np.where(np.isfinite(t), t, 0)
    x, y = o[0] + tf * d[0], o[1] + tf * d[1]
    on_wall = which < len(walls)
    rho = np.sqrt(x * x + y * y)
    k = slope[np.minimum(which, len(walls) - 1)]
    normal = np.stack([x, y, -k * rho])
    normal = np.where(on_wall[None], normal, np.array([[0.0], [0.0], [1.0]], F32))
    normal /= np.linalg.norm(normal, axis=0) + 1e-12
    normal *= -np.sign((normal * d).sum(axis=0) + 1e-12)
    return t.astype(F32), normal.astype(F32)


LATHE_KINDS = ("bottle", "wine_glass", "tumbler", "flask", "bowl", "jar", "dish", "tube", "funnel", "round_flask")
"""Profiles :func:`lathe_profile` draws; ``dish`` (a Petri dish, open or with its lid), ``tube`` (a test
tube, pipette or syringe barrel), ``funnel`` (a lab funnel: a cone on a narrow stem) and ``round_flask`` (a
round-bottom flask: a bulb on a neck) are the labware; tubes, funnels and round flasks have a closed bottom, so
they can lie on their side."""


def lathe_profile(rng: np.random.Generator, kinds: Sequence[str] = LATHE_KINDS) -> LatheProfile:
    """A random glass / bottle / bowl / labware profile (metres), of one of ``kinds``."""
    kind = kinds[rng.integers(len(kinds))]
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
    if kind == "dish":
        radius, height = rng.uniform(0.03, 0.055), rng.uniform(0.01, 0.02)
        return LatheProfile((0.0, height), (radius, radius), open=bool(rng.random() < 0.5),
                            wall=rng.uniform(0.001, 0.0015), base=rng.uniform(0.001, 0.002))
    if kind == "tube":
        radius, height = rng.uniform(0.005, 0.016), rng.uniform(0.08, 0.2)
        tip = rng.uniform(0.05, 0.3) * height  # rounded test-tube bottom to a pipette's or syringe's taper
        z = (0.0, tip, height)
        r = (rng.uniform(0.15, 0.6) * radius, radius, radius)
        return LatheProfile(z, r, open=bool(rng.random() < 0.6), wall=min(wall, 0.3 * radius), base=tip, bottom=True)
    if kind == "funnel":  # a 50-75 degree cone (lab funnels: 60) on a stem 0.4-1.2 times its height
        mouth, stem = rng.uniform(0.03, 0.06), rng.uniform(0.003, 0.007)
        cone = (mouth - stem) / np.tan(np.radians(rng.uniform(25.0, 37.5)))
        stem_length = rng.uniform(0.4, 1.2) * cone
        z = (0.0, stem_length, stem_length + cone)
        return LatheProfile(z, (stem, stem, mouth), open=True, wall=min(wall, 0.5 * stem), base=stem_length,
                            bottom=True)
    if kind == "round_flask":  # a bulb of radius 3-6 cm, flattened below, on a neck 0.8-1.6 radii long
        radius = rng.uniform(0.03, 0.06)
        neck = rng.uniform(0.2, 0.35) * radius
        # the bulb's profile from a flat spot at 0.25 rad to where it meets the neck, in 8 frusta
        angles = np.linspace(0.25, np.pi - np.arcsin(neck / radius), 9)
        bulb_z = radius * (np.cos(angles[0]) - np.cos(angles))
        z = (*bulb_z, bulb_z[-1] + rng.uniform(0.8, 1.6) * radius)
        r = (*(radius * np.sin(angles[:-1])), neck, neck)
        return LatheProfile(tuple(float(v) for v in z), tuple(float(v) for v in r), open=True,
                            wall=min(wall, 0.5 * neck), base=float(bulb_z[1]) * 0.5, bottom=True)
    height = rng.uniform(0.08, 0.18)
    z = (0.0, 0.85 * height, 0.9 * height, height)
    r = (radius, radius, 0.82 * radius, 0.82 * radius)
    return LatheProfile(z, r)


def intersect_shape(shape: str, size: tuple[float, ...], profile: LatheProfile | None, o: np.ndarray, d: np.ndarray):
    """Nearest hit of rays ``o + t d`` (local frame) with ``shape`` of ``size`` (see
    :class:`~htmnet.data.synthetic.scene.TabletopObject`): ``t`` (N,) and normals (3, N)."""
    if shape == "box":
        return _intersect_box(o, d, *size)
    if shape == "cylinder":
        return _intersect_cylinder(o, d, *size)
    if shape == "sphere":
        return _intersect_sphere(o, d, *size)
    if shape == "cone":
        return _intersect_cone(o, d, *size)
    return _intersect_lathe(o, d, profile)
