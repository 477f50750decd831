"""Real-dataset loaders (TransCG, ClearGrasp, STD), their file readers and augmentations.

ClearGrasp is checked on the real sample frames in ``shared/data``; TransCG and STD on frames
written in their exact layouts by ``tests/helpers/fixtures.py`` (and TransCG's split logic on the real
root metadata.json).
"""
from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import cv2
import numpy as np
import OpenEXR
import pytest
import torch

from htmnet.core.camera import scale_intrinsics
from htmnet.data.cleargrasp import ClearGraspDataModule, ClearGraspDataset
from htmnet.data.io import (
    CorruptFileError,
    DatasetLayoutError,
    read_depth_any,
    read_depth_png,
    read_exr_depth,
    read_label_map,
    read_mask,
    read_rgb,
    write_exr_depth,
)
from htmnet.data.sample import SAMPLE_KEYS
from htmnet.data.std import STDDataModule, STDDataset, parse_meta
from htmnet.data.transcg import TransCGDataModule, TransCGDataset
from htmnet.data.transforms import (
    Frame,
    GaussianNoiseOrMotionBlur,
    HLSColourJitter,
    RandomFlip,
    make_sample,
    transcg_augmentation,
)
from htmnet.infer.completer import DepthCompleter
from tests.helpers.fixtures import write_std, write_transcg, write_transcg_metadata_tree

SIZE = (240, 320)


def nearest_rows_cols(src_hw, dst_hw=SIZE):
    """Source pixel of each destination pixel under nearest resizing: floor(i * src / dst)."""
    rows = np.floor(np.arange(dst_hw[0]) * src_hw[0] / dst_hw[0]).astype(int)
    cols = np.floor(np.arange(dst_hw[1]) * src_hw[1] / dst_hw[1]).astype(int)
    return np.ix_(rows, cols)


def direct_exr(path: Path) -> np.ndarray:
    """Independent EXR read: the R plane of the file's RGB layer, as float32."""
    return OpenEXR.File(str(path)).channels()["RGB"].pixels[..., 0].astype(np.float32)


def expected_depth(metres: np.ndarray, depth_min: float, depth_max: float) -> np.ndarray:
    ok = np.isfinite(metres) & (metres > 0) & (metres >= depth_min) & (metres <= depth_max)
    return np.where(ok, metres, 0).astype(np.float32)


# ----------------------------------------------------------------------------- file readers
def test_depth_png_scales_and_refuses_wrong_content(tmp_path):
    values = np.array([[0, 1000, 4000], [1500, 65535, 1]], np.uint16)
    cv2.imwrite(str(tmp_path / "d.png"), values)
    np.testing.assert_array_equal(read_depth_png(tmp_path / "d.png", 1000.0), values.astype(np.float32) / 1000)
    np.testing.assert_array_equal(read_depth_png(tmp_path / "d.png", 4000.0), values.astype(np.float32) / 4000)
    assert read_depth_png(tmp_path / "d.png", 4000.0)[0, 2] == 1.0

    cv2.imwrite(str(tmp_path / "u8.png"), values.astype(np.uint8))
    with pytest.raises(CorruptFileError, match=r"u8\.png.*16-bit"):
        read_depth_png(tmp_path / "u8.png", 1000.0)
    cv2.imwrite(str(tmp_path / "rgb16.png"), np.dstack([values] * 3))
    with pytest.raises(CorruptFileError, match=r"rgb16\.png.*one channel, found 3"):
        read_depth_png(tmp_path / "rgb16.png", 1000.0)
    data = (tmp_path / "d.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(data[: len(data) // 2])
    with pytest.raises(CorruptFileError, match=r"cut\.png: not a decodable image"):
        read_depth_png(tmp_path / "cut.png", 1000.0)
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(CorruptFileError, match=r"empty\.png: empty file"):
        read_depth_png(tmp_path / "empty.png", 1000.0)
    with pytest.raises(FileNotFoundError, match=r"nope\.png: file not found"):
        read_depth_png(tmp_path / "nope.png", 1000.0)


def test_rgb_masks_and_label_maps(tmp_path):
    rgb = np.zeros((4, 5, 3), np.uint8)
    rgb[..., 0], rgb[..., 1], rgb[..., 2] = 10, 20, 30
    cv2.imwrite(str(tmp_path / "c.png"), rgb[..., ::-1])
    np.testing.assert_array_equal(read_rgb(tmp_path / "c.png"), rgb)

    ids = np.array([[0, 1, 255], [3, 0, 2]], np.uint8)
    cv2.imwrite(str(tmp_path / "ids.png"), ids)
    np.testing.assert_array_equal(read_label_map(tmp_path / "ids.png"), ids)
    np.testing.assert_array_equal(read_mask(tmp_path / "ids.png"), ids != 0)
    cv2.imwrite(str(tmp_path / "grey3.png"), np.dstack([ids] * 3))
    np.testing.assert_array_equal(read_mask(tmp_path / "grey3.png"), ids != 0)
    colour = np.dstack([ids, ids, 255 - ids])
    cv2.imwrite(str(tmp_path / "colour.png"), colour)
    with pytest.raises(CorruptFileError, match=r"colour\.png.*single-channel"):
        read_label_map(tmp_path / "colour.png")
    (tmp_path / "junk.jpg").write_bytes(b"not a jpeg at all")
    with pytest.raises(CorruptFileError, match=r"junk\.jpg"):
        read_rgb(tmp_path / "junk.jpg")


def test_exr_round_trip_channels_and_errors(tmp_path):
    depth = np.array([[0.5, np.nan, 1.25], [0.0, 2.0, np.inf]], np.float32)
    write_exr_depth(tmp_path / "y.exr", depth)
    np.testing.assert_array_equal(read_exr_depth(tmp_path / "y.exr"), depth)
    write_exr_depth(tmp_path / "rgb.exr", depth, rgb_layer=True, half=True)
    assert OpenEXR.File(str(tmp_path / "rgb.exr")).channels()["RGB"].pixels.dtype == np.float16
    np.testing.assert_array_equal(read_exr_depth(tmp_path / "rgb.exr"), depth)
    np.testing.assert_array_equal(read_exr_depth(tmp_path / "rgb.exr", channel="G"), depth)
    with pytest.raises(CorruptFileError, match=r"y\.exr: EXR has no channel 'Z'"):
        read_exr_depth(tmp_path / "y.exr", channel="Z")
    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {"U": depth, "V": depth}).write(str(tmp_path / "uv.exr"))
    with pytest.raises(CorruptFileError, match=r"uv\.exr.*\['U', 'V'\].*channel="):
        read_exr_depth(tmp_path / "uv.exr")
    (tmp_path / "bad.exr").write_bytes(b"\x76\x2f\x31\x01garbage")
    with pytest.raises(CorruptFileError, match=r"bad\.exr: cannot read EXR"):
        read_exr_depth(tmp_path / "bad.exr")
    with pytest.raises(FileNotFoundError, match=r"gone\.exr"):
        read_exr_depth(tmp_path / "gone.exr")


def test_read_depth_any_dispatch(tmp_path):
    depth = np.array([[0.25, 1.0], [0.0, 2.5]], np.float32)
    np.save(tmp_path / "d.npy", depth[None])
    cv2.imwrite(str(tmp_path / "d.png"), np.round(depth * 4000).astype(np.uint16))
    write_exr_depth(tmp_path / "d.exr", depth)
    np.testing.assert_array_equal(read_depth_any(tmp_path / "d.npy"), depth)
    np.testing.assert_array_equal(read_depth_any(tmp_path / "d.png", depth_scale=4000.0), depth)
    np.testing.assert_array_equal(read_depth_any(tmp_path / "d.exr"), depth)
    (tmp_path / "d.tif").write_bytes(b"")
    with pytest.raises(ValueError, match=r"d\.tif: unsupported depth file type"):
        read_depth_any(tmp_path / "d.tif")
    np.save(tmp_path / "cube.npy", np.zeros((2, 2, 2)))
    with pytest.raises(CorruptFileError, match=r"cube\.npy.*\(H, W\)"):
        read_depth_any(tmp_path / "cube.npy")


# ----------------------------------------------------------------------------- sample building
def test_make_sample_hand_computed():
    rgb = np.arange(4 * 6 * 3, dtype=np.uint8).reshape(4, 6, 3)
    depth = np.array([[0.2, 0.5, 1.0, 1.6, np.nan, 0.0]] * 4, np.float32)
    gt = np.array([[0.4, 0.5, np.inf, 1.5, 0.3, 0.9]] * 4, np.float32)
    mask = np.zeros((4, 6), bool)
    mask[:, :3] = True
    intrinsics = np.array([[600.0, 0, 300], [0, 500.0, 200], [0, 0, 1]])
    sample = make_sample(rgb, depth, gt, mask, intrinsics, (2, 3), 0.3, 1.5, name="tiny", intrinsics_hw=(400, 600))
    assert list(sample) == list(SAMPLE_KEYS)
    # nearest resize 4x6 -> 2x3 takes rows 0, 2 and columns 0, 2, 4
    np.testing.assert_array_equal(sample["depth"][0].numpy(), [[0.0, 1.0, 0.0]] * 2)
    np.testing.assert_array_equal(sample["depth_gt"][0].numpy(), np.float32([[0.4, 0.0, 0.3]] * 2))
    np.testing.assert_array_equal(sample["mask"][0].numpy(), [[True, True, False]] * 2)
    np.testing.assert_array_equal(sample["loss_mask"][0].numpy(), [[True, False, False]] * 2)
    np.testing.assert_allclose(sample["intrinsics"].numpy(), [[3.0, 0, 1.5], [0, 2.5, 1.0], [0, 0, 1]])
    expected_rgb = cv2.resize(rgb, (3, 2), interpolation=cv2.INTER_LINEAR).transpose(2, 0, 1) / 255.0
    np.testing.assert_allclose(sample["rgb"].numpy(), expected_rgb, atol=1e-7)
    assert sample["rgb"].dtype == torch.float32 and sample["mask"].dtype == torch.bool
    everywhere = make_sample(rgb, depth, gt, mask, intrinsics, (2, 3), 0.3, 1.5, loss_mask=np.ones((4, 6), bool))
    np.testing.assert_array_equal(everywhere["loss_mask"][0].numpy(), [[True, False, True]] * 2)


def test_scale_intrinsics_formula():
    intrinsics = np.array([[927.17, 0, 651.32], [0, 927.37, 349.62], [0, 0, 1]])
    scaled = scale_intrinsics(intrinsics, (720, 1280), (240, 320))
    np.testing.assert_allclose(scaled, [[927.17 / 4, 0, 651.32 / 4], [0, 927.37 / 3, 349.62 / 3], [0, 0, 1]])


# ----------------------------------------------------------------------------- augmentation
def asymmetric_frame(hw=(6, 8)) -> Frame:
    v, u = np.mgrid[0 : hw[0], 0 : hw[1]]
    rgb = np.dstack([u * 20, v * 30, u + v]).astype(np.uint8)
    depth = (0.5 + 0.01 * u + 0.1 * v).astype(np.float32)
    mask = (u < 3) & (v < 2)
    intrinsics = np.array([[10.0, 0, 2.5], [0, 12.0, 1.5], [0, 0, 1]])
    return Frame(rgb, depth, depth + 0.05, mask, mask.copy(), intrinsics)


def backproject(depth: np.ndarray, intrinsics: np.ndarray) -> np.ndarray:
    v, u = np.mgrid[0 : depth.shape[0], 0 : depth.shape[1]]
    x = (u - intrinsics[0, 2]) * depth / intrinsics[0, 0]
    y = (v - intrinsics[1, 2]) * depth / intrinsics[1, 1]
    return np.stack([x, y, depth], -1)


@pytest.mark.parametrize("direction, axis, mirrored", [("horizontal", 1, 0), ("vertical", 0, 1)])
def test_flips_keep_maps_and_intrinsics_consistent(direction, axis, mirrored):
    frame = asymmetric_frame()
    flipped = RandomFlip(direction, p=1.0)(frame, np.random.default_rng(0))
    for key in ("rgb", "depth", "depth_gt", "mask", "loss_mask"):
        np.testing.assert_array_equal(getattr(flipped, key), np.flip(getattr(frame, key), axis))
    size = frame.depth.shape[axis]
    principal = flipped.intrinsics[mirrored, 2]
    assert principal == size - 1 - frame.intrinsics[mirrored, 2]
    points, flipped_points = backproject(frame.depth, frame.intrinsics), backproject(flipped.depth, flipped.intrinsics)
    expected = np.flip(points, axis).copy()
    expected[..., mirrored] *= -1
    np.testing.assert_allclose(flipped_points, expected, atol=1e-12)
    assert RandomFlip(direction, p=0.0)(frame, np.random.default_rng(0)) is frame


def test_augmentation_deterministic_and_consistent_through_make_sample():
    rng = np.random.default_rng(11)
    rgb = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    depth = rng.uniform(0.2, 1.6, (48, 64)).astype(np.float32)
    gt = depth + 0.01
    mask = np.zeros((48, 64), bool)
    mask[5:20, 3:10] = True
    intrinsics = np.array([[60.0, 0, 30], [0, 60.0, 20], [0, 0, 1]])
    augment = transcg_augmentation()
    args = (rgb, depth, gt, mask, intrinsics, (24, 32), 0.3, 1.5)
    plain = make_sample(*args)
    seen_flips = set()
    for seed in range(12):
        first = make_sample(*args, augment=augment, rng=np.random.default_rng(seed))
        again = make_sample(*args, augment=augment, rng=np.random.default_rng(seed))
        for key in ("rgb", "depth", "mask", "intrinsics"):
            assert torch.equal(first[key], again[key])
        cx, cy = first["intrinsics"][0, 2].item(), first["intrinsics"][1, 2].item()
        flip_h, flip_v = cx != plain["intrinsics"][0, 2].item(), cy != plain["intrinsics"][1, 2].item()
        seen_flips.add((flip_h, flip_v))
        dims = [d for d, flipped in ((2, flip_h), (1, flip_v)) if flipped]
        for key in ("depth", "depth_gt", "mask", "loss_mask"):
            expected = plain[key].flip(dims) if dims else plain[key]
            assert torch.equal(first[key], expected), (seed, key)
    assert seen_flips == {(False, False), (True, False), (False, True), (True, True)}


def test_hls_jitter_on_grey_matches_hand_computation():
    grey = np.full((2, 3, 3), 100, np.uint8)
    frame = Frame(grey, np.zeros((2, 3), np.float32), np.zeros((2, 3), np.float32),
                  np.zeros((2, 3), bool), np.zeros((2, 3), bool), np.eye(3))
    out = HLSColourJitter(hue=0.1, lightness=0.2, saturation=0.0)(frame, np.random.default_rng(5))
    u = np.random.default_rng(5).random(3) - 0.5
    expected = int(np.float32(100) + np.float32(u[1] * 0.2 * 256))
    assert (out.rgb == expected).all(), (out.rgb[0, 0], expected)
    assert out.depth is frame.depth


def test_noise_or_blur_draws():
    frame = asymmetric_frame((20, 30))
    blurred = GaussianNoiseOrMotionBlur(noise_p=0.0, blur_sizes=(5,))(frame, np.random.default_rng(2))
    rng = np.random.default_rng(2)
    rng.random(), rng.integers(1)
    kernel = np.zeros((5, 5), np.float32)
    if rng.random() < 0.5:
        kernel[2, :] = 0.2
    else:
        kernel[:, 2] = 0.2
    np.testing.assert_array_equal(blurred.rgb, cv2.filter2D(frame.rgb, -1, kernel))
    noisy = GaussianNoiseOrMotionBlur(noise_p=1.0)(frame, np.random.default_rng(3))
    difference = noisy.rgb.astype(int) - frame.rgb.astype(int)
    assert difference.any()
    unclipped = (frame.rgb > 60) & (frame.rgb < 195)
    same_in_channels = unclipped.all(-1)
    np.testing.assert_array_equal(difference[same_in_channels][:, 0], difference[same_in_channels][:, 1])


# ----------------------------------------------------------------------------- ClearGrasp (real files)
def test_cleargrasp_real_val_matches_direct_reads(cleargrasp_sample):
    dataset = ClearGraspDataset(cleargrasp_sample, "real-val", image_size=SIZE, depth_min=0.0, depth_max=10.0)
    assert [dataset.frame_name(i) for i in range(len(dataset))] == [
        "real-val/d435/000000080", "real-val/d435/000000123", "real-val/d435/000000130"]
    folder = cleargrasp_sample / "real-val" / "d435"
    at = nearest_rows_cols((720, 1280))
    for index, stem in enumerate(["000000080", "000000123", "000000130"]):
        sample = dataset[index]
        raw = direct_exr(folder / f"{stem}-transparent-depth-img.exr")
        gt = direct_exr(folder / f"{stem}-opaque-depth-img.exr")
        mask = cv2.imread(str(folder / f"{stem}-mask.png"), cv2.IMREAD_UNCHANGED) > 0
        rgb = cv2.cvtColor(cv2.imread(str(folder / f"{stem}-transparent-rgb-img.jpg")), cv2.COLOR_BGR2RGB)
        np.testing.assert_array_equal(sample["depth"][0].numpy(), expected_depth(raw[at], 0.0, 10.0))
        np.testing.assert_array_equal(sample["depth_gt"][0].numpy(), expected_depth(gt[at], 0.0, 10.0))
        np.testing.assert_array_equal(sample["mask"][0].numpy(), mask[at])
        gt_valid = np.isfinite(gt[at]) & (gt[at] > 0)
        np.testing.assert_array_equal(sample["loss_mask"][0].numpy(), mask[at] & gt_valid)
        expected_rgb = cv2.resize(rgb, (320, 240), interpolation=cv2.INTER_LINEAR).transpose(2, 0, 1) / 255.0
        np.testing.assert_allclose(sample["rgb"].numpy(), expected_rgb, atol=1e-6)
        np.testing.assert_allclose(
            sample["intrinsics"].numpy(), [[921 / 4, 0, 642 / 4], [0, 921 / 3, 359 / 3], [0, 0, 1]], rtol=1e-6)
    nan_frame = direct_exr(folder / "000000080-opaque-depth-img.exr")[at]
    assert np.isnan(nan_frame).sum() > 5_000
    sample = dataset[0]
    assert (sample["depth_gt"][0].numpy()[np.isnan(nan_frame)] == 0).all()
    assert not sample["loss_mask"][0].numpy()[np.isnan(nan_frame)].any()
    assert 0.42 < sample["depth_gt"][sample["depth_gt"] > 0].min() and sample["depth_gt"].max() < 0.95


def test_training_sample_and_inference_see_identical_network_inputs(cleargrasp_sample):
    """One preprocessing: a real frame read by the loader and the same files given to a trained
    model reach the network as the same tensors, bit for bit (resize, range clip, mask)."""
    depth_min, depth_max = 0.5, 0.9
    sample = ClearGraspDataset(cleargrasp_sample, "real-val", image_size=SIZE, depth_min=depth_min,
                               depth_max=depth_max)[0]
    completer = DepthCompleter(torch.nn.Identity(), SIZE, depth_min, depth_max, aspect="stretch")
    folder = cleargrasp_sample / "real-val" / "d435"
    rgb, depth, mask = completer.check_frame(
        read_rgb(folder / "000000080-transparent-rgb-img.jpg"),
        read_exr_depth(folder / "000000080-transparent-depth-img.exr"),
        read_mask(folder / "000000080-mask.png"),
    )
    rgb_t, depth_t, mask_t = completer.network_inputs([rgb], [depth], [mask])
    assert rgb_t.shape == (1, 3, *SIZE) and depth_t.dtype == torch.float32 and mask_t.dtype == torch.bool
    assert torch.equal(rgb_t[0], sample["rgb"])
    assert torch.equal(depth_t[0], sample["depth"])
    assert torch.equal(mask_t[0], sample["mask"])
    readings = depth_t[depth_t > 0]
    assert 1_000 < readings.numel() < depth_t.numel() and depth_min <= readings.min() <= readings.max() <= depth_max
    assert 0 < mask_t.sum() < mask_t.numel()


def test_cleargrasp_range_zeroes_far_depth(cleargrasp_sample):
    dataset = ClearGraspDataset(cleargrasp_sample, "real-val", image_size=SIZE, depth_min=0.5, depth_max=0.9)
    folder = cleargrasp_sample / "real-val" / "d435"
    gt = direct_exr(folder / "000000123-opaque-depth-img.exr")[nearest_rows_cols((720, 1280))]
    sample = dataset[1]
    np.testing.assert_array_equal(sample["depth_gt"][0].numpy(), expected_depth(gt, 0.5, 0.9))
    assert (gt > 0.9).sum() > 0 and (sample["depth_gt"] > 0.9).sum() == 0


def test_cleargrasp_synthetic_val(cleargrasp_sample):
    dataset = ClearGraspDataset(cleargrasp_sample, "synthetic-val", image_size=SIZE)
    assert len(dataset) == 2
    folder = cleargrasp_sample / "synthetic-val" / "square-plastic-bottle-val"
    at = nearest_rows_cols((1080, 1920))
    sample = dataset[0]
    gt = direct_exr(folder / "depth-imgs-rectified" / "000000000-depth-rectified.exr")
    mask = cv2.imread(str(folder / "segmentation-masks" / "000000000-segmentation-mask.png"), cv2.IMREAD_UNCHANGED) > 0
    np.testing.assert_array_equal(sample["depth_gt"][0].numpy(), gt[at])
    np.testing.assert_array_equal(sample["mask"][0].numpy(), mask[at])
    np.testing.assert_array_equal(sample["depth"][0].numpy(), (gt * (1 - mask))[at])
    assert sample["mask"].any() and (sample["depth"][sample["mask"]] == 0).all()
    camera = json.loads((folder / "json-files" / "000000000-masks.json").read_text())["camera"]["field_of_view"]
    fx = 960 / math.tan(camera["x_axis_rads"] / 2) * 320 / 1920
    fy = 540 / math.tan(camera["y_axis_rads"] / 2) * 240 / 1080
    np.testing.assert_allclose(sample["intrinsics"].numpy(), [[fx, 0, 160], [0, fy, 120], [0, 0, 1]], rtol=1e-6)


def test_cleargrasp_root_layouts(cleargrasp_sample, tmp_path):
    nested = tmp_path / "cleargrasp"
    (nested / "cleargrasp-dataset-test-val").mkdir(parents=True)
    (nested / "cleargrasp-dataset-test-val" / "real-val").symlink_to(cleargrasp_sample / "real-val")
    assert len(ClearGraspDataset(nested, "real-val")) == 3
    expected = r"(?s)no real-test/ folder.*real-test/\{d415,d435\}.*sites.google.com/view/cleargrasp"
    with pytest.raises(DatasetLayoutError, match=expected):
        ClearGraspDataset(nested, "real-test")
    with pytest.raises(DatasetLayoutError, match=r"(?s)no <object>-train/ folders in cleargrasp-dataset-train/"):
        ClearGraspDataModule(cleargrasp_sample).dataset("train")
    with pytest.raises(DatasetLayoutError, match=r"does not exist"):
        ClearGraspDataset(tmp_path / "missing", "real-val")
    with pytest.raises(ValueError, match=r"split must be one of"):
        ClearGraspDataset(cleargrasp_sample, "real")


def test_cleargrasp_datamodule_batches(cleargrasp_sample):
    module = ClearGraspDataModule(
        cleargrasp_sample, val_split="real-val", split="synthetic-val", num_workers=0, batch_size=2)
    batch = next(iter(module.val_dataloader()))
    assert batch["rgb"].shape == (2, 3, 240, 320) and batch["depth"].shape == (2, 1, 240, 320)
    assert batch["intrinsics"].shape == (2, 3, 3)
    assert batch["name"] == ["real-val/d435/000000080", "real-val/d435/000000123"]
    assert len(module.dataset("test")) == 2


def linked_real_val(cleargrasp_sample: Path, tmp_path: Path) -> Path:
    """A real-val/d435 folder of symlinks to the sample files, which a test may then break."""
    folder = tmp_path / "cg" / "real-val" / "d435"
    folder.mkdir(parents=True)
    for path in (cleargrasp_sample / "real-val" / "d435").iterdir():
        (folder / path.name).symlink_to(path)
    return tmp_path / "cg"


def test_missing_and_corrupt_frame_files_name_the_file(cleargrasp_sample, tmp_path):
    root = linked_real_val(cleargrasp_sample, tmp_path)
    folder = root / "real-val" / "d435"
    (folder / "000000080-opaque-depth-img.exr").unlink()
    (folder / "000000123-mask.png").unlink()
    (folder / "000000123-mask.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    dataset = ClearGraspDataset(root, "real-val")
    with pytest.raises(FileNotFoundError, match=r"000000080-opaque-depth-img\.exr: file not found"):
        dataset[0]
    with pytest.raises(CorruptFileError, match=r"000000123-mask\.png: not a decodable image"):
        dataset[1]
    assert dataset[2]["name"] == "real-val/d435/000000130"

    skipping = ClearGraspDataset(root, "real-val", skip_corrupt=True)
    with pytest.warns(UserWarning) as record:
        first = skipping[0]
    assert first["name"] == "real-val/d435/000000130"
    messages = [str(warning.message) for warning in record]
    assert len(messages) == 2
    assert "skipping frame real-val/d435/000000080: " in messages[0] and "opaque-depth-img.exr" in messages[0]
    assert "skipping frame real-val/d435/000000123: " in messages[1] and "mask.png: not a decodable" in messages[1]
    assert skipping.skipped == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert skipping[1]["name"] == "real-val/d435/000000130"
        assert skipping[2]["name"] == "real-val/d435/000000130"
    assert skipping.skipped == 2
    (folder / "000000130-transparent-rgb-img.jpg").unlink()
    with pytest.warns(UserWarning), pytest.raises(RuntimeError, match=r"all 3 frames"):
        skipping[2]


# ----------------------------------------------------------------------------- TransCG
@pytest.fixture(scope="module")
def transcg_fixture(tmp_path_factory, request):
    shared = request.getfixturevalue("transcg_meta")
    intrinsics = {camera: np.load(shared / f"camIntrinsics-{camera}.npy") for camera in ("D435", "L515")}
    scenes = {
        1: ("train", "cluttered", [0, 3], [0]),
        2: ("train", "isolated", [5], [1]),
        7: ("test", "isolated", [2], [2]),
    }
    return write_transcg(tmp_path_factory.mktemp("transcg"), scenes, intrinsics, hw=(720, 1280)), intrinsics


def test_transcg_frames_value_by_value(transcg_fixture):
    fixture, intrinsics = transcg_fixture
    dataset = TransCGDataset(
        fixture.root, "train", image_size=SIZE, depth_min=0.3, depth_max=1.5, treat_all_cluttered=False
    )
    names = [dataset.frame_name(i) for i in range(len(dataset))]
    assert names == ["scene1/0/D435", "scene1/3/D435", "scene1/0/L515", "scene2/5/D435", "scene2/1/L515"]
    at = nearest_rows_cols((720, 1280))
    for index, name in enumerate(names):
        scene, view, camera = name.split("/")
        stored = fixture.frames[(int(scene.removeprefix("scene")), int(view), camera)]
        scale = {"D435": 1000.0, "L515": 4000.0}[camera]
        sample = dataset[index]
        depth = stored.depth_u16[at].astype(np.float32) / np.float32(scale)
        gt = stored.gt_u16[at].astype(np.float32) / np.float32(scale)
        np.testing.assert_array_equal(sample["depth"][0].numpy(), expected_depth(depth, 0.3, 1.5))
        np.testing.assert_array_equal(sample["depth_gt"][0].numpy(), expected_depth(gt, 0.3, 1.5))
        np.testing.assert_array_equal(sample["mask"][0].numpy(), stored.mask_u8[at] == 1)
        gt_valid = (gt >= 0.3) & (gt <= 1.5)
        region = gt_valid if scene == "scene2" else gt_valid & (stored.mask_u8[at] == 1)
        np.testing.assert_array_equal(sample["loss_mask"][0].numpy(), region)
        np.testing.assert_allclose(
            sample["intrinsics"].numpy(), scale_intrinsics(intrinsics[camera], (720, 1280), SIZE), rtol=1e-6)
        expected_rgb = cv2.resize(stored.rgb, (320, 240), interpolation=cv2.INTER_LINEAR).transpose(2, 0, 1) / 255.0
        np.testing.assert_allclose(sample["rgb"].numpy(), expected_rgb, atol=1e-6)
    l515 = dataset[2]["depth_gt"]
    assert 0.3 <= l515[l515 > 0].min() and l515.max() <= 1.5 and (l515 > 1.0).any()
    assert dataset[2]["intrinsics"][0, 0].item() == pytest.approx(902.403 / 4)


def test_transcg_default_depth_range_is_tdcnets(transcg_fixture):
    # TDCNet's configs/train_transcg_val_transcg.yaml: depth_min 0.0, depth_max 10.0. The fixture's
    # ground truth spans 0.2 - 1.7 m: nothing is cut by default, 0.3 - 1.5 cuts both ends.
    fixture, _ = transcg_fixture
    stored = fixture.frames[(1, 0, "D435")]
    gt = stored.gt_u16[nearest_rows_cols((720, 1280))].astype(np.float32) / np.float32(1000.0)
    sample = TransCGDataset(fixture.root, "train", cameras=["D435"], image_size=SIZE)[0]
    np.testing.assert_array_equal(sample["depth_gt"][0].numpy(), gt)
    assert (gt > 1.5).any() and (gt < 0.3).any()
    module = TransCGDataModule(fixture.root, num_workers=0)
    assert (module.depth_min, module.depth_max) == (0.0, 10.0)


def test_transcg_cameras_cluttered_option_and_datamodule(transcg_fixture):
    fixture, _ = transcg_fixture
    assert len(TransCGDataset(fixture.root, "train", cameras=["L515"])) == 2
    # scene2 is isolated: by default (TDCNet / TODE) its loss mask is the object mask too.
    isolated = TransCGDataset(fixture.root, "train", cameras=["D435"])[2]
    assert torch.equal(isolated["loss_mask"], isolated["mask"] & (isolated["depth_gt"] > 0))
    official = TransCGDataset(fixture.root, "train", cameras=["D435"], treat_all_cluttered=False)[2]
    assert torch.equal(official["loss_mask"], official["depth_gt"] > 0)
    assert not torch.equal(official["loss_mask"], isolated["loss_mask"])
    assert TransCGDataModule(fixture.root).treat_all_cluttered
    module = TransCGDataModule(fixture.root, num_workers=0, batch_size=3)
    assert module.dataset("val").split == "test" and len(module.dataset("val")) == 2
    assert module.dataset("train").augment is not None and module.dataset("test").augment is None
    batch = next(iter(module.train_dataloader()))
    assert batch["depth_gt"].shape == (3, 1, 240, 320) and batch["loss_mask"].dtype == torch.bool
    with pytest.raises(ValueError, match=r"cameras must be a non-empty subset"):
        TransCGDataset(fixture.root, "train", cameras=["D415"])
    with pytest.raises(ValueError, match=r"no validation split"):
        TransCGDataset(fixture.root, "val")


def test_transcg_split_logic_on_real_metadata(transcg_meta, tmp_path):
    metadata = json.loads((transcg_meta / "metadata.json").read_text())
    assert len(metadata["train"]) == 78 and len(metadata["test"]) == 52
    write_transcg_metadata_tree(tmp_path, metadata)
    train = TransCGDataset(tmp_path, "train")
    test = TransCGDataset(tmp_path, "test")
    assert len(train) == 34191 and len(test) == 23524
    assert {frame.scene for frame in train.frames} == set(metadata["train"])
    assert {frame.scene for frame in test.frames} == set(metadata["test"])
    assert len(TransCGDataset(tmp_path, "train", cameras=["D435"])) == 17201
    assert len(TransCGDataset(tmp_path, "test", cameras=["L515"])) == 11758
    isolated = {frame.scene for frame in test.frames if frame.isolated}
    assert isolated == set(metadata["test"]) & set(metadata["isolated"])

    scene = metadata["train"][0]
    scene_path = tmp_path / f"scene{scene}" / "metadata.json"
    scene_meta = json.loads(scene_path.read_text())
    scene_meta["D435_valid_perspective_list"].pop()
    scene_path.write_text(json.dumps(scene_meta))
    with pytest.raises(DatasetLayoutError, match=r"17200 train D435 frames but metadata.json says 17201"):
        TransCGDataset(tmp_path, "train")
    scene_path.unlink()
    with pytest.raises(DatasetLayoutError, match=rf"(?s)1 train scene folders.*scene{scene}.*graspnet.net/transcg"):
        TransCGDataset(tmp_path, "train")


def test_transcg_wrong_root_messages(tmp_path):
    expected = r"(?s)does not exist.*metadata.json; camera_intrinsics/1-camIntrinsics-D435.npy.*graspnet.net/transcg"
    with pytest.raises(DatasetLayoutError, match=expected):
        TransCGDataModule(tmp_path / "absent")
    with pytest.raises(DatasetLayoutError, match=r"metadata.json is missing"):
        TransCGDataset(tmp_path, "train")
    (tmp_path / "metadata.json").write_text(json.dumps({"train": [], "test": []}))
    with pytest.raises(DatasetLayoutError, match=r"camera_intrinsics/1-camIntrinsics-D435.npy is missing"):
        TransCGDataset(tmp_path, "train")


def test_transcg_corrupt_frame_and_skip(transcg_fixture, tmp_path):
    fixture, intrinsics = transcg_fixture
    scenes = {1: ("train", "cluttered", [0, 1, 2], [])}
    small = write_transcg(tmp_path / "small", scenes, intrinsics, hw=(72, 128), seed=3)
    (small.root / "scene1" / "1" / "depth1-gt.png").write_bytes(b"")
    with pytest.raises(CorruptFileError, match=r"scene1/1/depth1-gt\.png: empty file"):
        TransCGDataset(small.root, "train")[1]
    skipping = TransCGDataset(small.root, "train", skip_corrupt=True)
    with pytest.warns(UserWarning, match=r"scene1/1/D435"):
        assert skipping[1]["name"] == "scene1/2/D435"
    assert skipping.skipped == 1 and skipping[0]["name"] == "scene1/0/D435"


# ----------------------------------------------------------------------------- STD
STD_SCENES = {"STD-CatKnown": ["train_0-5", "train_10-1", "test_2", "test_10"], "STD-CatNovel": ["test_novel_0-1"]}


@pytest.fixture(scope="module")
def std_fixture(tmp_path_factory):
    root = tmp_path_factory.mktemp("std")
    return root, write_std(root, STD_SCENES, frames_per_scene=1, hw=(720, 1280), gt_hw=(360, 640))


def test_std_frames_value_by_value(std_fixture):
    root, stored = std_fixture
    dataset = STDDataset(root, "catknown-test", image_size=SIZE)
    names = [dataset.frame_name(i) for i in range(len(dataset))]
    assert names == ["STD-CatKnown/test_2/0000", "STD-CatKnown/test_10/0000"]
    sample = dataset[1]
    frame = stored["STD-CatKnown/test_10/0000"]
    full, half = nearest_rows_cols((720, 1280)), nearest_rows_cols((360, 640))
    np.testing.assert_array_equal(sample["depth"][0].numpy(), expected_depth(frame.depth[full], 0.0, 10.0))
    np.testing.assert_array_equal(sample["depth_gt"][0].numpy(), frame.gt[half])
    assert (sample["depth"][0, :24, :32] == 0).all()
    np.testing.assert_array_equal(sample["mask"][0].numpy(), frame.instance_ids[full] != 255)
    np.testing.assert_array_equal(sample["loss_mask"][0].numpy(), frame.instance_ids[full] != 255)
    np.testing.assert_allclose(
        sample["intrinsics"].numpy(), [[918.295 / 4, 0, 639.5 / 4], [0, 917.544 / 3, 359.5 / 3], [0, 0, 1]], rtol=1e-6)
    expected_rgb = cv2.resize(frame.rgb, (320, 240), interpolation=cv2.INTER_LINEAR).transpose(2, 0, 1) / 255.0
    np.testing.assert_allclose(sample["rgb"].numpy(), expected_rgb, atol=1e-6)


@pytest.mark.parametrize("materials, codes", [(["transparent"], {2}), (["specular"], {3}), (["diffuse"], {0, 1}),
                                              (["transparent", "specular"], {2, 3})])
def test_std_material_masks(std_fixture, materials, codes):
    root, stored = std_fixture
    sample = STDDataset(root, "catnovel-test", materials=materials, image_size=SIZE)[0]
    frame = stored["STD-CatNovel/test_novel_0-1/0000"]
    ids = frame.instance_ids[nearest_rows_cols((720, 1280))]
    enabled = [index for index, material in frame.materials.items() if material in codes]
    np.testing.assert_array_equal(sample["mask"][0].numpy(), np.isin(ids, enabled))
    assert sample["mask"].any()


def test_std_scene_splits_and_datamodule(std_fixture, tmp_path):
    root, _ = std_fixture
    module = STDDataModule(root, num_workers=0, batch_size=2)
    names = [f.name for f in module.dataset("train").frames]
    assert names == ["STD-CatKnown/train_0-5/0000", "STD-CatKnown/train_10-1/0000"]
    assert module.dataset("train").augment is not None and module.dataset("val").augment is None
    listed = STDDataset(root, "catknown-train", catknown_train_scenes=["test_10", "train_0-5"])
    assert [f.name for f in listed.frames] == ["STD-CatKnown/test_10/0000", "STD-CatKnown/train_0-5/0000"]
    with pytest.raises(ValueError, match=r"scenes \['test_99'\] are not in the subset"):
        STDDataset(root, "catknown-test", catknown_test_scenes=["test_99"])
    expected = r"(?s)no scene folder of STD-CatKnown/ matches 'val_\*'.*catknown_train_scenes"
    with pytest.raises(DatasetLayoutError, match=expected):
        STDDataset(root, "catknown-train", catknown_train_scenes="val_*")
    expected = r"(?s)neither STD-CatKnown/ nor STD-CatNovel/.*NNNN_depth_415.exr.*PKU-EPIC/DREDS"
    with pytest.raises(DatasetLayoutError, match=expected):
        STDDataModule(tmp_path)
    with pytest.raises(ValueError, match=r"materials must be a non-empty subset"):
        STDDataset(root, "catnovel-test", materials=["glass"])


def test_std_meta_parsing_and_bad_meta(tmp_path):
    (tmp_path / "a_meta.txt").write_text("1 4 cup_1 cup 0.12 2 1 0 0 0 0.1 0.2 0.3\n\n7 2 3\n")
    assert parse_meta(tmp_path / "a_meta.txt") == [(1, 2), (7, 3)]
    (tmp_path / "b_meta.txt").write_text("1 4 cup_1 cup 0.12 glass 1 0 0 0\n")
    with pytest.raises(CorruptFileError, match=r"b_meta\.txt: line 1"):
        parse_meta(tmp_path / "b_meta.txt")
    with pytest.raises(FileNotFoundError, match=r"c_meta\.txt"):
        parse_meta(tmp_path / "c_meta.txt")


# ----------------------------------------------------------------------------- Hydra configs
@pytest.mark.parametrize("name, module_type", [("transcg", TransCGDataModule), ("cleargrasp", ClearGraspDataModule),
                                               ("std", STDDataModule)])
def test_data_configs_instantiate(name, module_type, cleargrasp_sample, transcg_fixture, std_fixture):
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    roots = {"transcg": transcg_fixture[0].root, "cleargrasp": cleargrasp_sample, "std": std_fixture[0]}
    config_dir = Path(__file__).resolve().parents[1] / "conf" / "data"
    with initialize_config_dir(config_dir=str(config_dir), version_base="1.3"):
        assert OmegaConf.is_missing(compose(config_name=name), "root")
        config = compose(config_name=name, overrides=[f"root={roots[name]}", "num_workers=0"])
    assert list(config.image_size) == [240, 320] and config.batch_size == 8
    assert config.depth_max > config.depth_min >= 0
    module = instantiate(config)
    assert isinstance(module, module_type)
    sample = module.dataset("val")[0]
    assert sample["rgb"].shape == (3, 240, 320) and sample["intrinsics"].shape == (3, 3)
