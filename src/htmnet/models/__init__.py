"""HTMNet's model family: encoder, fusion, decoder, their building blocks, and the baselines.

Every class is a plain ``nn.Module``; the Hydra groups ``encoder``, ``fusion``, ``decoder`` and
``model`` (conf/) name them by ``_target_``. ``python -m htmnet.models.summary`` prints the
parameter count of every variant.
"""
from htmnet.models.baselines import InpaintBaseline, RawDepthBaseline
from htmnet.models.bfm import BottleneckFusionModule, TransMambaBlock
from htmnet.models.decoder import FusionDecoder
from htmnet.models.encoder import DualBranchEncoder
from htmnet.models.fusion import AdditionFusion, BottleneckFusion, LayerwiseFusion
from htmnet.models.htmnet import HTMNet
from htmnet.models.mamba import Mamba
from htmnet.models.msfm import MultiScaleFusionModule
from htmnet.models.sensor_merge import SensorMergeNet

__all__ = [
    "HTMNet",
    "SensorMergeNet",
    "DualBranchEncoder",
    "AdditionFusion",
    "BottleneckFusion",
    "LayerwiseFusion",
    "FusionDecoder",
    "MultiScaleFusionModule",
    "TransMambaBlock",
    "BottleneckFusionModule",
    "Mamba",
    "RawDepthBaseline",
    "InpaintBaseline",
]
