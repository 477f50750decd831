"""The built-in synthetic tabletop dataset: determinism, sample contract, sensor model, geometry."""
from __future__ import annotations

import dataclasses
import pickle

import cv2
import numpy as np
import pytest
import torch

from htmnet.data.sample import SAMPLE_KEYS
from htmnet.data.synthetic import (
    SHAPES,
    LatheProfile,
    SyntheticDataModule,
    SyntheticTabletopDataset,
    TabletopObject,
    render_sample,
)
from htmnet.data.synthetic.casting import camera_rays, cast_back_walls, cast_scene
from htmnet.data.synthetic.geometry import LATHE_KINDS, lathe_profile
from htmnet.data.synthetic.multipath import fresnel_reflectance, lidar_glass_depth
from htmnet.data.synthetic.scene import FIRST_OBJECT_ID, FROSTED_HAZE, WALL, Glare
from htmnet.data.synthetic.sensor import sensor_depth
from htmnet.data.synthetic.shading import shade

SIZE = (60, 80)


@pytest.fixture(scope="module")
def test_samples() -> list[dict]:
    dataset = SyntheticTabletopDataset(24, SIZE, split="test", seed=0)
    return [dataset[i] for i in range(len(dataset))]


def _tensors_equal(a: dict, b: dict) -> bool:
    return all(torch.equal(a[k], b[k]) for k in SAMPLE_KEYS if k != "name")


def test_same_seed_split_and_index_give_identical_arrays():
    first = SyntheticTabletopDataset(10, SIZE, split="train", seed=3)[7]
    again = SyntheticTabletopDataset(10, SIZE, split="train", seed=3)[7]
    assert _tensors_equal(first, again)
    assert first["name"] == again["name"] == "synthetic-train-000007"


@pytest.mark.parametrize("other", [dict(index=8), dict(split="val"), dict(seed=4)])
def test_index_split_or_seed_change_the_scene(other):
    base = dict(index=7, split="train", seed=3)
    changed = {**base, **other}
    a = SyntheticTabletopDataset(10, SIZE, split=base["split"], seed=base["seed"])[base["index"]]
    b = SyntheticTabletopDataset(10, SIZE, split=changed["split"], seed=changed["seed"])[changed["index"]]
    assert not torch.equal(a["depth_gt"], b["depth_gt"])
    assert not torch.equal(a["rgb"], b["rgb"])


def test_splits_share_no_sample():
    fingerprints = {}
    for split in ("train", "val", "test"):
        dataset = SyntheticTabletopDataset(12, (24, 32), split=split)
        fingerprints[split] = {dataset[i]["depth_gt"].numpy().tobytes() for i in range(12)}
        assert len(fingerprints[split]) == 12
    assert not fingerprints["train"] & fingerprints["val"]
    assert not fingerprints["train"] & fingerprints["test"]
    assert not fingerprints["val"] & fingerprints["test"]


def test_sample_keys_shapes_dtypes_and_ranges(test_samples):
    height, width = SIZE
    for index, sample in enumerate(test_samples):
        assert set(sample) == set(SAMPLE_KEYS)
        assert sample["rgb"].shape == (3, height, width) and sample["rgb"].dtype == torch.float32
        for key in ("depth", "depth_gt"):
            depth = sample[key]
            assert depth.shape == (1, height, width) and depth.dtype == torch.float32
            valid = depth[depth > 0]
            assert valid.min() >= 0.3 and valid.max() <= 1.5
            assert (depth >= 0).all()
        for key in ("mask", "loss_mask"):
            assert sample[key].shape == (1, height, width) and sample[key].dtype == torch.bool
        assert sample["intrinsics"].shape == (3, 3) and sample["intrinsics"].dtype == torch.float32
        assert 0 <= sample["rgb"].min() and sample["rgb"].max() <= 1
        assert sample["rgb"].std() > 0.02
        assert torch.equal(sample["loss_mask"], sample["mask"] & (sample["depth_gt"] > 0))
        assert sample["name"] == f"synthetic-test-{index:06d}"
        assert (sample["depth_gt"] > 0).float().mean() > 0.5


def test_most_samples_have_transparent_or_specular_pixels(test_samples):
    with_mask = [s["loss_mask"].any().item() for s in test_samples]
    assert sum(with_mask) >= 0.8 * len(with_mask)


def test_raw_depth_on_the_mask_is_missing_or_reads_behind_the_surface(test_samples):
    raw = torch.cat([s["depth"][s["loss_mask"]] for s in test_samples])
    gt = torch.cat([s["depth_gt"][s["loss_mask"]] for s in test_samples])
    missing = raw == 0
    behind = (raw - gt) > 0.005
    assert (missing | behind).float().mean() > 0.8
    assert missing.float().mean() > 0.2
    assert behind.float().mean() > 0.2
    # The reading lies behind the object, never in front of it (beyond the noise).
    assert ((raw - gt)[~missing] > -0.01).all()


def _object_readings(dataset, index):
    """Per non-diffuse object of a scene: (object, missing share, mean read-through fraction)."""
    sample, scene = dataset[index], dataset.scene(index)
    height, width = dataset.image_size
    geometry = cast_scene(scene, camera_rays(scene.intrinsics, height, width))
    depth_opaque, depth_front, ids_front = geometry.depth_opaque, geometry.depth_front, geometry.ids_front
    raw = sample["depth"][0].numpy()
    rows = []
    for k, obj in enumerate(scene.objects):
        pixels = (ids_front == 4 + k) & (depth_front < depth_opaque) & np.isfinite(depth_opaque)
        if obj.material == "diffuse" or pixels.sum() < 30:
            continue
        read = pixels & (raw > 0)
        gap = depth_opaque[read] - depth_front[read]
        deep = gap > 0.03  # enough room behind the surface to measure the fraction over the noise
        fraction = np.mean((raw[read][deep] - depth_front[read][deep]) / gap[deep]) if deep.sum() > 10 else np.nan
        rows.append((obj, 1 - read.sum() / pixels.sum(), fraction))
    return rows


@pytest.mark.parametrize("lidar_prob", [0.0, 1.0])
def test_glass_failure_modes_occur_at_their_configured_rates(lidar_prob):
    dataset = SyntheticTabletopDataset(30, (96, 128), split="val", lidar_prob=lidar_prob, transparent_prob=1.0,
                                       specular_prob=0.0)
    rows = [row for index in range(30) for row in _object_readings(dataset, index)]
    assert all(dataset.scene(i).sensor == ("lidar" if lidar_prob else "stereo") for i in range(30))
    configured = np.array([obj.missing_fraction for obj, _, _ in rows])
    missing = np.array([share for _, share, _ in rows])
    # Missing readings: the configured share per object (a smooth field thresholded at it),
    # plus the few edge / blob holes every surface gets.
    assert len(rows) > 40
    assert configured.max() <= (0.15 if lidar_prob else 0.9)
    assert abs(np.mean(missing - configured)) < 0.08
    if not lidar_prob:  # the stereo shares span 0.1-0.9: each object follows its own
        assert np.corrcoef(configured, missing)[0, 1] > 0.6
    if lidar_prob:  # a lidar reads the mix of its returns (test_lidar_reads_glass_as_the_mix_of_its_returns)
        return
    # Read-through: the sensor reads the configured fraction of the way to the surface behind.
    through = np.array([(obj.read_through, fraction) for obj, _, fraction in rows if np.isfinite(fraction)])
    assert len(through) > 20
    assert abs(np.mean(through[:, 1] - through[:, 0])) < 0.08
    assert np.corrcoef(through[:, 0], through[:, 1])[0, 1] > 0.6



def test_mildly_transparent_objects_are_read_on_most_pixels_a_few_centimetres_behind():
    dataset = SyntheticTabletopDataset(20, (96, 128), split="val", lidar_prob=0.0, transparent_prob=1.0,
                                       specular_prob=0.0, mild_transparent_prob=1.0)
    rows = []
    for index in range(20):
        sample, scene = dataset[index], dataset.scene(index)
        depth_opaque, _, _, depth_front, ids_front, _, _, _ = cast_scene(scene, camera_rays(scene.intrinsics, 96, 128))
        raw = sample["depth"][0].numpy()
        for k, obj in enumerate(scene.objects):
            read = (ids_front == 4 + k) & (depth_opaque - depth_front > 0.05) & (raw > 0)  # room behind the surface
            if read.sum() >= 30:
                rows.append((obj.read_behind_m, obj.missing_fraction, np.median(raw[read] - depth_front[read])))
    behind, missing, offset = np.array(rows).T
    assert len(rows) > 20 and 0.005 <= behind.min() and behind.max() <= 0.03 and missing.max() <= 0.6
    # each object is read its own few millimetres to centimetres behind, not a share of the gap
    assert abs(np.mean(offset - behind)) < 0.004 and np.corrcoef(behind, offset)[0, 1] > 0.6
    default = SyntheticTabletopDataset(1, (96, 128), split="val", transparent_prob=1.0, specular_prob=0.0)
    assert all(obj.read_behind_m == 0.0 for obj in default.scene(0).objects)


def test_lidar_multipath_mix_by_hand():
    # A solid glass plate seen head-on at 1.00 m, its back face at 1.05 m, a table at 1.30 m:
    # n = 1.5 gives R = 0.04 at normal incidence; the glint returns in full (cos 0 = 1).
    common = dict(refractive_index=1.5, shininess=100.0, backscatter=0.01, absorption=2.0, infrared_albedo=0.5)
    one = np.ones(1)
    reading = lidar_glass_depth(1.0 * one, one, 1.05 * one, one, 1.3 * one, one, wall=0.0, **common)
    a_front = 0.04 + 0.01
    to_back = 0.96 * np.exp(-2.0 * 0.05)                      # one interface, 5 cm of glass
    a_back = to_back**2 * 0.05 / 1.05**2
    a_behind = (to_back * 0.96) ** 2 * 0.5 / 1.3**2
    expected = (a_front * 1.0 + a_back * 1.05 + a_behind * 1.3) / (a_front + a_back + a_behind)
    assert reading[0] == pytest.approx(expected, rel=1e-6)
    assert 1.2 < expected < 1.25                               # ~23 cm behind: mostly the table
    # A hollow vessel (2 mm walls): two interfaces per wall, 2 mm of glass each way.
    hollow = lidar_glass_depth(1.0 * one, one, 1.05 * one, one, 1.3 * one, one, wall=0.002, **common)
    to_back = 0.96**2 * np.exp(-2.0 * 0.002)
    a_back = to_back**2 * 0.05 / 1.05**2
    a_behind = (to_back * 0.96**2 * np.exp(-2.0 * 0.002)) ** 2 * 0.5 / 1.3**2
    expected = (a_front * 1.0 + a_back * 1.05 + a_behind * 1.3) / (a_front + a_back + a_behind)
    assert hollow[0] == pytest.approx(expected, rel=1e-6)
    # Frosted glass (back-scatter 0.5) reads near its surface; nothing behind: the glass alone.
    frosted = lidar_glass_depth(
        1.0 * one, one, 1.05 * one, one, 1.3 * one, one, wall=0.0, **{**common, "backscatter": 0.5}
    )
    assert 1.0 < frosted[0] < 1.1
    alone = lidar_glass_depth(1.0 * one, one, np.inf * one, one, np.inf * one, one, wall=0.0, **common)
    assert alone[0] == pytest.approx(1.0)
    # Schlick: 4% head-on, all of it at grazing incidence.
    assert fresnel_reflectance(np.array([1.0, 0.0]), 1.5) == pytest.approx([0.04, 1.0])


def test_back_walls_of_spheres_match_the_closed_form_far_intersection():
    dataset = SyntheticTabletopDataset(4, SIZE, split="train", min_objects=1, max_objects=1, shapes=["sphere"],
                                       transparent_prob=1.0, specular_prob=0.0)
    for index in range(4):
        scene = dataset.scene(index)
        (sphere,) = scene.objects
        radius = sphere.size[0]
        centre = (sphere.origin + radius * scene.table_up).astype(np.float64)
        rays = camera_rays(scene.intrinsics, *SIZE)
        geometry = cast_scene(scene, rays)
        depth_opaque, depth_front, ids_front = geometry.depth_opaque, geometry.depth_front, geometry.ids_front
        depth_back, normals_back = cast_back_walls(scene, rays, depth_front, ids_front, depth_opaque)
        flat = rays.reshape(3, -1).T.astype(np.float64)
        along, square = flat @ centre, (flat**2).sum(-1)
        far = ((along + np.sqrt(np.maximum(along**2 - square * (centre @ centre - radius**2), 0))) / square).reshape(
            SIZE
        )
        found = np.isfinite(depth_back)
        # the ray leaves the sphere before the table wherever the far root lies above it
        assert found.sum() > 10
        assert np.abs(depth_back[found] - far[found]).max() < 2e-4
        assert (far[~found & (ids_front == 4)] >= depth_opaque[~found & (ids_front == 4)] - 2e-4).all()
        # the exit normal is the sphere's radial direction there
        points = rays[:, found].T * depth_back[found][:, None]
        radial = (points - centre) / radius
        assert np.abs(np.abs((radial * normals_back[:, found].T).sum(-1)) - 1).max() < 1e-3


def test_lidar_reads_glass_as_the_mix_of_its_returns():
    dataset = SyntheticTabletopDataset(30, (48, 64), split="val", lidar_prob=1.0, transparent_prob=1.0,
                                       specular_prob=0.0, camera_distance=(0.6, 1.2))
    offsets, gaps, scatter, fractions = [], [], [], []
    for index in range(30):
        sample, scene = dataset[index], dataset.scene(index)
        geometry = cast_scene(scene, camera_rays(scene.intrinsics, 48, 64))
        depth_opaque, depth_front, ids_front = geometry.depth_opaque, geometry.depth_front, geometry.ids_front
        raw = sample["depth"][0].numpy()
        for k, obj in enumerate(scene.objects):
            read = (ids_front == 4 + k) & (depth_front < depth_opaque) & np.isfinite(depth_opaque) & (raw > 0)
            if read.sum() < 10:
                continue
            offset, gap = raw[read] - depth_front[read], depth_opaque[read] - depth_front[read]
            offsets.append(offset)
            gaps.append(gap)
            scatter.append(obj.backscatter)
            fractions.append(np.median(offset / np.maximum(gap, 1e-3)))
    offsets, gaps = np.concatenate(offsets), np.concatenate(gaps)
    noise = 0.02  # 5 mm at 1 m, 1.2 m + quantisation: 4 sigma
    # between the glass and the surface behind, never in front of the glass
    assert (offsets > -noise).all() and (offsets < gaps + noise).all()
    # mostly well behind the surface (the L515 frame: 88% > 1 cm), median a few centimetres
    assert (offsets > 0.01).mean() > 0.75
    assert 0.02 < np.median(offsets) < 0.12
    # the more the glass scatters back, the nearer its surface the reading
    assert len(scatter) > 20
    assert np.corrcoef(np.log(scatter), fractions)[0, 1] < -0.5


def _glass_and_ring_colour(rgb: np.ndarray, mask: np.ndarray):
    """Mean (grey, saturation) on ``mask`` and on a 2-pixel ring around it, 0-255."""
    image = (np.clip(rgb.transpose(1, 2, 0), 0, 1) * 255).astype(np.uint8)
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(float)
    saturation = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)[..., 1].astype(float)
    ring = cv2.dilate(mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool) & ~mask
    return (grey[mask].mean(), saturation[mask].mean()), (grey[ring].mean(), saturation[ring].mean())


def test_glass_reads_lighter_and_greyer_than_its_surroundings():
    # every shared real frame: grey +13 to +59, saturation -32 to -107 (scripts/sensor_statistics.py)
    dataset = SyntheticTabletopDataset(24, SIZE, split="val", transparent_prob=1.0, specular_prob=0.0)
    lighter, greyer = [], []
    for index in range(len(dataset)):
        sample = dataset[index]
        mask = sample["mask"][0].numpy()
        if mask.sum() < 20:
            continue
        (grey, saturation), (ring_grey, ring_saturation) = _glass_and_ring_colour(sample["rgb"].numpy(), mask)
        lighter.append(grey - ring_grey)
        greyer.append(ring_saturation - saturation)
    # (the generator before the glass appearance: -23 and -2, no scene's glass lighter than its ring)
    assert len(lighter) > 15
    assert np.mean(lighter) > 0 and np.mean(np.array(lighter) > 0) > 0.5 and np.mean(greyer) > 5


def test_edge_contrast_is_the_ratio_of_gradients_at_any_width():
    from scripts.sensor_statistics import edge_contrast

    x = np.arange(160, dtype=np.float64)
    grey = np.where(np.arange(100)[:, None] < 50, 0.5 * x, 0.2 * x)  # two ramps, 0.5 and 0.2 grey levels a pixel
    obj = np.zeros((100, 160), bool)
    ring = obj.copy()
    obj[10:40] = True
    ring[60:90] = True
    assert edge_contrast(grey, obj, ring, 160) == pytest.approx(2.5, rel=1e-9)
    assert edge_contrast(grey, obj, ring, 80) == pytest.approx(2.5, rel=1e-6)  # both gradients double


def test_haze_and_lamps_lighten_the_glass():
    dataset = SyntheticTabletopDataset(8, SIZE, split="val", transparent_prob=1.0, specular_prob=0.0)
    scene = next(scene for scene in map(dataset.scene, range(8)) if len(scene.objects) >= 2)

    def glass_grey(**changes) -> float:
        objects = tuple(dataclasses.replace(obj, haze=changes.get("haze", obj.haze)) for obj in scene.objects)
        changed = dataclasses.replace(scene, objects=objects, lamp_radiance=changes.get("lamps", scene.lamp_radiance))
        rgb, _, _, mask = render_sample(changed, np.random.default_rng(0), 0.1, 6.0)
        return _glass_and_ring_colour(rgb, mask)[0][0]

    clear, hazy = glass_grey(haze=0.0), glass_grey(haze=0.5)
    assert hazy > clear + 5
    assert glass_grey(haze=0.0, lamps=10.0) > glass_grey(haze=0.0, lamps=1.0) + 2


def test_ground_truth_from_readings_renders_only_the_glass_over_the_reading():
    plain = SyntheticTabletopDataset(4, SIZE, split="val")
    built = SyntheticTabletopDataset(4, SIZE, split="val", gt_from_readings=True)
    for index in range(4):
        a, b = plain[index], built[index]
        assert torch.equal(a["depth"], b["depth"]) and torch.equal(a["mask"], b["mask"])
        read_off = ~b["mask"] & (b["depth"] > 0)
        assert torch.equal(b["depth_gt"][read_off], b["depth"][read_off])
        assert torch.equal(b["depth_gt"][~read_off], a["depth_gt"][~read_off])
        assert read_off.any() and not torch.equal(a["depth_gt"], b["depth_gt"])


def test_sensor_and_shape_shares_follow_the_options():
    dataset = SyntheticTabletopDataset(200, (24, 32), split="train", lidar_prob=0.3,
                                       shapes=["box", "lathe"], shape_weights=[1, 3])
    scenes = [dataset.scene(i) for i in range(200)]
    assert abs(np.mean([s.sensor == "lidar" for s in scenes]) - 0.3) < 0.08
    shapes = [obj.shape for s in scenes for obj in s.objects]
    assert abs(np.mean([shape == "lathe" for shape in shapes]) - 0.75) < 0.06


def test_raw_depth_matches_ground_truth_outside_the_mask(test_samples):
    errors, hole_share = [], []
    for s in test_samples:
        known = ~s["mask"] & (s["depth_gt"] > 0)
        read = known & (s["depth"] > 0)
        errors.append((s["depth"] - s["depth_gt"])[read].abs())
        hole_share.append(1 - read.sum().item() / known.sum().item())
    errors = torch.cat(errors)
    assert errors.median() < 0.003
    assert torch.quantile(errors, 0.99) < 0.02
    assert 0.001 < np.mean(hole_share) < 0.15


@pytest.mark.parametrize("size", [(48, 64), (120, 160)])
def test_intrinsics_fit_the_working_size(size):
    height, width = size
    dataset = SyntheticTabletopDataset(6, size, split="val")
    for index in range(6):
        k = dataset[index]["intrinsics"]
        assert torch.equal(k, torch.from_numpy(dataset.scene(index).intrinsics))
        assert 0.9 * width <= k[0, 0] <= 1.1 * width
        assert abs(k[1, 1] / k[0, 0] - 1) <= 0.02
        assert abs(k[0, 2] - width / 2) <= 0.02 * width and abs(k[1, 2] - height / 2) <= 0.02 * height
        assert k[0, 1] == 0 and k[1, 0] == 0 and torch.equal(k[2], torch.tensor([0.0, 0.0, 1.0]))


def _back_project(depth: np.ndarray, k: np.ndarray) -> np.ndarray:
    v, u = np.mgrid[0 : depth.shape[0], 0 : depth.shape[1]]
    return np.stack([(u - k[0, 2]) * depth / k[0, 0], (v - k[1, 2]) * depth / k[1, 1], depth], axis=-1)


def test_table_points_lie_on_the_scene_plane():
    dataset = SyntheticTabletopDataset(4, SIZE, split="test", min_objects=0, max_objects=0)
    height, width = SIZE
    for index in range(4):
        sample, scene = dataset[index], dataset.scene(index)
        k = sample["intrinsics"].numpy()
        # Bottom half, central columns: always the table top.
        region = (slice(height // 2, height), slice(width // 4, 3 * width // 4))
        gt = sample["depth_gt"][0].numpy()[region]
        points = _back_project(sample["depth_gt"][0].numpy(), k)[region].reshape(-1, 3)
        assert (gt > 0).all()
        centre = points.mean(axis=0)
        _, singular, vt = np.linalg.svd(points - centre, full_matrices=False)
        normal = vt[2]
        assert singular[2] / np.sqrt(len(points)) < 5e-4
        assert abs(normal @ scene.table_up) > 0.9999
        assert abs(abs(normal @ centre) - scene.camera_height) < 1e-3
        raw = _back_project(sample["depth"][0].numpy(), k)[region].reshape(-1, 3)
        raw = raw[raw[:, 2] > 0]
        assert np.sqrt(np.mean(((raw - centre) @ normal) ** 2)) < 0.006


def test_a_side_wall_stands_beside_the_table_and_hides_what_lies_beyond():
    dataset = SyntheticTabletopDataset(6, SIZE, split="test", min_objects=0, max_objects=0, side_wall_prob=1.0)
    walls_seen = 0
    for index in range(len(dataset)):
        sample, scene = dataset[index], dataset.scene(index)
        side = np.sign(scene.side_wall_a)
        assert 0.1 * scene.table_origin[2] <= abs(scene.side_wall_a) <= 0.5 * scene.table_origin[2]
        a_lo, a_hi = scene.table_extent[:2]
        assert a_lo >= scene.side_wall_a if side < 0 else a_hi <= scene.side_wall_a  # the table stops at the wall
        gt = sample["depth_gt"][0].numpy()
        points = _back_project(gt, sample["intrinsics"].numpy())[gt > 0]
        a = (points - scene.table_origin) @ scene.table_right
        assert (side * (a - scene.side_wall_a) < 1e-4).all()  # nothing is seen beyond the wall
        up = (points - scene.table_origin) @ scene.table_up
        on_plane = np.abs(a - scene.side_wall_a) < 1e-4
        assert up[on_plane].min(initial=0) > -scene.floor_drop - 1e-4  # from the floor up
        geometry = cast_scene(scene, camera_rays(scene.intrinsics, *SIZE))
        on_wall = on_plane & (geometry.ids_opaque[gt > 0] == WALL)
        if on_wall.sum() > 20:
            walls_seen += 1
            normals = geometry.normals_opaque[:, gt > 0][:, on_wall]
            np.testing.assert_allclose(normals.T @ scene.table_right, -side, atol=1e-5)  # facing the table
    assert walls_seen >= 4


def test_no_reading_beyond_the_range_limit_and_the_truth_is_kept():
    limit = 0.9
    dataset = SyntheticTabletopDataset(6, SIZE, split="test", depth_min=0.1, depth_max=6.0, range_limit_prob=1.0,
                                       range_limit_m=[limit, limit], camera_distance=[1.0, 1.2], gt_from_readings=True)
    far_pixels = 0
    for index in range(len(dataset)):
        sample = dataset[index]
        assert dataset.scene(index).range_limit_m == limit
        raw, gt = sample["depth"][0].numpy(), sample["depth_gt"][0].numpy()
        assert raw.max() < limit + 0.02  # the reading's noise at 0.9 m, at most a few millimetres
        far = gt > limit + 0.05
        assert (raw[far] == 0).all()
        far_pixels += far.sum()
    assert far_pixels > 0.3 * len(dataset) * SIZE[0] * SIZE[1]  # the truth beyond the limit is kept


def test_glare_radiance_by_hand():
    # 100 px wide, 50 high: pixel centres at ((i + 0.5) / 100, (j + 0.5) / 100) image widths
    strip = Glare(u=0.505, v=0.51, angle=0.0, half_length=0.2, half_width=0.05, peak=3.0)
    falloff = strip.radiance(50, 100)
    assert falloff[25, 50] == pytest.approx(3.0)  # the centre
    assert falloff[25, 30] == pytest.approx(3.0) and falloff[25, 70] == pytest.approx(3.0)  # along the core
    assert falloff[30, 50] == pytest.approx(3.0 * np.exp(-0.5), rel=1e-5)  # 0.05 across: one sigma
    assert falloff[25, 80] == pytest.approx(3.0 * np.exp(-0.5 * (0.1 / 0.05) ** 2), rel=1e-5)  # 0.1 beyond its end
    turned = strip._replace(angle=np.pi / 2).radiance(50, 100)
    assert turned[30, 50] == pytest.approx(3.0) and turned[25, 55] == pytest.approx(3.0 * np.exp(-0.5), rel=1e-5)


def test_glare_lights_the_background_in_colour_only():
    dataset = SyntheticTabletopDataset(6, SIZE, split="test", glare_prob=1.0, transparent_prob=0.0,
                                       specular_prob=0.0)
    blazes = 0
    for index in range(len(dataset)):
        scene = dataset.scene(index)
        assert scene.glare is not None and 0.5 <= scene.glare.peak <= 6.0
        rays = camera_rays(scene.intrinsics, *SIZE)
        geometry = cast_scene(scene, rays)
        lit = dataclasses.replace(scene, glare=scene.glare._replace(peak=6.0))
        plain, glared = (shade(s, rays, geometry, np.random.default_rng(index))
                         for s in (dataclasses.replace(scene, glare=None), lit))
        falloff = lit.glare.radiance(*SIZE)
        background = geometry.ids_opaque < FIRST_OBJECT_ID
        core = background & (falloff > 5.9)
        if core.sum() > 20:  # a blaze: the camera saturates there
            blazes += 1
            assert np.median(glared[:, core]) > 0.97 and glared[:, core].mean() > plain[:, core].mean() + 0.1
        near = cv2.dilate(falloff, np.ones((17, 17), np.uint8)) > 1e-3  # the lens blur and JPEG's blocks reach
        away = np.abs(glared[:, ~near] - plain[:, ~near])
        assert away.max(initial=0) < 0.05 and away.mean() < 0.002  # away from it as before, but for JPEG's rounding
        inner_objects = cv2.erode((~background).astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        assert np.abs(glared[:, inner_objects] - plain[:, inner_objects]).mean() < 0.02  # no light on them
        readings = [sensor_depth(s, rays, geometry, 0.1, 6.0, np.random.default_rng(index)) for s in (scene, lit)]
        for before, after in zip(*readings):
            np.testing.assert_array_equal(before, after)  # colour only
    assert blazes >= 2


# the kinds of lathe before the round flask: the scenes the blur-and-JPEG reach below (17 px) was measured on
KINDS_BEFORE_ROUND_FLASKS = [kind for kind in LATHE_KINDS if kind != "round_flask"]


def test_glass_distortion_changes_only_how_far_glass_displaces_the_view_behind_it():
    options = dict(transparent_prob=1.0, specular_prob=0.0, lathe_kinds=KINDS_BEFORE_ROUND_FLASKS)
    lens_like = SyntheticTabletopDataset(6, SIZE, split="test", **options)
    thin = SyntheticTabletopDataset(6, SIZE, split="test", glass_distortion=[0.0, 0.0], **options)
    moved = 0
    for index in range(len(lens_like)):
        scene, flat = lens_like.scene(index), thin.scene(index)
        assert all(0.03 <= o.distortion <= 0.08 for o in scene.objects)
        assert all(o.distortion == 0.0 for o in flat.objects)
        # the same scene otherwise: the option draws the same random number from another range
        for obj, flat_obj in zip(scene.objects, flat.objects, strict=True):
            for field in dataclasses.fields(obj):
                if field.name != "distortion":
                    assert np.array_equal(getattr(obj, field.name), getattr(flat_obj, field.name)), field.name
        rays = camera_rays(scene.intrinsics, *SIZE)
        geometry = cast_scene(scene, rays)
        bent, straight = (shade(s, rays, geometry, np.random.default_rng(index)) for s in (scene, flat))
        glass = geometry.ids_front >= FIRST_OBJECT_ID
        near = cv2.dilate(glass.astype(np.uint8), np.ones((17, 17), np.uint8)) > 0  # the lens blur and JPEG reach
        assert np.abs(bent[:, ~near] - straight[:, ~near]).max(initial=0) < 0.05  # the rest as it was
        moved += np.abs(bent[:, glass] - straight[:, glass]).mean() > 0.003  # 0.4-1.4% of the range here
    assert moved == len(lens_like)


def test_light_rims_lighten_the_glass_outlines_only():
    options = dict(transparent_prob=1.0, specular_prob=0.0)
    lit = SyntheticTabletopDataset(6, SIZE, split="test", glass_light_rims_prob=1.0, **options)
    assert all(o.rim_light == 0 for i in range(6) for o in SyntheticTabletopDataset(6, SIZE, split="test", **options)
               .scene(i).objects)
    for index in range(len(lit)):
        scene = lit.scene(index)
        assert all(0.3 <= o.rim_light <= 0.8 for o in scene.objects)
        dark = dataclasses.replace(scene, objects=tuple(dataclasses.replace(o, rim_light=0.0) for o in scene.objects))
        rays = camera_rays(scene.intrinsics, *SIZE)
        geometry = cast_scene(scene, rays)
        light, shaded = (shade(s, rays, geometry, np.random.default_rng(index)) for s in (scene, dark))
        ids = geometry.ids_front
        outline = np.zeros(SIZE, bool)  # object pixels next to another id
        outline[:-1] |= ids[:-1] != ids[1:]
        outline[1:] |= ids[:-1] != ids[1:]
        outline[:, :-1] |= ids[:, :-1] != ids[:, 1:]
        outline[:, 1:] |= ids[:, :-1] != ids[:, 1:]
        outline &= ids >= FIRST_OBJECT_ID
        assert (light[:, outline] - shaded[:, outline]).mean() > 0.1  # lighter outlines (0.17-0.26 here)
        near = cv2.dilate(outline.astype(np.uint8), np.ones((17, 17), np.uint8)) > 0  # the lens blur and JPEG reach
        assert np.abs(light[:, ~near] - shaded[:, ~near]).max(initial=0) < 0.05  # the rest as it was


def test_a_glaze_changes_the_colour_of_diffuse_objects_only_never_their_readings():
    # all diffuse: every object can be glazed
    options = dict(transparent_prob=0.0, specular_prob=0.0, lathe_kinds=KINDS_BEFORE_ROUND_FLASKS)
    assert all(o.glaze == 0 for i in range(6) for o in SyntheticTabletopDataset(6, SIZE, split="test", **options)
               .scene(i).objects)
    glazed = SyntheticTabletopDataset(6, SIZE, split="test", glazed_prob=1.0, **options)
    for index in range(len(glazed)):
        scene = glazed.scene(index)
        assert scene.objects and all(0.5 <= o.glaze <= 1 and 200 <= o.shininess <= 2000 for o in scene.objects)
        matte = dataclasses.replace(scene, objects=tuple(dataclasses.replace(o, glaze=0.0) for o in scene.objects))
        (rgb, gt, raw, mask), (matte_rgb, matte_gt, matte_raw, _) = (
            render_sample(s, np.random.default_rng(index), 0.1, 6.0) for s in (scene, matte))
        # a depth camera reads a glazed mug as it reads a matte one, and it is not a mask object
        assert np.array_equal(gt, matte_gt) and np.array_equal(raw, matte_raw) and not mask.any()
        objects = cast_scene(scene, camera_rays(scene.intrinsics, *SIZE)).ids_opaque >= FIRST_OBJECT_ID
        near = cv2.dilate(objects.astype(np.uint8), np.ones((17, 17), np.uint8)) > 0  # the lens blur and JPEG reach
        assert np.abs(rgb[:, ~near] - matte_rgb[:, ~near]).max(initial=0) < 0.05  # the rest as it was
        assert np.abs(rgb - matte_rgb).mean(axis=0)[objects].mean() > 0.005  # highlight and mirrored room: 0.01-0.1


def test_frosted_glass_is_hazy_in_the_colour_image_only():
    options = dict(transparent_prob=1.0, specular_prob=0.0)
    clear = SyntheticTabletopDataset(6, SIZE, split="test", **options)
    frosted = SyntheticTabletopDataset(6, SIZE, split="test", frosted_prob=1.0, **options)
    low, high = FROSTED_HAZE
    for index in range(len(frosted)):
        scene = frosted.scene(index)
        assert scene.objects and all(low <= o.haze <= high for o in scene.objects)
        assert all(o.haze <= 0.6 for o in clear.scene(index).objects)  # the default: mostly clear
        limpid = dataclasses.replace(scene, objects=tuple(dataclasses.replace(o, haze=0.0) for o in scene.objects))
        (rgb, gt, raw, mask), (clear_rgb, clear_gt, clear_raw, _) = (
            render_sample(s, np.random.default_rng(index), 0.1, 6.0) for s in (scene, limpid))
        # the haze is the colour image's: the readings and the mask are those of the clear scene
        assert np.array_equal(gt, clear_gt) and np.array_equal(raw, clear_raw) and mask.any()
        # frosted glass veils what lies behind it: its pixels are greyer (less saturated) than clear glass's
        saturation = [cv2.cvtColor(np.ascontiguousarray((image.transpose(1, 2, 0) * 255).astype(np.uint8)),
                                   cv2.COLOR_RGB2HSV)[..., 1][mask] for image in (rgb, clear_rgb)]
        assert np.abs(rgb - clear_rgb).mean(axis=0)[mask].mean() > 0.02
        assert saturation[0].mean() < saturation[1].mean()


def test_a_glaze_mirrors_the_room_brighter_at_grazing_angles(monkeypatch):
    import htmnet.data.synthetic.shading as shading

    options = dict(transparent_prob=0.0, specular_prob=0.0)  # all diffuse: the room is mirrored by glazes only
    glazed = SyntheticTabletopDataset(6, SIZE, split="test", glazed_prob=1.0, **options)
    brighter = {"grazing": [], "head-on": []}
    for index in range(len(glazed)):
        scene = glazed.scene(index)
        matte = dataclasses.replace(scene, objects=tuple(dataclasses.replace(o, glaze=0.0) for o in scene.objects))
        rays = camera_rays(scene.intrinsics, *SIZE)
        geometry = cast_scene(scene, rays)
        images = {}
        for room in (0.0, 1.0):  # a black room and a white one
            with monkeypatch.context() as patch:
                patch.setattr(shading, "room_radiance", lambda _, reflected, room=room: np.full_like(reflected, room))
                images[room] = [shade(s, rays, geometry, np.random.default_rng(index)) for s in (scene, matte)]
        np.testing.assert_array_equal(images[0.0][1], images[1.0][1])  # matte objects mirror nothing
        objects = cv2.erode((geometry.ids_opaque >= FIRST_OBJECT_ID).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        cosine = np.abs((geometry.normals_opaque * rays).sum(axis=0)) / np.linalg.norm(rays, axis=0)
        change = (images[1.0][0] - images[0.0][0]).mean(axis=0)
        brighter["grazing"].append(change[objects & (cosine < 0.5)])
        brighter["head-on"].append(change[objects & (cosine > 0.8)])
    grazing, head_on = (np.concatenate(brighter[key]) for key in ("grazing", "head-on"))
    assert grazing.size > 30 and head_on.size > 300
    # the mirrored room counts (a glaze that only sharpened the highlight would change nothing here),
    # by Schlick's reflectance: more at grazing angles than head-on (4%)
    assert head_on.mean() > 0.005
    assert grazing.mean() > 2 * head_on.mean(), (grazing.mean(), head_on.mean())


def test_darker_tables_scale_the_table_colours_only_drawn_last():
    default = SyntheticTabletopDataset(6, SIZE, split="test")
    darker = SyntheticTabletopDataset(6, SIZE, split="test", table_albedo_scale=[0.1, 1.0])
    factors = []
    for index in range(len(default)):
        before, after = default.scene(index), darker.scene(index)
        factor = after.table_colours / before.table_colours
        np.testing.assert_allclose(factor, factor.flat[0], rtol=1e-5)  # one factor for both colours
        factors.append(float(factor.flat[0]))
        # drawn after everything else: the rest of the scene is the default's, draw for draw
        assert pickle.dumps(dataclasses.replace(after, table_colours=before.table_colours)) == pickle.dumps(before)
    assert all(0.1 <= f <= 1.0 for f in factors) and min(factors) < 0.5 and len(set(factors)) == len(factors)
    sample, dark_sample = default[0], darker[0]
    for key in ("depth_gt", "mask"):  # the same scene (the readings' noise comes later in the stream)
        assert torch.equal(sample[key], dark_sample[key])
    assert sample["rgb"].mean() != dark_sample["rgb"].mean()


def test_a_stereo_pair_loses_its_readings_where_a_glare_outshines_its_pattern():
    dataset = SyntheticTabletopDataset(8, (120, 160), split="test", glare_prob=1.0, glare_washout=[0.2, 0.8])
    checked = 0
    for index in range(len(dataset)):
        scene = dataset.scene(index)
        assert 0.2 <= scene.glare.washout <= 0.8
        rays = camera_rays(scene.intrinsics, 120, 160)
        geometry = cast_scene(scene, rays)
        blaze = dataclasses.replace(scene, glare=scene.glare._replace(peak=6.0))

        def raw_depth(washout, sensor="stereo"):
            lit = dataclasses.replace(blaze, glare=blaze.glare._replace(washout=washout), sensor=sensor)
            _, raw, mask = sensor_depth(lit, rays, geometry, 0.1, 6.0, np.random.default_rng(index))
            return raw, mask

        (before, mask), (after, _) = raw_depth(0.0), raw_depth(1.0)
        assert ((after == before) | (after == 0)).all()  # only holes are added
        radiance = blaze.glare.radiance(120, 160)
        outshone = ~mask & (before > 0) & (radiance >= 3)
        if outshone.sum() > 50:
            checked += 1
            assert (after[outshone] == 0).mean() > 0.98  # all of them at washout 1
        np.testing.assert_array_equal(after[radiance <= 1], before[radiance <= 1])  # none where it is not bright
        assert (after[mask] == before[mask]).all()  # the objects' readings are the glass model's
        lidar = [raw_depth(washout, "lidar")[0] for washout in (0.0, 1.0)]
        np.testing.assert_array_equal(*lidar)  # a lidar does not match a pattern
    assert checked >= 2


def test_stereo_loses_readings_on_surfaces_seen_edge_on_at_the_configured_share():
    dataset = SyntheticTabletopDataset(4, (120, 160), split="test", min_objects=0, max_objects=0, lidar_prob=0.0,
                                       oblique_dropout=[0.5, 0.5], camera_tilt_deg=[10.0, 15.0], side_wall_prob=1.0,
                                       hole_blobs=0.0)
    lost, expected, variance, face_on_lost = 0, 0.0, 0.0, 0
    for index in range(len(dataset)):
        scene = dataset.scene(index)
        assert scene.oblique_dropout == 0.5
        rays = camera_rays(scene.intrinsics, 120, 160)
        geometry = cast_scene(scene, rays)

        def raw_depth(dropout):
            _, raw, _ = sensor_depth(dataclasses.replace(scene, oblique_dropout=dropout), rays, geometry, 0.1, 6.0,
                                     np.random.default_rng(index))
            return raw

        before, after = raw_depth(0.0), raw_depth(0.5)
        assert ((after == before) | (after == 0)).all()  # only holes are added
        cosine = np.abs((geometry.normals_opaque * rays).sum(axis=0)) / np.linalg.norm(rays, axis=0)
        chance = 0.5 * np.clip((0.7 - cosine[before > 0]) / 0.5, 0, 1)  # by hand: 0.5 edge-on, none from 45 degrees
        lost += (after[before > 0] == 0).sum()
        expected += chance.sum()
        variance += (chance * (1 - chance)).sum()
        face_on_lost += (after[(cosine > 0.7) & (before > 0)] == 0).sum()
    assert expected > 300
    assert abs(lost - expected) < 4 * np.sqrt(variance)
    assert face_on_lost == 0


def test_a_coarser_oblique_dropout_grain_loses_the_same_share_in_clumps():
    options = dict(min_objects=0, max_objects=0, lidar_prob=0.0, oblique_dropout=[0.5, 0.5],
                   camera_tilt_deg=[10.0, 15.0], side_wall_prob=1.0, hole_blobs=0.0)
    figures = {}
    for grain in (1, 4):
        dataset = SyntheticTabletopDataset(4, (120, 160), split="test", oblique_dropout_grain=grain, **options)
        lost, expected, paired, lost_left = 0, 0.0, 0, 0
        for index in range(len(dataset)):
            scene = dataset.scene(index)
            assert scene.oblique_dropout_grain == grain
            rays = camera_rays(scene.intrinsics, 120, 160)
            geometry = cast_scene(scene, rays)
            before, after = (sensor_depth(dataclasses.replace(scene, oblique_dropout=dropout), rays, geometry, 0.1,
                                          6.0, np.random.default_rng(index))[1] for dropout in (0.0, 0.5))
            cosine = np.abs((geometry.normals_opaque * rays).sum(axis=0)) / np.linalg.norm(rays, axis=0)
            chance = 0.5 * np.clip((0.7 - cosine) / 0.5, 0, 1)
            lost += (after[before > 0] == 0).sum()
            expected += chance[before > 0].sum()
            hole = (after == 0) & (before > 0)
            lost_left += (hole[:, 1:] & (before[:, :-1] > 0)).sum()
            paired += (hole[:, 1:] & hole[:, :-1]).sum()  # lost next to a lost reading
        assert expected > 300
        figures[grain] = lost / expected, paired / lost_left
    assert all(abs(share - 1) < 0.1 for share, _ in figures.values())  # the configured share either way
    # pixel by pixel a lost reading's left neighbour is lost about as often as the share; in clumps, mostly
    assert figures[1][1] < 0.55 and figures[4][1] > 0.75, figures


def test_sphere_depth_matches_the_closed_form_ray_intersection():
    dataset = SyntheticTabletopDataset(5, SIZE, split="train", min_objects=1, max_objects=1, shapes=["sphere"])
    for index in range(5):
        sample, scene = dataset[index], dataset.scene(index)
        (sphere,) = scene.objects
        radius = sphere.size[0]
        centre = sphere.origin + radius * scene.table_up
        k = sample["intrinsics"].numpy().astype(np.float64)
        rays = _back_project(np.ones(SIZE), k)
        along = rays @ centre
        disc = along**2 - (rays**2).sum(-1) * (centre @ centre - radius**2)
        hit = disc > 1e-9
        depth = (along - np.sqrt(np.where(hit, disc, 0))) / (rays**2).sum(-1)
        gt = sample["depth_gt"][0].numpy()
        assert hit.sum() > 10
        assert np.abs(gt[hit] - depth[hit]).max() < 2e-4
        # A transparent or specular sphere is exactly the mask (up to silhouette round-off).
        mask = sample["mask"][0].numpy()
        assert sphere.material != "diffuse"
        assert (mask != hit).sum() <= 3


def _inside(shape: str, size: tuple[float, ...], p: np.ndarray) -> np.ndarray:
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    if shape == "box":
        return (np.abs(x) <= size[0]) & (np.abs(y) <= size[1]) & (z >= 0) & (z <= size[2])
    if shape == "cylinder":
        return (x**2 + y**2 <= size[0] ** 2) & (z >= 0) & (z <= size[1])
    if shape == "sphere":
        return x**2 + y**2 + (z - size[0]) ** 2 <= size[0] ** 2
    return (np.sqrt(x**2 + y**2) <= size[0] * (1 - z / size[1])) & (z >= 0) & (z <= size[1])


@pytest.mark.parametrize("shape", [shape for shape in SHAPES if shape != "lathe"])
def test_primitive_intersection_matches_ray_marching(shape):
    rng = np.random.default_rng(1)
    size = {"box": (0.04, 0.03, 0.1), "cylinder": (0.04, 0.12), "sphere": (0.05,), "cone": (0.05, 0.12)}[shape]
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    origin = np.array([0.01, -0.02, 0.8], np.float32)
    # Local z (table up) points to the camera's side: the base, which stands on the table and
    # which cylinder and cone leave open, faces away.
    axes = (q * np.sign(q[:, 2] @ -origin)).astype(np.float32)
    obj = TabletopObject(shape, size, origin, axes, "diffuse", np.ones(3, np.float32), 10.0, 0.0, 0.0)
    target = origin + axes[:, 2] * 0.05
    directions = (target[:, None] + rng.uniform(-0.07, 0.07, (3, 150))).astype(np.float32)
    directions /= directions[2]
    t, normal = obj.intersect(np.zeros((3, 1), np.float32), directions)

    steps = np.arange(0.6, 1.0, 4e-5)
    points = steps[None, :, None] * directions.T[:, None, :] - origin
    inside = _inside(shape, size, points @ axes)
    marched = np.where(inside.any(axis=1), steps[inside.argmax(axis=1)], np.inf)
    both = np.isfinite(marched) & np.isfinite(t)
    assert (np.isfinite(marched) != np.isfinite(t)).sum() <= 2
    assert both.sum() > 40
    assert np.abs(marched[both] - t[both]).max() < 5e-5
    assert np.allclose(np.linalg.norm(normal[:, both], axis=0), 1, atol=1e-4)
    assert ((normal[:, both] * directions[:, both]).sum(axis=0) < 0).all()


def test_tubes_lie_on_their_widest_part_and_dishes_are_flat():
    dataset = SyntheticTabletopDataset(12, SIZE, split="train", shapes=["lathe"], lathe_kinds=["tube", "dish"],
                                       lying_prob=1.0, min_objects=3, max_objects=6)
    tubes = dishes = 0
    for i in range(12):
        scene = dataset.scene(i)
        up = scene.table_up
        for obj in scene.objects:
            profile = obj.profile
            if profile.bottom:  # a tube: every one lies (lying_prob=1), along the table
                tubes += 1
                assert obj.lying
                assert abs(float(obj.axes[:, 2] @ up)) < 1e-5
                centre, _ = obj.bounding_sphere
                # its axis runs at its largest radius above the table: the widest part touches it
                height = float(up @ (centre - scene.table_origin))
                assert height == pytest.approx(max(profile.r), abs=1e-5)
                assert obj.footprint_radius == pytest.approx(np.hypot(max(profile.r), profile.height / 2))
            else:
                dishes += 1
                assert not obj.lying and 0.01 <= profile.height <= 0.02 and 0.03 <= max(profile.r) <= 0.055
        # the footprints of the placed objects do not overlap
        spots = [(float(scene.table_right @ (o.bounding_sphere[0] - scene.table_origin)),
                  float(scene.table_forward @ (o.bounding_sphere[0] - scene.table_origin)), o.footprint_radius)
                 for o in scene.objects]
        for k, (a, b, r) in enumerate(spots):
            assert all(np.hypot(a - a2, b - b2) > r + r2 for a2, b2, r2 in spots[:k])
    assert tubes >= 5 and dishes >= 5
    # the default (lying_prob 0) keeps every tube upright
    upright = SyntheticTabletopDataset(6, SIZE, split="train", shapes=["lathe"], lathe_kinds=["tube"])
    assert not any(o.lying for i in range(6) for o in upright.scene(i).objects)


def test_material_shares_that_sum_to_one_leave_no_diffuse_object():
    dataset = SyntheticTabletopDataset(4, SIZE, split="train", transparent_prob=0.8, specular_prob=0.2, min_objects=3)
    materials = {o.material for i in range(4) for o in dataset.scene(i).objects}
    assert materials == {"transparent", "specular"}


def test_the_resting_line_of_a_tube_and_a_funnel_by_hand():
    tube = LatheProfile((0.0, 0.01, 0.15), (0.012, 0.014, 0.014), open=True, wall=0.002, base=0.01, bottom=True)
    funnel = LatheProfile((0.0, 0.05, 0.1), (0.005, 0.005, 0.04), open=True, wall=0.002, base=0.05, bottom=True)
    assert tube.resting_line() == pytest.approx((0.15, 0.014, 0.0))  # along its barrel
    # rim to the stem's end: (0.04 - 0.005) / 0.1; the stem's top (slope 0.7) would cut through the stem
    assert funnel.resting_line() == pytest.approx((0.1, 0.04, 0.35))
    # a round flask: from its lip, the edge to the bulb's equator (0.012 - 0.04) / (0.12 - 0.04) = -0.35
    # keeps the neck's foot (slope 0) and the bottom (0.0167) inside
    flask = LatheProfile((0.0, 0.04, 0.08, 0.12), (0.01, 0.04, 0.012, 0.012), open=True, wall=0.002, base=0.003,
                         bottom=True)
    assert flask.resting_line() == pytest.approx((0.12, 0.012, -0.35))


def test_a_round_flask_is_a_bulb_on_a_neck_that_may_lie():
    rng = np.random.default_rng(5)
    for _ in range(20):
        profile = lathe_profile(rng, ["round_flask"])
        z, r = np.asarray(profile.z), np.asarray(profile.r)
        radius = r[0] / np.sin(0.25)  # the bulb's flat spot, 0.25 rad round its bottom
        assert 0.03 <= radius <= 0.06 and 0.97 * radius <= r.max() <= radius and profile.bottom and profile.open
        assert np.all(np.diff(z) > 0) and r[-1] == r[-2] and 0.2 * radius <= r[-1] <= 0.35 * radius
        bulb = z[-2]  # a sphere's height below the neck, less its flat spot
        assert bulb == pytest.approx(radius * (np.cos(0.25) + np.sqrt(1 - (r[-1] / radius) ** 2)), rel=1e-6)
        assert 0.8 * radius <= z[-1] - z[-2] <= 1.6 * radius
        # the knots lie on the sphere round the bulb's centre
        centre = radius * np.cos(0.25)
        assert np.allclose(np.hypot(z[:-1] - centre, r[:-1]), radius, rtol=1e-6)
        assert 0 < profile.base < z[1] and profile.wall < r[-1]


def _lying(kind: str):
    """(scene, object) of six scenes of 2-4 lying lathes of ``kind``."""
    dataset = SyntheticTabletopDataset(6, SIZE, split="train", shapes=["lathe"], lathe_kinds=[kind],
                                       lying_prob=1.0, min_objects=2, max_objects=4)
    return [(dataset.scene(i), obj) for i in range(6) for obj in dataset.scene(i).objects]


def _knot_circles(scene, obj) -> tuple[np.ndarray, np.ndarray]:
    """Points round every knot's circle of a lathe (3, K+1, 721) and each circle's lowest height above the table."""
    angles = np.linspace(0, 2 * np.pi, 721)
    z, r = np.asarray(obj.profile.z), np.asarray(obj.profile.r)
    circles = (obj.origin[:, None, None] + obj.axes[:, 0, None, None] * r[None, :, None] * np.cos(angles)
               + obj.axes[:, 1, None, None] * r[None, :, None] * np.sin(angles)
               + obj.axes[:, 2, None, None] * z[None, :, None])
    return circles, np.tensordot(scene.table_up, circles - scene.table_origin[:, None, None], axes=1).min(axis=1)


def test_a_lying_round_flask_rests_on_its_bulb_and_its_neck_s_lip():
    flasks = _lying("round_flask")
    for scene, obj in flasks:
        z, r = np.asarray(obj.profile.z), np.asarray(obj.profile.r)
        assert obj.lying and float(obj.axes[:, 2] @ scene.table_up) < -0.1  # the axis falls towards the neck
        _, lowest = _knot_circles(scene, obj)
        # the lip and one knot of the bulb's upper half touch the table, nothing lies below it, the
        # bottom is held up
        assert lowest[-1] == pytest.approx(0, abs=2e-5) and lowest.min() > -2e-5
        touching = np.flatnonzero(np.abs(lowest[:-1]) < 2e-5)
        equator = z[int(np.argmax(r))]
        assert touching.size and r[touching].min() > 0.5 * r.max() and z[touching].min() > equator - 1e-9
        assert lowest[0] > 0.01
    assert len(flasks) >= 6


def test_a_lying_funnel_rests_on_its_rim_and_its_stem_s_end():
    funnels = _lying("funnel")
    for scene, obj in funnels:
        profile = obj.profile
        z, r = np.asarray(profile.z), np.asarray(profile.r)
        mouth, stem = r[-1], r[0]
        assert obj.lying and 0.03 <= mouth <= 0.06 and 0.003 <= stem <= 0.007 and r[1] == stem
        # the axis rises towards the mouth by the cone of rim and stem end: atan((mouth - stem) / height)
        assert float(obj.axes[:, 2] @ scene.table_up) == pytest.approx(np.sin(np.arctan((mouth - stem) / z[-1])),
                                                                      abs=1e-5)
        # every knot's circle, lifted above the table: the rim and the stem's end touch it, nothing is below
        circles, lowest = _knot_circles(scene, obj)
        assert lowest[0] == pytest.approx(0, abs=2e-5) and lowest[-1] == pytest.approx(0, abs=2e-5)
        assert lowest[1] > 0.1 * (mouth - stem) * z[1] / z[-1]  # the stem's top is held up by the slope
        # seen from above, it lies within footprint_radius of its centre (what placement keeps apart)
        centre = obj.origin + obj.axes[:, 2] * profile.height / 2
        offsets = circles - centre[:, None, None]
        flat = offsets - scene.table_up[:, None, None] * np.tensordot(scene.table_up, offsets, axes=1)[None]
        assert np.linalg.norm(flat, axis=0).max() <= obj.footprint_radius + 1e-6
    assert len(funnels) >= 6


def test_lidar_glass_backscatter_is_drawn_from_its_range():
    dataset = SyntheticTabletopDataset(10, SIZE, split="train", lidar_prob=1.0, transparent_prob=1.0, specular_prob=0,
                                       lidar_backscatter=[0.0001, 0.01])
    values = np.array([o.backscatter for i in range(10) for o in dataset.scene(i).objects])
    assert len(values) >= 10 and values.min() >= 0.0001 and values.max() <= 0.01
    # log-uniform: about half of them below the geometric mean of the range, 0.001
    assert 0.2 < np.mean(values < 0.001) < 0.8


def rays_around(point: np.ndarray, half_width: float) -> np.ndarray:
    """A small image, 12 x 12 camera rays (3, 144), over a square of ``half_width`` metres around ``point``."""
    v, u = np.mgrid[-1:1:12j, -1:1:12j]
    scale = half_width / point[2]
    return np.stack([point[0] / point[2] + u * scale, point[1] / point[2] + v * scale,
                     np.ones_like(u)]).reshape(3, -1).astype(np.float32)


def cast_and_march(obj: TabletopObject, directions: np.ndarray, steps: np.ndarray):
    """The object's analytic cast from the camera centre and a brute-force march of the same rays
    through its solid: ``t``, normals, the marched depth and where both found a hit."""
    t, normal = obj.intersect(np.zeros((3, 1), np.float32), directions)
    local = (steps[None, :, None] * directions.T[:, None, :] - obj.origin) @ obj.axes
    inside = obj.profile.solid(local[..., 0], local[..., 1], local[..., 2])
    marched = np.where(inside.any(axis=1), steps[inside.argmax(axis=1)], np.inf)
    return t, normal, marched, np.isfinite(marched) & np.isfinite(t)


@pytest.mark.slow
def test_a_lying_tube_ray_casts_exactly_against_a_brute_force_march():
    profile = LatheProfile((0.0, 0.01, 0.15), (0.012, 0.014, 0.014), open=True, wall=0.002, base=0.01, bottom=True)
    tilt = 0.6
    up = np.array([0.0, -np.sin(tilt), -np.cos(tilt)], np.float32)
    along = np.array([1.0, 0.0, 0.0], np.float32)
    axes = np.stack([up, np.cross(along, up), along], axis=1).astype(np.float32)
    # the bottom to the camera's right, so the camera sees the closed bottom disc at an angle
    origin = np.array([0.25, 0.0, 0.5], np.float32) + up * 0.014
    obj = TabletopObject("lathe", (0.014, 0.15), origin, axes, "transparent", np.ones(3, np.float32), 10.0, 0.0,
                         0.0, 1.0, profile, lying=True)
    centre, radius = obj.bounding_sphere
    # rays over the whole tube, and dense ones around its bottom disc
    directions = np.concatenate([rays_around(centre, radius), rays_around(origin, 0.016)], axis=1)
    t, normal, marched, both = cast_and_march(obj, directions, np.arange(0.4, 0.75, 2e-5))
    assert (np.isfinite(marched) != np.isfinite(t)).sum() <= 2
    assert both.sum() >= 40
    assert np.abs(marched[both] - t[both]).max() < 4e-5
    # some rays meet the closed bottom disc (local z = 0), its normal along the tube's axis
    hit_local = (t[both][:, None] * directions.T[both] - origin) @ axes
    at_bottom = np.abs(hit_local[:, 2]) < 1e-4
    assert at_bottom.sum() >= 10
    assert np.allclose(np.abs(normal[:, both][:, at_bottom].T @ along), 1, atol=1e-4)


@pytest.mark.slow
def test_lathe_shapes_ray_cast_exactly_against_a_brute_force_march():
    rng = np.random.default_rng(3)
    # every kind (the tube, too thin for these rays, has its own test above), some twice
    profiles = [lathe_profile(rng, [kind]) for kind in LATHE_KINDS * 2 if kind != "tube"]
    # An open container (rim, inner wall and inner bottom) and a closed one are both covered.
    assert {p.open for p in profiles} == {True, False}
    tilt = 0.6
    up = np.array([0.0, -np.sin(tilt), -np.cos(tilt)], np.float32)
    x_axis = np.array([1.0, 0.0, 0.0], np.float32)
    axes = np.stack([x_axis, np.cross(up, x_axis), up], axis=1).astype(np.float32)
    origin = np.array([0.0, 0.0, 0.5], np.float32)
    for profile in profiles:
        obj = TabletopObject("lathe", (max(profile.r), profile.height), origin, axes, "transparent",
                             np.ones(3, np.float32), 10.0, 0.0, 0.0, 1.0, profile)
        directions = rays_around(*obj.bounding_sphere)
        t, normal, marched, both = cast_and_march(obj, directions, np.arange(0.25, 0.8, 2e-5))
        assert (np.isfinite(marched) != np.isfinite(t)).sum() <= 1
        assert both.sum() >= 10
        assert np.abs(marched[both] - t[both]).max() < 4e-5
        assert np.allclose(np.linalg.norm(normal[:, both], axis=0), 1, atol=1e-4)
        assert ((normal[:, both] * directions[:, both]).sum(axis=0) <= 0).all()


def test_open_container_shows_its_inner_bottom_through_the_top():
    profile = LatheProfile((0.0, 0.1), (0.04, 0.04), open=True, wall=0.003, base=0.01)
    axes = np.eye(3, dtype=np.float32)[:, [0, 1, 2]] * np.array([1, -1, -1], np.float32)  # local z towards the camera
    obj = TabletopObject("lathe", (0.04, 0.1), np.array([0, 0, 1.0], np.float32), axes, "transparent",
                         np.ones(3, np.float32), 10.0, 0.0, 0.0, 1.0, profile)
    rays = np.array([[0.0, 0.0425, 0.05], [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]], np.float32)
    t, _ = obj.intersect(np.zeros((3, 1), np.float32), rays)
    # straight down the axis: the inner bottom (1.0 - 0.01); on the rim annulus: the rim at 1.0 - 0.1;
    # outside the glass: a miss
    assert np.allclose(t[:2], [0.99, 0.9], atol=1e-5) and np.isinf(t[2])


def test_inpainting_baseline_is_far_from_perfect_on_the_mask():
    dataset = SyntheticTabletopDataset(12, (96, 128), split="test")
    rmse, delta = [], []
    for index in range(12):
        s = dataset[index]
        raw, gt = s["depth"][0].numpy(), s["depth_gt"][0].numpy()
        mask, evaluated = s["mask"][0].numpy(), s["loss_mask"][0].numpy()
        if not evaluated.any():
            continue
        holes = ((raw <= 0) | mask).astype(np.uint8)
        # OpenCV's Telea gives garbage on float32 metres; millimetres work.
        filled = cv2.inpaint(raw * 1000, holes, 5, cv2.INPAINT_TELEA)[evaluated] / 1000
        truth = gt[evaluated]
        rmse.append(np.sqrt(np.mean((filled - truth) ** 2)))
        delta.append(np.mean(np.maximum(filled / truth, truth / np.maximum(filled, 1e-8)) < 1.05))
    assert np.mean(rmse) > 0.03
    assert np.mean(delta) < 0.6


def test_datamodule_loaders_batch_the_sample_keys():
    module = SyntheticDataModule(num_train=5, num_val=3, num_test=4, image_size=(32, 48), batch_size=2, num_workers=0)
    module.setup("fit")
    batch = next(iter(module.train_dataloader()))
    assert set(batch) == set(SAMPLE_KEYS)
    assert batch["rgb"].shape == (2, 3, 32, 48) and batch["depth"].shape == (2, 1, 32, 48)
    assert batch["intrinsics"].shape == (2, 3, 3)
    assert all(name.startswith("synthetic-train-") for name in batch["name"])
    assert [len(module.dataset(split)) for split in ("train", "val", "test")] == [5, 3, 4]
    test_batch = next(iter(module.test_dataloader()))
    assert test_batch["name"] == ["synthetic-test-000000", "synthetic-test-000001"]


def test_worker_processes_produce_the_same_samples():
    module = SyntheticDataModule(num_val=4, image_size=(24, 32), batch_size=4, num_workers=2)
    batch = next(iter(module.val_dataloader()))
    direct = [module.dataset("val")[i] for i in range(4)]
    assert torch.equal(batch["depth"], torch.stack([d["depth"] for d in direct]))
    assert torch.equal(batch["rgb"], torch.stack([d["rgb"] for d in direct]))


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(split="dev"), "split must be one of"),
        (dict(min_objects=4, max_objects=2), "min_objects <= max_objects"),
        (dict(transparent_prob=0.8, specular_prob=0.4), "sum to at most 1"),
        (dict(shapes=["torus"]), "shapes must be a non-empty subset"),
        (dict(shapes=["box", "lathe"], shape_weights=[1]), "shape_weights must give one weight"),
        (dict(lidar_prob=1.5), "lidar_prob must lie in"),
        (dict(lying_prob=-0.1), "lying_prob must lie in"),
        (dict(lathe_kinds=["vase"]), "lathe_kinds must be a non-empty subset"),
        (dict(lidar_backscatter=[0.0, 0.01]), "lidar_backscatter must be a range"),
        (dict(side_wall_prob=2.0), "side_wall_prob must lie in"),
        (dict(range_limit_m=[2.0, 1.0]), "range_limit_m must be a range"),
        (dict(oblique_dropout=[0.6, 0.2]), "oblique_dropout must be a range"),
        (dict(oblique_dropout_grain=0), "oblique_dropout_grain must be a whole number"),
        (dict(glare_prob=1.1), "glare_prob must lie in"),
        (dict(glare_washout=[0.5, 1.5]), "glare_washout must be a range"),
        (dict(glass_distortion=[0.05, 0.3]), "glass_distortion must be a range"),
        (dict(glass_light_rims_prob=-0.5), "glass_light_rims_prob must lie in"),
        (dict(glazed_prob=1.5), "glazed_prob must lie in"),
        (dict(table_albedo_scale=[0.0, 1.0]), "table_albedo_scale must be a range"),
        (dict(table_albedo_scale=[0.5, 2.0]), "table_albedo_scale must be a range"),
        (dict(max_object=3), "unknown scene options"),
        (dict(depth_min=2.0, depth_max=1.0), "depth_min < depth_max"),
    ],
)
def test_bad_options_raise_clear_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SyntheticTabletopDataset(4, SIZE, **kwargs)


def test_datamodule_rejects_an_empty_split():
    with pytest.raises(ValueError, match="num_val must be >= 1"):
        SyntheticDataModule(num_val=0)
