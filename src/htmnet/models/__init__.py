"""HTMNet's model family: encoder, fusion, decoder, their building blocks, and the baselines.

Every class is a plain ``nn.Module``; the Hydra groups ``encoder``, ``fusion``, ``decoder`` and
``model`` (conf/) name them by ``_target_``. The paper's variants are named once in
:mod:`htmnet.models.variants`; ``python -m htmnet.models.summary`` prints the parameter count of
every variant. :func:`upgrade_fusion_config` brings the fusion node of an older checkpoint's
stored config to today's form.
"""
from htmnet.models.baselines import InpaintBaseline, RawDepthBaseline
from htmnet.models.bfm import BottleneckFusionModule, TransMambaBlock, transmamba_block
from htmnet.models.config_upgrade import upgrade_fusion_config
from htmnet.models.decoder import FusionDecoder
from htmnet.models.encoder import DualBranchEncoder
from htmnet.models.fusion import AdditionFusion, BottleneckFusion, LayerwiseFusion
from htmnet.models.htmnet import HTMNet
from htmnet.models.mamba import Mamba
from htmnet.models.msfm import MultiScaleFusionModule
from htmnet.models.parameters import count_parameters
from htmnet.models.sensor_merge import SensorMergeNet
from htmnet.models.variants import VARIANTS, Variant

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
    "transmamba_block",
    "Mamba",
    "RawDepthBaseline",
    "InpaintBaseline",
    "Variant",
    "VARIANTS",
    "count_parameters",
    "upgrade_fusion_config",
]
