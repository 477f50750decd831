"""Datasets and DataModules: the built-in synthetic scenes and TransCG, ClearGrasp, STD, ClearPose."""
from htmnet.data.cleargrasp import ClearGraspDataModule, ClearGraspDataset
from htmnet.data.clearpose import ClearPoseDataModule, ClearPoseDataset
from htmnet.data.datamodule import DepthDataModule
from htmnet.data.io import DatasetLayoutError, read_depth_any, write_exr_depth
from htmnet.data.preprocess import NetworkInput, prepare_frame, working_size
from htmnet.data.real import FrameDataset, RealDataModule
from htmnet.data.sample import SAMPLE_KEYS, build_sample
from htmnet.data.std import STDDataModule, STDDataset
from htmnet.data.synthetic import SyntheticDataModule, SyntheticTabletopDataset
from htmnet.data.transcg import TransCGDataModule, TransCGDataset
from htmnet.data.transforms import make_sample, transcg_augmentation

__all__ = [
    "SAMPLE_KEYS",
    "ClearGraspDataModule",
    "ClearGraspDataset",
    "ClearPoseDataModule",
    "ClearPoseDataset",
    "DatasetLayoutError",
    "DepthDataModule",
    "FrameDataset",
    "NetworkInput",
    "RealDataModule",
    "STDDataModule",
    "STDDataset",
    "SyntheticDataModule",
    "SyntheticTabletopDataset",
    "TransCGDataModule",
    "TransCGDataset",
    "build_sample",
    "make_sample",
    "prepare_frame",
    "read_depth_any",
    "transcg_augmentation",
    "working_size",
    "write_exr_depth",
]
