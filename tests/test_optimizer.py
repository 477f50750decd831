"""The optimiser the LightningModule builds: mamba_ssm's no-weight-decay parameters get none."""
from __future__ import annotations

import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from htmnet.train.module import DepthCompletionModule
from tests.helpers import REPO_ROOT


def test_flagged_mamba_parameters_are_not_decayed():
    with initialize_config_dir(config_dir=str(REPO_ROOT / "conf"), version_base="1.3"):
        cfg = compose(config_name="train", overrides=["model=htmnet", "data.image_size=[32,48]", "bfm.depth=2"])
    net = instantiate(cfg.model)
    module = DepthCompletionModule(net, optimizer=instantiate(cfg.optimizer), scheduler=instantiate(cfg.scheduler))
    optimizer = module.configure_optimizers()["optimizer"]
    assert isinstance(optimizer, torch.optim.AdamW)
    decayed, undecayed = optimizer.param_groups
    assert decayed["weight_decay"] == cfg.optimizer.weight_decay == 0.01 and undecayed["weight_decay"] == 0.0
    names = {id(p): name for name, p in net.named_parameters()}
    flagged = sorted(names[id(p)] for p in undecayed["params"])
    # two blocks in the bottleneck, each one Mamba mixer with A_log and D
    assert flagged == [f"fusion.bottleneck.blocks.{i}.mamba.{n}" for i in (0, 1) for n in ("A_log", "D")]
    assert len(decayed["params"]) + len(undecayed["params"]) == len(list(net.parameters()))

    # One step with zero gradients: AdamW's decay alone moves parameters, and only the decayed ones.
    a_log = net.fusion.bottleneck.blocks[0].mamba.A_log
    weight = net.fusion.bottleneck.blocks[0].mamba.in_proj.weight
    before_a, before_w = a_log.detach().clone(), weight.detach().clone()
    for parameter in net.parameters():
        parameter.grad = torch.zeros_like(parameter)
    optimizer.step()
    assert torch.equal(a_log, before_a)
    torch.testing.assert_close(weight, before_w * (1 - 1e-3 * 0.01))
