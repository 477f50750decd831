"""Every option of every config group composes, resolves and (for the model groups) builds."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from hydra.utils import instantiate
from omegaconf import OmegaConf

from htmnet.models.sensor_merge import output_depth
from tests.helpers import REPO_ROOT

CONF = REPO_ROOT / "conf"
GROUPS = ("data", "model", "encoder", "fusion", "decoder", "loss", "optimizer", "scheduler", "trainer",
          "logger", "callbacks", "debug", "experiment", "sweep")
REAL_DATASETS = ("transcg", "cleargrasp", "std", "clearpose")


def options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONF / group).glob("*.yaml"))


def compose_train(overrides: list[str], config_name: str = "train"):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name=config_name, overrides=overrides)


def resolve(cfg) -> dict:
    # ${hydra:...} resolvers need a live HydraConfig; give the paths concrete values instead.
    cfg.paths.root_dir = str(REPO_ROOT)
    cfg.paths.output_dir = "/tmp/htmnet-test-output"
    return OmegaConf.to_container(cfg, resolve=True)


CASES = [(group, option) for group in GROUPS for option in options(group)]


def test_every_group_has_options():
    for group in GROUPS:
        assert options(group), f"config group {group} is empty"


@pytest.mark.parametrize("group,option", CASES, ids=[f"{g}={o}" for g, o in CASES])
@pytest.mark.slow
def test_every_option_composes_and_resolves(group: str, option: str):
    overrides = [f"{group}={option}"]
    cfg = compose_train(overrides)
    if cfg.data.get("root", "") == "???":
        cfg.data.root = "/data/does-not-matter"
    resolved = resolve(cfg)
    for key in ("data", "model", "trainer", "loss", "optimizer"):
        assert key in resolved
    if group == "experiment":
        dataset = option.removesuffix("_long")  # synthetic_long: the default job's recipe, longer
        assert dataset in cfg.data._target_.lower()
        if dataset != "synthetic":
            assert list(cfg.data.image_size) == [240, 320]
            assert cfg.trainer.max_epochs == 40


@pytest.mark.parametrize("fusion", options("fusion"))
@pytest.mark.parametrize("decoder", options("decoder"))
@pytest.mark.slow
def test_every_model_variant_builds_from_config(fusion: str, decoder: str):
    cfg = compose_train([f"fusion={fusion}", f"decoder={decoder}", "data.image_size=[64,80]", "bfm.depth=2"])
    net = instantiate(cfg.model)
    out = output_depth(net(torch.rand(1, 3, 64, 80), torch.rand(1, 1, 64, 80), None))
    assert out.shape == (1, 1, 64, 80)


@pytest.mark.parametrize("model", ["raw_depth", "inpaint"])
def test_baselines_build_from_config(model: str):
    net = instantiate(compose_train([f"model={model}"]).model)
    depth = torch.rand(1, 1, 16, 16) + 0.5
    assert net(torch.rand(1, 3, 16, 16), depth, None).shape == (1, 1, 16, 16)


def test_paper_command_sets_depth():
    cfg = compose_train(["fusion=layerwise", "bfm.depth=6"])
    assert cfg.bfm.depth == 6 and cfg.fusion.num_blocks == 6  # the layer-wise fusion reads it too
    assert cfg.fusion._target_.endswith("LayerwiseFusion")
    cfg = compose_train(["bfm.depth=6"])
    assert cfg.fusion.num_blocks == 6


def test_unknown_option_and_key_fail_clearly():
    with pytest.raises(ConfigCompositionException, match="fusion"):
        compose_train(["fusion=does_not_exist"])
    with pytest.raises(ConfigCompositionException, match="nonexistent_key"):
        compose_train(["bfm.nonexistent_key=3"])


def test_eval_config_has_no_training_callbacks():
    cfg = compose_train(["model=inpaint"], config_name="eval")
    assert cfg.task_name == "eval"
    assert cfg.callbacks.model_checkpoint is None
    assert cfg.logger is None


def test_sweep_group_reads_sweeps_folder():
    assert (CONF / "sweep").resolve() == (REPO_ROOT / "sweeps").resolve()
    assert Path(REPO_ROOT / "sweeps").is_dir()


def test_transcg_experiment_uses_tdcnets_depth_range_and_keeps_the_old_one_reachable():
    cfg = compose_train(["experiment=transcg", "data.root=/data/transcg"])
    assert (cfg.data.depth_min, cfg.data.depth_max) == (0.0, 10.0)
    assert (cfg.metrics.depth_min, cfg.metrics.depth_max) == (0.0, 10.0)
    assert cfg.data.treat_all_cluttered is True  # TDCNet and TODE treat every scene as cluttered
    cfg = compose_train(["experiment=transcg", "data.root=/data/transcg", "data.depth_min=0.3", "data.depth_max=1.5"])
    assert (cfg.metrics.depth_min, cfg.metrics.depth_max) == (0.3, 1.5)


@pytest.mark.slow
def test_bfm_overrides_that_change_nothing_are_refused():
    from htmnet.app.pipeline import check_bfm_overrides
    from htmnet.core.errors import UserInputError

    for fusion in ("bottleneck", "layerwise"):
        overrides = [f"fusion={fusion}", "bfm.depth=6"]
        check_bfm_overrides(compose_train(overrides), overrides)  # both build bfm.depth blocks
    overrides = ["fusion=none", "bfm.depth=6"]
    with pytest.raises(UserInputError, match=r"bfm.depth: AdditionFusion builds no Transformer-Mamba block"):
        check_bfm_overrides(compose_train(overrides), overrides)
    overrides = ["model=inpaint", "bfm.head_dim=8"]
    with pytest.raises(UserInputError, match=r"bfm.head_dim: .*InpaintBaseline builds no Transformer-Mamba block"):
        check_bfm_overrides(compose_train(overrides), overrides)
    overrides = ["ckpt_path=/runs/last.ckpt", "bfm.depth=2"]
    with pytest.raises(UserInputError, match=r"eval.py takes the network from ckpt_path"):
        check_bfm_overrides(compose_train(overrides, config_name="eval"), overrides)
    check_bfm_overrides(compose_train(["fusion=none"]), ["fusion=none"])


@pytest.mark.parametrize("overrides,node,expected", [
    (["model=htmnet", "fusion=layerwise", "bfm.depth=0"], "fusion",
     "error: bfm.depth must be >= 1 (the number of fusion blocks), got 0"),
    (["data.num_val=0"], "data", "error: SyntheticDataModule: data.num_val must be >= 1, got 0"),
    (["data.aspect=wide"], "data", "error: data.aspect must be keep or stretch, got 'wide'"),
    (["data.batch_size=0"], "data", "error: data.batch_size must be an integer >= 1, got 0"),
    # decoder.encoder_channels is ${encoder.channels}: the key a user sets is named
    (["model=htmnet", "decoder.up_channels=[8,8]"], "model",
     "error: FusionDecoder: encoder.channels ([24, 48, 96, 192]) and decoder.up_channels ([8, 8]) "
     "need four entries"),
    (["encoder.channels=[1,2,3]"], "model", "error: DualBranchEncoder: encoder.channels must be (c, 2c, 4c, 8c), "
     "got [1, 2, 3]"),
    # the block factory's head_dim: fusion.block is ${bfm.block}, whose head_dim is ${..head_dim}
    (["fusion=layerwise", "bfm.head_dim=16"], "model", "error: bfm.head_dim=16 must divide every fused width "
     "(here 24); choose a divisor of the encoder's first width, e.g. 24, 12 or 8"),
    (["model=htmnet", "decoder.msfm_reduction=100"], "model",
     "error: MultiScaleFusionModule: need 1 <= decoder.msfm_reduction <= channels=48, got 100"),
    (["model=inpaint", "model.radius=0"], "model", "error: InpaintBaseline: model.radius must be positive, got 0"),
    (["model.feature_layer=decoder.nope"], "model", "error: SensorMergeNet: model.feature_layer='decoder.nope' is "
     "not a layer of HTMNet (FusionDecoder has no attribute `nope`)"),
    (["loss.alpha=-1"], "loss", "error: DepthCompletionLoss: loss.alpha, loss.outside_weight, loss.trust_weight, "
     "loss.trust_tolerance, loss.completion_weight, loss.object_weight, loss.completion_outside_weight and "
     "loss.completion_outline_weight must be >= 0, got -1, 0.2, 0.05, 0.01, 1.0, 0.05, 0.0 and 0.0"),
    (["data.min_objects=11"], "data", "error: SceneOptions: need 0 <= data.min_objects <= data.max_objects, "
     "got 11 and 10"),
    (["data.lathe_kinds=[vase]"], "data", "error: SceneOptions: data.lathe_kinds must be a non-empty subset of "
     "('bottle', 'wine_glass', 'tumbler', 'flask', 'bowl', 'jar', 'dish', 'tube', 'funnel', 'round_flask'), "
     "got ('vase',)"),
    (["data=clearpose", "data.root=/data/not-read", "data.split=nope"], "data", "error: data.split: ClearPose splits "
     "are ('train', 'heavy-occlusion', 'new-background', 'opaque-objects', 'translucent-cover', 'non-planar', "
     "'filled-liquid', 'test'), got 'nope'"),
])
def test_the_entry_layer_names_the_config_key_of_a_refused_argument(overrides, node, expected, capsys):
    # the components name their arguments (ArgumentError); run_cli names the key that set each:
    # the node's own key, or the key its value interpolates (fusion.num_blocks: ${bfm.depth})
    from htmnet.app.cli import run_cli

    with pytest.raises(SystemExit) as exit_info:
        run_cli(lambda cfg: instantiate(cfg[node]), compose_train(overrides))
    assert exit_info.value.code == 2
    assert capsys.readouterr().err.strip().splitlines() == [expected]


# A fusion node as checkpoints stored it before the block factory (conf/fusion/*.yaml listed the
# block settings field by field and called the block count depth).
OLD_FUSION_NODE = {"channels": [24, 48, 96, 192], "depth": 2, "head_dim": 24, "mlp_ratio": 4.0, "d_state": 16,
                   "d_conv": 4, "expand": 2, "mamba_residual": False, "dropout": 0.0}


@pytest.mark.parametrize("fusion", ["bottleneck", "layerwise"])
def test_an_old_stored_fusion_node_upgrades_to_todays_config(fusion):
    from htmnet.models import upgrade_fusion_config

    cfg = resolve(compose_train(["model=htmnet", f"fusion={fusion}", "bfm.depth=2"]))
    target = cfg["fusion"]["_target_"]
    old = {"model": {**cfg["model"], "fusion": {"_target_": target, **OLD_FUSION_NODE}}, "seed": 42}
    upgraded = upgrade_fusion_config(old)
    assert upgraded == {"model": cfg["model"], "seed": 42}
    assert old["model"]["fusion"]["depth"] == 2  # the stored config itself is left as it was
    assert upgrade_fusion_config(cfg) == cfg  # today's config comes back equal
    wrapped = {"model": {"_target_": "htmnet.models.SensorMergeNet", "net": old["model"]}}  # the default job's model
    assert upgrade_fusion_config(wrapped)["model"]["net"] == cfg["model"]


def test_a_checkpoint_written_before_the_block_factory_loads(tmp_path):
    from htmnet.train.module import DepthCompletionModule

    cfg = compose_train(["model=htmnet", "fusion=layerwise", "bfm.depth=2", "data.image_size=[32,48]"])
    config = resolve(cfg)
    net = instantiate(cfg.model)
    config["model"]["fusion"] = {"_target_": "htmnet.models.LayerwiseFusion", **OLD_FUSION_NODE}
    path = tmp_path / "old.ckpt"
    torch.save({"hyper_parameters": {"config": config},
                "state_dict": {f"net.{key}": value for key, value in net.state_dict().items()}}, path)
    loaded = DepthCompletionModule.from_checkpoint(path).net
    assert loaded.fusion.blocks_per_stage == (0, 0, 1, 1)
    for key, value in net.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value), key


def test_threads_setting_sets_torchs_threads_and_refuses_nonsense(tmp_path):
    import torch

    from htmnet.app.pipeline import _set_process
    from htmnet.core.errors import UserInputError
    from tests.helpers.pipeline import compose_config

    before = torch.get_num_threads()
    try:
        _set_process(compose_config("train", ["threads=1"], tmp_path))
        assert torch.get_num_threads() == 1
        _set_process(compose_config("train", [], tmp_path))  # null: left as it is
        assert torch.get_num_threads() == 1
        with pytest.raises(UserInputError, match=r"^threads must be a number of CPU threads >= 1"):
            _set_process(compose_config("train", ["threads=0"], tmp_path))
        with pytest.raises(UserInputError, match=r"^reuse_freed_memory must be true or false, got 'yes'"):
            _set_process(compose_config("train", ["reuse_freed_memory='yes'"], tmp_path))
    finally:
        torch.set_num_threads(before)


def test_bench_precision_is_written_as_trainer_precision(capsys):
    # one vocabulary for users: Lightning's strings, mapped once to the benchmark's dtype names
    from htmnet.app.cli import bench_settings, run_cli

    assert bench_settings(compose_train([]))["precision"] == "fp32"
    assert bench_settings(compose_train(["bench.precision=bf16-mixed"], config_name="bench"))["precision"] == "bf16"
    with pytest.raises(SystemExit) as exit_info:
        run_cli(bench_settings, compose_train(["bench.precision=bf16"], config_name="bench"))
    assert exit_info.value.code == 2
    assert capsys.readouterr().err.strip() == (
        "error: bench.precision='bf16': choose one of 32-true, bf16-mixed (Lightning's precision strings, "
        "as for trainer.precision)")
