"""ClearPose loader: the real shared frame value by value, and a fixture of the full layout."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from htmnet.core.errors import CorruptFileError, UserInputError
from htmnet.data.clearpose import SPLITS, ClearPoseDataModule, ClearPoseDataset
from htmnet.data.io import DatasetLayoutError
from tests.helpers.fixtures import write_clearpose, write_clearpose_metadata

TRAIN_SCENES = [(1, s) for s in (1, 2, 3, 4)] + [(n, s) for n in (4, 5, 6, 7) for s in (1, 2, 3, 4, 5)]
TEST_SCENES = (
    [(2, 1), (2, 3), (3, 2)]  # heavy occlusion: every scene folder of sets 2 and 3
    + [(1, 5)] + [(n, 6) for n in (4, 5, 6, 7)]  # new background
    + [(8, s) for s in (1, 2, 3, 4, 5, 6)] + [(9, s) for s in (7, 8, 9, 10, 11, 12)]
)
# pixels per label id of the real frame 010000 (ids 1-14, set-1 glassware), counted once from label.png
REAL_LABEL_COUNTS = {1: 876, 2: 485, 3: 150, 4: 3041, 5: 3516, 6: 1146, 7: 1126, 8: 2101, 9: 2442, 10: 2483,
                     11: 533, 12: 1075, 13: 267, 14: 1100}
L515_INTRINSICS = np.array([[607.5, 0.0, 321.25], [0.0, 607.75, 242.5], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def clearpose_root(tmp_path_factory) -> tuple[Path, dict]:
    """Every scene of the documented train and test splits, one or two tiny frames each; one
    frame stores its depth with factor_depth 4000 instead of 1000."""
    root = tmp_path_factory.mktemp("clearpose")
    scenes = {scene: ["000000"] for scene in TRAIN_SCENES + TEST_SCENES}
    scenes[(1, 1)] = ["000000", "000005"]
    stored = write_clearpose(root, scenes, factors={"000005": 4000.0})
    return root, stored


@pytest.fixture(scope="module")
def real_frame_root(clearpose_sample, clearpose_root, tmp_path_factory) -> Path:
    """The shared real frame as set1/scene1/010000 beside the fixture's other train scenes, with
    a metadata.mat written in the real format (the sample has none)."""
    root = tmp_path_factory.mktemp("clearpose-real")
    fixture_root, _ = clearpose_root
    for set_id, scene in TRAIN_SCENES[1:]:
        target = root / f"set{set_id}" / f"scene{scene}"
        target.parent.mkdir(parents=True, exist_ok=True)
        target.symlink_to(fixture_root / f"set{set_id}" / f"scene{scene}", target_is_directory=True)
    scene = root / "set1" / "scene1"
    scene.mkdir(parents=True)
    for suffix in ("color", "depth", "depth_true", "label"):
        (scene / f"010000-{suffix}.png").symlink_to(clearpose_sample / "set1" / "scene1" / f"010000-{suffix}.png")
    write_clearpose_metadata(scene / "metadata.mat", {"010000": (L515_INTRINSICS, 1000.0, list(range(1, 15)))})
    return root


def test_real_frame_value_by_value(real_frame_root, clearpose_sample):
    dataset = ClearPoseDataset(real_frame_root, "train", image_size=(480, 640))
    assert dataset.frame_name(0) == "set1/scene1/010000"
    sample = dataset[0]
    source = clearpose_sample / "set1" / "scene1" / "010000-"
    raw_u16 = cv2.imread(f"{source}depth.png", cv2.IMREAD_UNCHANGED)
    gt_u16 = cv2.imread(f"{source}depth_true.png", cv2.IMREAD_UNCHANGED)
    labels = cv2.imread(f"{source}label.png", cv2.IMREAD_UNCHANGED)
    raw, gt, mask = sample["depth"][0].numpy(), sample["depth_gt"][0].numpy(), sample["mask"][0].numpy()
    np.testing.assert_array_equal(raw, raw_u16.astype(np.float32) / np.float32(1000))
    np.testing.assert_array_equal(gt, gt_u16.astype(np.float32) / np.float32(1000))
    assert {int(k): int((labels == k).sum()) for k in range(1, 15)} == REAL_LABEL_COUNTS
    assert mask.sum() == sum(REAL_LABEL_COUNTS.values()) == 20_341
    np.testing.assert_array_equal(mask, labels > 0)
    # the shared README's measurements: raw = gt outside the objects; on them the L515 reads
    # through the glass, 31 mm behind it (median), and never misses in this frame
    np.testing.assert_array_equal(raw[~mask], gt[~mask])
    assert (raw[mask] > 0).all() and (gt[mask] > 0).all()
    assert float(np.median(raw[mask] - gt[mask])) == pytest.approx(0.031, abs=1e-3)
    assert int((gt == 0).sum()) == 8054
    np.testing.assert_allclose(sample["intrinsics"].numpy(), L515_INTRINSICS, rtol=1e-6)
    rgb = cv2.cvtColor(cv2.imread(f"{source}color.png"), cv2.COLOR_BGR2RGB).transpose(2, 0, 1) / 255.0
    np.testing.assert_allclose(sample["rgb"].numpy(), rgb, atol=1e-6)
    torch.testing.assert_close(sample["loss_mask"], sample["mask"] & (sample["depth_gt"] > 0))

    small = ClearPoseDataset(real_frame_root, "train", image_size=(240, 320), opaque_ids=[4, 5])[0]
    np.testing.assert_allclose(small["intrinsics"][:2].numpy(), L515_INTRINSICS[:2] / 2, rtol=1e-6)
    full_without = ClearPoseDataset(real_frame_root, "train", image_size=(480, 640), opaque_ids=[4, 5])[0]
    assert int(full_without["mask"].sum()) == 20_341 - 3041 - 3516


def test_splits_scenes_and_per_frame_metadata(clearpose_root):
    root, stored = clearpose_root
    names = {split: [ClearPoseDataset(root, split).frame_name(i) for i in range(len(ClearPoseDataset(root, split)))]
             for split in ("train", "heavy-occlusion", "new-background", "translucent-cover")}
    assert names["train"][:3] == ["set1/scene1/000000", "set1/scene1/000005", "set1/scene2/000000"]
    assert len(names["train"]) == 2 + 3 + 4 * 5
    assert names["heavy-occlusion"] == ["set2/scene1/000000", "set2/scene3/000000", "set3/scene2/000000"]
    assert names["new-background"] == ["set1/scene5/000000"] + [f"set{n}/scene6/000000" for n in (4, 5, 6, 7)]
    assert names["translucent-cover"] == ["set8/scene4/000000", "set9/scene7/000000", "set9/scene8/000000"]
    test = ClearPoseDataset(root, "test")
    assert len(test) == 20 == sum(len(ClearPoseDataset(root, s)) for s in SPLITS if s not in ("train", "test"))
    assert not set(names["train"]) & {test.frame_name(i) for i in range(len(test))}

    dataset = ClearPoseDataset(root, "train", image_size=(24, 32), opaque_ids=[3])
    for index in (0, 1):  # factor_depth 1000 and 4000, read per frame from metadata.mat
        frame = stored[dataset.frame_name(index)]
        sample = dataset[index]
        at = (np.arange(24)[:, None] * 2, np.arange(32)[None, :] * 2)  # nearest 48x64 -> 24x32
        gt = frame.gt_u16[at].astype(np.float32) / np.float32(frame.factor_depth)
        np.testing.assert_array_equal(sample["depth_gt"][0].numpy(), gt)
        np.testing.assert_array_equal(sample["mask"][0].numpy(), np.isin(frame.labels[at], [1, 2, 4]))
        expected_k = frame.intrinsics.copy()
        expected_k[:2] /= 2
        np.testing.assert_allclose(sample["intrinsics"].numpy(), expected_k, rtol=1e-6)
    assert stored[dataset.frame_name(1)].factor_depth == 4000.0
    assert 0.4 <= float(dataset[1]["depth_gt"].max()) <= 1.6 + 1e-6  # metres, not quarter-millimetres / 1000


def test_datamodule_config_and_errors(clearpose_root, tmp_path):
    from hydra import compose, initialize_config_dir
    from hydra.utils import instantiate

    root, _ = clearpose_root
    config_dir = Path(__file__).resolve().parents[1] / "conf"
    with initialize_config_dir(config_dir=str(config_dir), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["experiment=clearpose", f"data.root={root}",
                                                      "data.split=new-background", "data.num_workers=0"])
    module = instantiate(cfg.data)
    assert isinstance(module, ClearPoseDataModule) and (cfg.metrics.depth_min, cfg.metrics.depth_max) == (0.0, 10.0)
    assert module.dataset("test").split == "new-background" and module.dataset("train").augment is not None
    batch = next(iter(module.test_dataloader()))
    assert batch["depth_gt"].shape == (5, 1, 240, 320) and batch["mask"].dtype == torch.bool

    with pytest.raises(UserInputError, match=r"^split: ClearPose splits are .*'new-background'"):  # eval.py: data.split
        ClearPoseDataModule(root, split="new_background")
    with pytest.raises(DatasetLayoutError, match=r"(?s)no set1/ ... set9/.*github.com/opipari/ClearPose"):
        ClearPoseDataset(tmp_path, "train")
    partial = tmp_path / "partial"
    write_clearpose(partial, {(1, 1): ["000000"]})
    with pytest.raises(DatasetLayoutError, match=r"train split needs scene folders that are missing: set1/scene2"):
        ClearPoseDataset(partial, "train")
    broken = tmp_path / "broken" / "set8"
    for scene in (2, 3):
        (broken / f"scene{scene}").parent.mkdir(parents=True, exist_ok=True)
        (broken / f"scene{scene}").symlink_to(root / "set8" / f"scene{scene}", target_is_directory=True)
    (broken / "scene1").mkdir()
    for suffix in ("color", "depth", "depth_true", "label"):
        (broken / "scene1" / f"000000-{suffix}.png").symlink_to(root / "set8" / "scene1" / f"000000-{suffix}.png")
    dataset = ClearPoseDataset(tmp_path / "broken", "opaque-objects")
    with pytest.raises(FileNotFoundError, match=r"set8/scene1/metadata.mat"):
        dataset[0]
    write_clearpose_metadata(broken / "scene1" / "metadata.mat", {"000001": (np.eye(3), 1000.0, [1])})
    with pytest.raises(CorruptFileError, match=r"metadata.mat.*no entry for frame 000000"):
        dataset[0]
    with pytest.warns(UserWarning, match="skipping frame set8/scene1/000000"):
        skipped = ClearPoseDataset(tmp_path / "broken", "opaque-objects", skip_corrupt=True)[0]
    assert skipped["name"] == "set8/scene2/000000"
