"""Datasets and DataModules: the built-in synthetic scenes and TransCG, ClearGrasp, STD, ClearPose."""
from htmnet.data.cleargrasp import ClearGraspDataModule, ClearGraspDataset
from htmnet.data.clearpose import ClearPoseDataModule, ClearPoseDataset
from htmnet.data.datamodule import DepthDataModule
from htmnet.data.io import DatasetLayoutError, read_depth_any, write_exr_depth
from htmnet.data.sample import SAMPLE_KEYS
from htmnet.data.std import STDDataModule, STDDataset
from htmnet.data.synthetic import SyntheticDataModule, SyntheticTabletopDataset
from htmnet.data.transcg import TransCGDataModule, TransCGDataset
from htmnet.data.transforms import FrameDataset, make_sample, scale_intrinsics, transcg_augmentation

__all__ = [
    "SAMPLE_KEYS",
    "ClearGraspDataModule",
    "ClearGraspDataset",
    "ClearPoseDataModule",
    "ClearPoseDataset",
    "DatasetLayoutError",
    "DepthDataModule",
    "FrameDataset",
    "STDDataModule",
    "STDDataset",
    "SyntheticDataModule",
    "SyntheticTabletopDataset",
    "TransCGDataModule",
    "TransCGDataset",
    "make_sample",
    "read_depth_any",
    "scale_intrinsics",
    "transcg_augmentation",
    "write_exr_depth",
]
