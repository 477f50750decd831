"""Every network of the paper's tables and the default model run forward, the full loss and
backward on the meta device (shapes only, nothing computed): a tensor created on the CPU inside
a forward pass, which a GPU run would trip over, fails here without a GPU."""
from __future__ import annotations

import pytest
import torch
from hydra.utils import instantiate

from htmnet.models.sensor_merge import MergedDepth, output_depth
from htmnet.models.variants import VARIANTS
from htmnet.train.losses import DepthCompletionLoss
from tests.helpers.pipeline import compose_config

META = torch.device("meta")
IMAGE_SIZE = (64, 96)
NETWORKS = [key for key, variant in VARIANTS.items() if variant.model == "htmnet"]
"""The baselines have no parameters, and OpenCV's inpainting runs on the host by design."""


def _forward_loss_backward(net: torch.nn.Module, loss: DepthCompletionLoss) -> None:
    net = net.to(META)
    rgb, depth = torch.rand(2, 3, *IMAGE_SIZE, device=META), torch.rand(2, 1, *IMAGE_SIZE, device=META)
    mask = torch.ones(2, 1, *IMAGE_SIZE, dtype=torch.bool, device=META)
    intrinsics = torch.eye(3, device=META).expand(2, 3, 3)
    output = net(rgb, depth, mask)
    pred = output_depth(output)
    assert pred.device == META and pred.shape == (2, 1, *IMAGE_SIZE)
    trust = {}
    if isinstance(output, MergedDepth):  # the default model: its trust and completion enter the loss
        trust = {"trust_logit": output.trust_logit, "reading": depth, "completion": output.completion}
    parts = loss(pred, depth, mask, intrinsics, **trust)
    assert all(value.device == META for value in parts.values())
    parts["loss"].backward()
    missing = [name for name, parameter in net.named_parameters() if parameter.grad is None]
    assert not missing and any(True for _ in net.parameters())
    assert all(parameter.grad.device == META for parameter in net.parameters())


@pytest.mark.parametrize("key", NETWORKS)
@pytest.mark.slow
def test_variant_runs_forward_loss_and_backward_on_the_meta_device(key):
    with META:
        net = VARIANTS[key].build(IMAGE_SIZE)
    _forward_loss_backward(net, DepthCompletionLoss())


@pytest.mark.slow
def test_default_model_runs_forward_loss_and_backward_on_the_meta_device(tmp_path):
    cfg = compose_config("train", [f"data.image_size=[{IMAGE_SIZE[0]},{IMAGE_SIZE[1]}]"], tmp_path)
    assert cfg.model._target_ == "htmnet.models.SensorMergeNet"
    with META:
        net = instantiate(cfg.model)
    _forward_loss_backward(net, instantiate(cfg.loss))
