"""The path-traced colour renderer (data.colour_renderer=pathtraced): its scene conversion against
the ray caster, the meshes of revolution, the denoising, the cache and the dataset option."""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from htmnet.core.errors import ArgumentError, UserInputError
from htmnet.data.synthetic import SyntheticTabletopDataset
from htmnet.data.synthetic.casting import camera_rays, cast_scene
from htmnet.data.synthetic.geometry import LatheProfile
from htmnet.data.synthetic.scene import TabletopObject

pytest.importorskip("mitsuba", reason="the path tracer needs Mitsuba 3 (pip install 'htmnet[pathtracing]')")
pathtracing = pytest.importorskip("htmnet.data.synthetic.pathtracing")

OPTIONS = {"max_objects": 6, "transparent_prob": 0.5, "specular_prob": 0.2, "side_wall_prob": 0.5,
           "shape_weights": (1, 1, 1, 1, 6), "lidar_prob": 0.3}


def _object(shape: str, size, profile=None) -> TabletopObject:
    return TabletopObject(shape, size, np.zeros(3, np.float32), np.eye(3, dtype=np.float32), "transparent",
                          np.ones(3, np.float32), 500.0, 0.05, 0.1, profile=profile)


def _volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Signed volume of a closed triangle mesh (divergence theorem): > 0 when wound outward."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6)


def _pappus(points: np.ndarray) -> float:
    """Volume of the solid a closed (r, z) polygon sweeps about the z axis: 2 pi * area * centroid radius."""
    r, z = points[:, 0], points[:, 1]
    r1, z1 = np.roll(r, -1), np.roll(z, -1)
    cross = r * z1 - r1 * z
    area = cross.sum() / 2
    centroid_r = ((r + r1) * cross).sum() / (6 * area)
    return 2 * math.pi * area * centroid_r


@pytest.mark.parametrize("obj", [
    _object("cylinder", (0.04, 0.1)),
    _object("cone", (0.05, 0.12)),
    _object("lathe", (0.05, 0.15), LatheProfile((0.0, 0.01, 0.1, 0.15), (0.047, 0.05, 0.015, 0.015), open=True,
                                                wall=0.003, base=0.006)),
    _object("lathe", (0.04, 0.12), LatheProfile((0.0, 0.1, 0.11, 0.12), (0.04, 0.04, 0.033, 0.033))),
])
def test_revolved_meshes_bound_the_solid_with_outward_faces(obj):
    steps = 64
    points = pathtracing.solid_profile(obj)
    vertices, normals, faces = pathtracing.revolve(points, steps)
    polygon = steps * math.sin(2 * math.pi / steps) / (2 * math.pi)  # a 64-gon's area over its circle's
    assert _volume(vertices, faces) == pytest.approx(_pappus(points) * polygon, rel=1e-6)
    # vertex normals point out of the solid: along the face normals of the faces they belong to
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    face_normals = np.cross(b - a, c - a)
    big = np.linalg.norm(face_normals, axis=1) > 1e-12
    assert (np.einsum("ij,ij->i", face_normals[big], normals[faces[big, 0]]) > 0).all()


def test_an_open_vessel_is_its_wall_only():
    """A hollow beaker's glass is its wall and bottom: much less than the solid of its outline."""
    profile = LatheProfile((0.0, 0.1), (0.04, 0.04), open=True, wall=0.002, base=0.004)
    vertices, _, faces = pathtracing.revolve(pathtracing.solid_profile(_object("lathe", (0.04, 0.1), profile)), 256)
    wall = math.pi * (0.04 ** 2 - 0.038 ** 2) * (0.1 - 0.004) + math.pi * 0.04 ** 2 * 0.004
    assert _volume(vertices, faces) == pytest.approx(wall, rel=2e-3)


def _crossings(obj: TabletopObject, height: float) -> list[tuple[float, float]]:
    """``(x, n_x)`` of each surface of ``obj``'s Mitsuba shapes that a ray along x through its axis
    at ``height`` crosses, in order: where, and which way the surface faces."""
    mi = pathtracing._mitsuba()
    scene = mi.load_dict({"type": "scene", **pathtracing._object_shapes(mi, obj, "object", np.eye(4))})
    ray, hits = mi.Ray3f(mi.Point3f(-1.0, 0.0, height), mi.Vector3f(1.0, 0.0, 0.0)), []
    for _ in range(8):
        hit = scene.ray_intersect(ray)
        if not hit.is_valid():
            break
        hits.append((float(hit.p[0]), float(hit.n[0])))
        ray = hit.spawn_ray(ray.d)
    return hits


CAPPED_BOTTLE = LatheProfile((0.0, 0.1, 0.11, 0.12), (0.04, 0.04, 0.033, 0.033), wall=0.003)


@pytest.mark.parametrize("obj, outer, inner", [
    (_object("sphere", (0.04,)), 0.04, 0.04 - pathtracing.PRIMITIVE_WALL_M),
    (_object("box", (0.03, 0.02, 0.1)), 0.03, 0.03 - pathtracing.PRIMITIVE_WALL_M),
    (_object("cylinder", (0.04, 0.1)), 0.04, 0.04 - pathtracing.PRIMITIVE_WALL_M),
    (_object("lathe", (0.04, 0.12), CAPPED_BOTTLE), 0.04, 0.037),
])
def test_clear_objects_are_shells_round_their_air(obj, outer, inner):
    """A clear capped bottle, box, cylinder or sphere is glass only in its wall: a ray through it
    enters the glass, leaves it into the cavity (whose surface faces the air inside), enters it
    again and leaves it, so Mitsuba's dielectric has glass on the wall's side of each surface."""
    height = 0.04 if obj.shape == "sphere" else 0.03
    hits = _crossings(obj, height)
    np.testing.assert_allclose([x for x, _ in hits], [-outer, -inner, inner, outer], atol=2e-4)
    # the outline faces out of the object, the cavity's surface into the cavity (towards the axis)
    np.testing.assert_allclose([n for _, n in hits], [-1, 1, -1, 1], atol=0.01)  # a 48-sided mesh's facets
    opaque = TabletopObject(**{**obj.__dict__, "material": "diffuse"})
    assert [round(x, 3) for x, _ in _crossings(opaque, height)] == [round(-outer, 3), round(outer, 3)]


def test_shell_meshes_hold_the_glass_of_their_wall():
    """Volumes: a capped bottle's glass is its outline less its cavity (the outline's radius less
    the wall, a wall above its bottom and below its cap); a box's its outside less its inside."""
    profile = CAPPED_BOTTLE
    vertices, _, faces = pathtracing.revolve(pathtracing.glass_profile(_object("lathe", (0.04, 0.12), profile)), 256)
    outline = pathtracing.solid_profile(_object("lathe", (0.04, 0.12), profile))
    cavity_z = np.array([0.003, 0.1, 0.11, 0.117])
    cavity = np.array([(0.0, 0.003), *zip(np.interp(cavity_z, profile.z, profile.r) - 0.003, cavity_z), (0.0, 0.117)])
    polygon = 256 * math.sin(2 * math.pi / 256) / (2 * math.pi)
    assert _volume(vertices, faces) == pytest.approx((_pappus(outline) - _pappus(cavity)) * polygon, rel=1e-6)
    vertices, normals, faces = pathtracing.box_mesh((0.03, 0.02, 0.05), 0.002)
    assert _volume(vertices, faces) == pytest.approx(8 * (0.03 * 0.02 * 0.05 - 0.028 * 0.018 * 0.048), rel=1e-9)
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    assert (np.einsum("ij,ij->i", np.cross(b - a, c - a), normals[faces[:, 0]]) > 0).all()
    open_vessel = _object("lathe", (0.04, 0.1), LatheProfile((0.0, 0.1), (0.04, 0.04), open=True, wall=0.002,
                                                             base=0.004))
    np.testing.assert_array_equal(pathtracing.glass_profile(open_vessel), pathtracing.solid_profile(open_vessel))


def test_haze_is_the_share_of_the_light_its_walls_scatter():
    """The path tracer scatters a clear object's haze as the raster path does, once through the
    object: each of the four surfaces a ray crosses scatters ``w`` with ``1 - (1 - w)^4 = haze``
    (its tint, too, a fourth root a surface). A box of haze 0.4 before a black background, in a
    room of uniform light, shows that light scattered where a clear one shows only its reflections."""
    import dataclasses

    clear = dataclasses.replace(_object("box", (0.05, 0.05, 0.1)), colour=np.full(3, 0.81, np.float32))
    hazy = dataclasses.replace(clear, haze=0.4)
    assert pathtracing.material(clear)["type"] == "dielectric"
    np.testing.assert_allclose(pathtracing.material(clear)["specular_transmittance"]["value"], [0.81 ** 0.25] * 3)
    weight = pathtracing.material(hazy)["weight"]
    assert 1 - (1 - weight) ** 4 == pytest.approx(0.4)
    mi = pathtracing._mitsuba()

    def radiance(obj) -> float:
        scene = mi.load_dict({
            "type": "scene", "integrator": {"type": "path", "max_depth": 12},
            "sensor": {"type": "perspective", "fov": 10.0,
                       "to_world": mi.ScalarTransform4f().look_at(origin=[0, -1, 0.05], target=[0, 0, 0.05],
                                                                  up=[0, 0, 1]),
                       "film": {"type": "hdrfilm", "width": 8, "height": 8}, "sampler": {"type": "independent",
                                                                                        "sample_count": 64}},
            "room": {"type": "constant", "radiance": {"type": "rgb", "value": 1.0}},
            "backdrop": {"type": "rectangle", "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.0}},
                         "to_world": mi.ScalarTransform4f().translate([0, 0.5, 0]).rotate([1, 0, 0], 90).scale(2)},
            **pathtracing._object_shapes(mi, obj, "object", np.eye(4)),
        })
        return float(np.array(mi.render(scene))[2:6, 2:6].mean())  # the middle of the box's face

    seen_clear, seen_hazy = radiance(clear), radiance(hazy)
    assert seen_clear < 0.2  # the room mirrored by its faces (about 0.12)
    assert seen_hazy > 2 * seen_clear  # and the room's light its walls scatter (about 0.28)


def _scene_and_geometry(index: int, size=(48, 64)):
    dataset = SyntheticTabletopDataset(8, image_size=size, split="train", seed=3, **OPTIONS)
    scene = dataset.scene(index)
    return scene, cast_scene(scene, camera_rays(scene.intrinsics, *scene.image_size))


@pytest.mark.parametrize("index", [0, 1, 2])
def test_the_path_tracer_sees_the_ray_casters_geometry(index):
    """Camera (intrinsics with fx != fy and an off-centre principal point), table, walls and
    objects: the depth of what the path tracer's camera rays hit is the ray caster's depth."""
    import mitsuba as mi

    scene, geometry = _scene_and_geometry(index)
    loaded = pathtracing.mitsuba_scene(scene, geometry, 4, 0, {"type": "aov", "aovs": "p:position"}, "box")
    depth = np.array(mi.render(loaded), np.float32)[..., 2]
    seen = np.isfinite(geometry.depth_front) & (geometry.depth_front < 20)
    error = np.abs(depth - geometry.depth_front)[seen]
    assert np.median(error) < 1e-3
    assert (error < 0.01).mean() > 0.94  # the rest: pixels astride an outline, averaged by the path tracer


def test_sun_is_mirrored_to_the_cameras_side_of_the_walls():
    scene, _ = _scene_and_geometry(0)
    forward, right, up = scene.table_forward, scene.table_right, scene.table_up
    beyond = (0.3 * forward + 0.2 * right + 0.9 * up).astype(np.float32)
    walled = scene.__class__(**{**scene.__dict__, "light_direction": beyond, "side_wall_a": 0.3})
    sun = pathtracing.sun_direction(walled)
    np.testing.assert_allclose([sun @ forward, sun @ right, sun @ up], [-0.3, -0.2, 0.9], atol=1e-6)
    open_room = scene.__class__(**{**scene.__dict__, "light_direction": -beyond * np.array([1, 1, -1], np.float32)})
    np.testing.assert_allclose(pathtracing.sun_direction(open_room), open_room.light_direction, atol=1e-7)


def test_environment_lights_the_table_with_the_ambient_share(monkeypatch):
    """A room of constant radiance L lights a plane with pi * L: scaled to ``ambient`` of the light,
    the map is ``ambient * mean(light colour)`` everywhere."""
    scene, _ = _scene_and_geometry(0)
    monkeypatch.setattr(pathtracing, "room_radiance",
                        lambda scene, directions: np.full(directions.shape, 3.0, np.float32))
    environment = pathtracing.environment_map(scene, np.eye(4))
    expected = scene.ambient * float(scene.light_colour.mean())
    np.testing.assert_allclose(environment, expected, rtol=2e-3)


def test_denoising_keeps_texture_and_drops_fireflies():
    rng = np.random.default_rng(0)
    albedo = rng.uniform(0.2, 0.9, (16, 16, 3)).astype(np.float32)
    image = albedo * np.float32(0.7)
    noisy = image.copy()
    noisy[5, 7] += 40.0  # a firefly on the table
    noisy[12, 3] *= 6.0
    opaque = np.ones((16, 16), bool)
    np.testing.assert_allclose(pathtracing.smooth_lighting(noisy, albedo, opaque), image, rtol=1e-6)
    flat = np.full((9, 9, 3), 0.5, np.float32)
    flat[4, 4] = 50.0
    suppressed = pathtracing.suppress_fireflies(flat)
    assert suppressed[4, 4].max() < 1.1  # at most 2x its neighbourhood's median and the floor
    np.testing.assert_array_equal(np.delete(suppressed.reshape(81, 3), 40, axis=0), 0.5)


def test_pathtraced_samples_keep_the_raster_depth_maps_and_cache_their_images(tmp_path: Path, monkeypatch):
    kwargs = {"image_size": (24, 32), "split": "val", "seed": 5, **OPTIONS}
    raster = SyntheticTabletopDataset(2, **kwargs)[1]
    traced_dataset = SyntheticTabletopDataset(2, colour_renderer="pathtraced", samples_per_pixel=4,
                                              colour_cache=tmp_path, **kwargs)
    traced = traced_dataset[1]
    for key in ("depth", "depth_gt", "mask", "loss_mask"):
        assert np.array_equal(np.asarray(traced[key]), np.asarray(raster[key])), key
    rgb = np.asarray(traced["rgb"])
    assert rgb.shape == (3, 24, 32) and np.isfinite(rgb).all() and 0 <= rgb.min() and rgb.max() <= 1
    assert np.abs(rgb - np.asarray(raster["rgb"])).mean() > 0.01
    cached = sorted(tmp_path.glob("*.npy"))
    assert len(cached) == 1 and np.load(cached[0]).shape == (3, 24, 32)

    def no_tracing(*args, **kwargs):
        raise AssertionError("rendered again although cached")

    monkeypatch.setattr(pathtracing, "path_traced_radiance", no_tracing)
    again = traced_dataset[1]
    np.testing.assert_allclose(np.asarray(again["rgb"]), rgb, atol=2e-2)  # float16 radiance, then the camera
    monkeypatch.undo()
    cached[0].write_bytes(b"torn")  # a file cut short by a killed process is traced again and replaced
    traced_dataset[1]
    assert np.load(cached[0]).shape == (3, 24, 32)


def test_bad_renderer_settings_name_the_key(monkeypatch):
    with pytest.raises(ArgumentError, match="colour_renderer"):
        SyntheticTabletopDataset(2, colour_renderer="raytraced")
    with pytest.raises(UserInputError, match="samples_per_pixel"):
        SyntheticTabletopDataset(2, colour_renderer="pathtraced", samples_per_pixel=0)
    monkeypatch.setitem(sys.modules, "mitsuba", None)
    scene, geometry = _scene_and_geometry(0, (16, 16))
    with pytest.raises(UserInputError, match=r"htmnet\[pathtracing\]"):
        pathtracing.path_traced_radiance(scene, geometry, 1)


def test_pathtraced_share_mixes_the_two_renderers_sample_by_sample(tmp_path: Path):
    from htmnet.data.synthetic.shading import shade

    kwargs = {"image_size": (16, 24), "split": "train", "seed": 2, **OPTIONS}
    half = SyntheticTabletopDataset(400, colour_renderer="pathtraced", pathtraced_share=0.5, colour_cache=tmp_path,
                                    **kwargs)
    traced = [index for index in range(400) if half.colour_of(index) is not shade]
    assert 170 < len(traced) < 230
    assert traced == [index for index in range(400) if half.colour_of(index) is not shade]  # fixed per index
    raster_index = next(index for index in range(400) if index not in traced)
    raster = SyntheticTabletopDataset(400, **kwargs)[raster_index]
    assert np.array_equal(np.asarray(half[raster_index]["rgb"]), np.asarray(raster["rgb"]))
    assert not list(tmp_path.glob("*.npy"))  # a raster sample traces nothing
    with pytest.raises(ArgumentError, match="pathtraced_share"):
        SyntheticTabletopDataset(2, colour_renderer="pathtraced", pathtraced_share=1.5)
