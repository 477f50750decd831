"""Bring a stored run config of an older version to today's fusion config, so its checkpoint loads.

Until the block factory, a checkpoint's config (``hyper_parameters["config"]``, the resolved run
config) described a fusion node field by field::

    {_target_: htmnet.models.BottleneckFusion, channels: [...], depth: 4, head_dim: 24,
     mlp_ratio: 4.0, d_state: 16, d_conv: 4, expand: 2, mamba_residual: false, dropout: 0.0}

Today the block count is ``num_blocks`` and the block settings are one factory node, ``block``
(``conf/fusion/*.yaml``, ``bfm.block`` of ``conf/train.yaml``)::

    {_target_: htmnet.models.BottleneckFusion, channels: [...], num_blocks: 4,
     block: {_target_: htmnet.models.bfm.transmamba_block, _partial_: true, head_dim: 24, ...}}

The weights are named as before (``fusion.bottleneck.blocks.N`` / ``fusion.stages.S.blocks.N``),
so the upgraded config rebuilds the network the stored state dict fits.
"""
from __future__ import annotations

from typing import Any

from htmnet.models.bfm import transmamba_block
from htmnet.models.fusion import FUSIONS_WITH_BLOCKS

BLOCK_TARGET = f"{transmamba_block.__module__}.{transmamba_block.__qualname__}"
# the keys of an old fusion node that are not block settings
NOT_BLOCK_SETTINGS = ("_target_", "channels", "depth")


def _upgrade_fusion_node(node: dict[str, Any]) -> dict[str, Any]:
    settings = {key: value for key, value in node.items() if key not in NOT_BLOCK_SETTINGS}
    return {"_target_": node["_target_"], "channels": node["channels"], "num_blocks": node["depth"],
            "block": {"_target_": BLOCK_TARGET, "_partial_": True, **settings}}


def upgrade_fusion_config(config: Any) -> Any:
    """``config`` (a stored run config, or any part of it) with every old-style fusion node upgraded.

    A node is old-style when its ``_target_`` is ``BottleneckFusion`` or ``LayerwiseFusion`` and
    it has ``depth``; it may sit anywhere (``model.fusion``, ``model.net.fusion`` of the default
    job's SensorMergeNet, the top-level ``fusion``). Everything else is returned as it is; the
    input is not changed. A config of today comes back equal.
    """
    if isinstance(config, dict):
        upgraded = {key: upgrade_fusion_config(value) for key, value in config.items()}
        if str(upgraded.get("_target_", "")).rsplit(".", 1)[-1] in FUSIONS_WITH_BLOCKS and "depth" in upgraded:
            return _upgrade_fusion_node(upgraded)
        return upgraded
    if isinstance(config, list):
        return [upgrade_fusion_config(value) for value in config]
    return config
