"""The sweeps in sweeps/ and their tables: compose every job, run two sweeps end to end, render fake folders."""
from __future__ import annotations

import importlib.util
import json
import statistics
import subprocess
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.utils import JobReturn, JobStatus
from hydra.errors import HydraException
from hydra.types import RunMode
from hydra.utils import instantiate
from omegaconf import OmegaConf

from htmnet.core.errors import UserInputError
from htmnet.models.parameters import count_parameters
from htmnet.models.variants import VARIANTS
from htmnet.perf.report import write_bench_json
from htmnet.sweeps.callback import SweepTables, error_summary, write_job_status
from htmnet.sweeps.jobs import detect_sweep, expand_overrides, expected_overrides
from htmnet.sweeps.layout import check_job_network, layout_from_config, load_layout, sweep_layouts
from htmnet.sweeps.tables import build_table, latex_escape, write_tables
from tests.helpers import REPO_ROOT
from tests.helpers.pipeline import run_script

CONF = REPO_ROOT / "conf"
# on top of debug=smoke: one batch per stage at 16x16 (the smallest the stride-16 encoder takes), a one-call benchmark
CHEAP = ["trainer.max_epochs=1", "trainer.limit_train_batches=1", "trainer.limit_val_batches=1",
         "trainer.limit_test_batches=1", "data.image_size=[16,16]", "bench.image_size=[16,16]",
         "bench.batch_size=1", "bench.repeats=1", "bench.train_step=false"]
BASIC_SWEEPER = "hydra._internal.core_plugins.basic_sweeper.BasicSweeper"
METRICS = ("rmse", "rel", "mae", "delta_1.05", "delta_1.10", "delta_1.25")


def read_markdown_table(path: Path, index: int = 0) -> list[dict[str, str]]:
    """The ``index``-th pipe table of a markdown file as one dict per row (header -> cell)."""
    blocks, block = [], []
    for line in path.read_text().splitlines() + [""]:
        if line.startswith("|"):
            block.append([cell.strip() for cell in line.strip().strip("|").split("|")])
        elif block:
            blocks.append(block)
            block = []
    headers, _, *rows = blocks[index]
    return [dict(zip(headers, row)) for row in rows]


def number(cell: str) -> float:
    return float(cell.replace("**", "").split("±")[0])


# ---------------------------------------------------------------- every sweep's jobs compose

def sweep_jobs(name: str, *extra: str) -> list[list[str]]:
    """The override lists of the sweep's jobs, expanded as Hydra's basic sweeper expands them."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("train", overrides=[f"sweep={name}", "debug=smoke"], return_hydra_config=True)
    assert cfg.hydra.mode == RunMode.MULTIRUN
    assert cfg.task_name == f"sweep_{name}"
    assert cfg.hydra.callbacks.sweep_tables._target_ == "htmnet.sweeps.callback.SweepTables"
    assert cfg.hydra.callbacks.sweep_tables.sweep == name
    arguments = [f"{k}={v}" for k, v in cfg.hydra.sweeper.params.items()] + [f"sweep={name}", "debug=smoke", *extra]
    (batch,) = BasicSweeper.split_arguments(OverridesParser.create().parse_overrides(arguments), None)
    return batch


def compose_job(overrides: list[str]):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("train", overrides=overrides)
    cfg.paths.root_dir = str(REPO_ROOT)
    cfg.paths.output_dir = "/tmp/htmnet-test-output"
    return cfg


def test_fusion_sweep_jobs():
    jobs = [compose_job(o) for o in sweep_jobs("fusion")]
    assert [cfg.fusion._target_.rsplit(".", 1)[-1] for cfg in jobs] == [
        "LayerwiseFusion",
        "BottleneckFusion",
        "AdditionFusion",
    ]
    assert all(cfg.bench.enabled for cfg in jobs)
    assert all(cfg.data.image_size == [64, 80] for cfg in jobs)  # debug=smoke applies on top of the sweep


@pytest.mark.slow
def test_bfm_depth_sweep_crosses_fusion_and_depth_with_a_no_fusion_row():
    jobs = [compose_job(o) for o in sweep_jobs("bfm_depth")]
    built = [(cfg.fusion._target_.rsplit(".", 1)[-1], cfg.fusion.get("num_blocks")) for cfg in jobs]
    assert built == [("AdditionFusion", None)] + [("BottleneckFusion", d) for d in (2, 4, 6)] + [
        ("LayerwiseFusion", d) for d in (2, 4, 6)]
    sizes = [count_parameters(instantiate(cfg.model)) for cfg in jobs]
    # BF: each extra pair of Transformer-Mamba blocks at C=192 adds the same number of parameters
    assert sizes[0] < sizes[1] < sizes[2] < sizes[3]
    assert sizes[3] - sizes[2] == sizes[2] - sizes[1]
    # LWF: 2 blocks at stages 3-4, one per stage, then a second one at stages 3-4
    assert sizes[0] < sizes[4] < sizes[5] < sizes[6]
    assert sizes[6] - sizes[5] == sizes[4] - sizes[0]


def test_modules_sweep_jobs_pair_decoder_and_fusion():
    jobs = [compose_job(o) for o in sweep_jobs("modules")]
    pairs = [(cfg.decoder.use_msfm, cfg.fusion._target_.rsplit(".", 1)[-1]) for cfg in jobs]
    assert pairs == [(False, "AdditionFusion"), (True, "AdditionFusion"), (True, "BottleneckFusion")]
    sizes = [count_parameters(instantiate(cfg.model)) for cfg in jobs]
    assert sizes[0] < sizes[1] < sizes[2]


def test_main_sweep_jobs_and_a_command_line_override_wins():
    jobs = [compose_job(o) for o in sweep_jobs("main")]
    models = [(cfg.model._target_.rsplit(".", 1)[-1], cfg.fusion._target_.rsplit(".", 1)[-1]) for cfg in jobs]
    assert models == [("RawDepthBaseline", "BottleneckFusion"), ("InpaintBaseline", "BottleneckFusion"),
                      ("HTMNet", "AdditionFusion"), ("HTMNet", "BottleneckFusion")]
    restricted = sweep_jobs("main", "sweep/main_variant=htmnet", "seed=1,2")
    assert restricted == [["sweep/main_variant=htmnet", "sweep=main", "debug=smoke", "seed=1"],
                          ["sweep/main_variant=htmnet", "sweep=main", "debug=smoke", "seed=2"]]


def test_every_sweep_has_a_table_layout_naming_each_of_its_rows():
    layouts = sweep_layouts()
    assert sorted(layouts) == sorted(path.stem for path in (REPO_ROOT / "sweeps").glob("*.yaml"))
    for name, layout in layouts.items():
        values = [dict(o.split("=", 1) for o in job)[layout.row_key] for job in sweep_jobs(name)]
        assert sorted(values) == sorted(layout.labels), name


def architecture(net: torch.nn.Module) -> tuple[str, dict[str, tuple[int, ...]]]:
    """What a network is: the paper's network inside the default job's SensorMergeNet, its weights' names and shapes."""
    net = getattr(net, "net", net)
    return type(net).__name__, {name: tuple(value.shape) for name, value in net.state_dict().items()}


@pytest.mark.slow
def test_each_sweep_row_builds_the_network_its_variant_names():
    for name, layout in sweep_layouts().items():
        for job in sweep_jobs(name):
            value = dict(o.split("=", 1) for o in job)[layout.row_key]
            cfg = compose_job(job)
            with torch.device("meta"):
                built = instantiate(cfg.model)
                named = VARIANTS[layout.variants[value]].build(tuple(cfg.data.image_size))
            assert architecture(built) == architecture(named), (name, value)


@pytest.mark.slow
def test_every_sweep_job_is_checked_against_its_variant_as_it_starts():
    # the check SweepTables.on_job_start runs: each job's choices are its row's Variant.config_choices
    def job_config(overrides):
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            return compose("train", overrides=overrides, return_hydra_config=True)

    for name, layout in sweep_layouts().items():
        for job in sweep_jobs(name):
            check_job_network(layout, job_config(job))
    layout = sweep_layouts()["bfm_depth"]
    drifted = job_config(["sweep=bfm_depth", "debug=smoke", "sweep/bfm_depth_variant=bf2", "bfm.depth=3"])
    with pytest.raises(UserInputError, match=r"row sweep/bfm_depth_variant=bf2 is variant bf2 \(BF-2\).*bfm.depth=3"):
        check_job_network(layout, drifted)
    layout = sweep_layouts()["fusion"]
    with pytest.raises(UserInputError, match=r"row fusion=layerwise is variant lwf4 \(LWF\).*bfm.depth=6"):
        check_job_network(layout, job_config(["sweep=fusion", "debug=smoke", "fusion=layerwise", "bfm.depth=6"]))


def test_the_sweeper_expansion_is_the_basic_sweepers():
    parser = OverridesParser.create()
    for arguments in (["fusion=layerwise,bottleneck,none", "sweep=fusion", "seed=1,2"],
                      ["bfm.depth=2,4,6", "sweep=bfm_depth", "bfm.depth=4,6", "seed=7", "+extra=range(1,4)"],
                      ["sweep/main_variant=raw_depth,htmnet", "optimizer.lr=0.001,0.0001", "~callbacks.x",
                       "data=choice(transcg,std)"]):
        (reference,) = BasicSweeper.split_arguments(parser.parse_overrides(arguments), None)
        assert expand_overrides(arguments) == reference, arguments
    for unsweepable in (["optimizer.lr=interval(0.1,1)"], ["fusion=[a,"]):
        with pytest.raises(HydraException):
            BasicSweeper.split_arguments(parser.parse_overrides(unsweepable), None)
        with pytest.raises(HydraException):
            expand_overrides(unsweepable)


def test_the_callback_takes_its_layout_from_the_sweep_file():
    for name in sweep_layouts():
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            cfg = compose("train", overrides=[f"sweep={name}"], return_hydra_config=True)
        callback = instantiate(cfg.hydra.callbacks.sweep_tables)
        assert callback.layout == load_layout(name), name
    with pytest.raises(UserInputError, match="needs the name of its sweep"):
        SweepTables(table={"title": "t"})


def test_a_broken_table_layout_is_named_in_one_line():
    good = {"title": "t", "row_key": "fusion", "label_headers": ["Model"], "columns": ["rmse"],
            "rows": {"bottleneck": {"variant": "bf4", "label": ["BF"]}},
            "paper": {"transcg": {"caption": "c", "rows": [{"label": ["BF"], "values": [0.012]}]}}}
    assert layout_from_config("x", good).paper["transcg"].rows == ((("BF",), (0.012,)),)
    cases = {
        "columns": (["rmse", "speed"], r"unknown column\(s\) \['speed'\]"),
        "rows": ({"bottleneck": {"variant": "bf5", "label": ["BF"]}}, r"rows.bottleneck.variant must name one of"),
        "label_headers": (["Model", "Num."], r"rows.bottleneck.label needs 2 label cell\(s\)"),
        "paper": ({"transcg": {"rows": [{"label": ["BF"], "values": [1, 2]}]}},
                  r"paper.transcg.rows\[0\].values needs 1 numbers"),
    }
    for key, (value, message) in cases.items():
        with pytest.raises(UserInputError, match=f"^sweeps/x.yaml: {message}"):
            layout_from_config("x", {**good, key: value}, "sweeps/x.yaml")


# ---------------------------------------------------------------- tables from fake sweep folders

def fake_sweep(root: Path, sweep: str, params: dict[str, str], task: list[str], data: str = "transcg") -> Path:
    root.mkdir(parents=True, exist_ok=True)
    config = {"hydra": {"sweeper": {"_target_": BASIC_SWEEPER, "params": params}, "overrides": {"task": task},
                        "runtime": {"choices": {"sweep": sweep, "data": data}}}}
    OmegaConf.save(OmegaConf.create(config), root / "multirun.yaml")
    return root


def fake_job(root: Path, num: int, overrides: list[str], metrics: dict[str, float] | None = None,
             status: str | None = "COMPLETED", throughput: float | None = None, seed: int = 42,
             data: str = "transcg", params_m: float = 9.9, error: str | None = None) -> Path:
    job = root / str(num)
    (job / ".hydra").mkdir(parents=True)
    OmegaConf.save(OmegaConf.create(overrides), job / ".hydra" / "overrides.yaml")
    OmegaConf.save(OmegaConf.create({"hydra": {"job": {"num": num}, "runtime": {"choices": {"data": data}}}}),
                   job / ".hydra" / "hydra.yaml")
    OmegaConf.save(OmegaConf.create({"seed": seed}), job / ".hydra" / "config.yaml")
    if metrics is not None:
        record = {"metrics": {**dict.fromkeys(METRICS, 0.5), **metrics}, "params_m": params_m, "seed": seed}
        (job / "metrics.json").write_text(json.dumps(record))
    if throughput is not None:
        write_bench_json(job, {"params_m": params_m, "device_name": "Test CPU", "precision": "fp32", "batch_size": 8,
                               "image_size": [240, 320], "inference": {"images_per_s": throughput}})
    if status is not None:
        write_job_status(job, status, **({"error": error} if error else {}))
    return job


def fusion_sweep_with_two_seeds(root: Path) -> Path:
    sweep = fake_sweep(root, "fusion", {"fusion": "layerwise,bottleneck,none"}, ["sweep=fusion", "seed=1,2"])
    values = {  # per variant and seed: rmse, delta_1.05, throughput, params
        "layerwise": [(0.011, 92.0, 230, 8.1), (0.013, 93.0, 232, 8.1)],
        "bottleneck": [(0.0121, 92.4, 286, 9.9), (0.0121, 92.4, 290, 9.9)],
        "none": [(0.0119, 91.0, 300, 6.4), (0.0119, 91.0, 300, 6.4)],
    }
    num = 0
    for variant, runs in values.items():
        for seed, (rmse, delta, speed, params) in zip((1, 2), runs):
            fake_job(sweep, num, [f"fusion={variant}", "sweep=fusion", f"seed={seed}"],
                     {"rmse": rmse, "delta_1.05": delta}, throughput=speed, seed=seed, params_m=params)
            num += 1
    return sweep


def test_mean_and_std_over_seeds_by_hand(tmp_path):
    sweep = fusion_sweep_with_two_seeds(tmp_path / "sweep")
    _, paths = write_tables(sweep)
    rows = {row["Model"]: row for row in read_markdown_table(paths["markdown"])}
    assert list(rows) == ["LWF", "BF", "no fusion"]
    lwf = rows["LWF"]
    # rmse 0.011, 0.013: mean 0.012, sample std sqrt(2 * 0.001^2 / 1) = 0.00141
    assert lwf["RMSE ↓"] == "**0.012** ± 0.001"  # a three-way tie at 0.012: all bold
    # delta 92, 93: mean 92.5, sample std 0.7071
    assert lwf["δ1.05 ↑"] == "**92.50** ± 0.71"
    assert lwf["Throughput(img/s) ↑"] == "231 ± 1"
    assert lwf["Param(M)"] == "8.10 ± 0.00"
    assert lwf["Seeds"] == "1, 2" and lwf["Status"] == ""
    assert rows["BF"]["Throughput(img/s) ↑"] == f"288 ± {statistics.stdev([286, 290]):.0f}"
    assert rows["no fusion"]["Throughput(img/s) ↑"] == "**300** ± 0"


def test_best_per_column_in_bold_ties_included(tmp_path):
    sweep = fusion_sweep_with_two_seeds(tmp_path / "sweep")
    _, paths = write_tables(sweep)
    rows = {row["Model"]: row for row in read_markdown_table(paths["markdown"])}
    # RMSE means 0.0120, 0.0121, 0.0119 all print 0.012: a tie, all bold (errors: lowest is best)
    assert all(rows[m]["RMSE ↓"].startswith("**0.012**") for m in rows)
    # deltas: highest is best; the rest stay plain
    assert rows["BF"]["δ1.05 ↑"] == "92.40 ± 0.00" and rows["no fusion"]["δ1.05 ↑"] == "91.00 ± 0.00"
    # sizes are never bold
    assert not any("**" in rows[m]["Param(M)"] for m in rows)


def test_unfinished_failed_and_not_started_jobs_stay_in_the_table(tmp_path):
    sweep = fake_sweep(
        tmp_path / "sweep", "fusion", {"fusion": "layerwise,bottleneck,none"}, ["sweep=fusion", "seed=1,2"]
    )
    fake_job(sweep, 0, ["fusion=layerwise", "sweep=fusion", "seed=1"], {"rmse": 0.02}, seed=1)
    fake_job(sweep, 1, ["fusion=layerwise", "sweep=fusion", "seed=2"], status="FAILED", seed=2,
             error="RuntimeError: CUDA out of memory")
    fake_job(sweep, 2, ["fusion=bottleneck", "sweep=fusion", "seed=1"], status="RUNNING", seed=1)
    fake_job(sweep, 3, ["fusion=bottleneck", "sweep=fusion", "seed=2"], status=None, seed=2)
    table, paths = write_tables(sweep)
    rows = read_markdown_table(paths["markdown"])
    summary = [(row["Model"], row["Seeds"], row["Status"].split(":")[0]) for row in rows]
    assert summary == [("LWF", "1", ""), ("LWF", "2", "failed"), ("BF", "1", "unfinished"), ("BF", "2", "unfinished"),
                       ("no fusion", "", "unfinished"), ("no fusion", "", "unfinished")]
    assert rows[1]["Status"] == "failed: RuntimeError: CUDA out of memory"
    assert rows[1]["RMSE ↓"] == "—"
    assert rows[4]["Status"] == "unfinished: not started"
    assert rows[3]["Status"] == "unfinished: no metrics.json yet"
    assert rows[0]["RMSE ↓"] == "0.020"  # one completed row: nothing to compare, so no bold
    text = paths["markdown"].read_text()
    assert "jobs: 1 completed, 1 failed, 4 unfinished" in text
    assert [job.state for job in table.jobs].count("unfinished") == 4


def test_expected_overrides_follow_the_basic_sweeper(tmp_path):
    sweep = fake_sweep(
        tmp_path / "sweep", "bfm_depth", {"bfm.depth": "2,4,6"}, ["sweep=bfm_depth", "bfm.depth=4,6", "seed=7"]
    )
    # a command-line value replaces the sweep file's, at the position of the first
    assert expected_overrides(sweep) == [["bfm.depth=4", "sweep=bfm_depth", "seed=7"],
                                         ["bfm.depth=6", "sweep=bfm_depth", "seed=7"]]


def test_rows_that_share_a_label_are_told_apart(tmp_path):
    sweep = fake_sweep(tmp_path / "sweep", "bfm_depth", {"sweep/bfm_depth_variant": "bf2,bf4"},
                       ["sweep=bfm_depth", "optimizer.lr=0.001,0.0001"])
    for num, (variant, lr) in enumerate([("bf2", "0.001"), ("bf2", "0.0001"), ("bf4", "0.001"), ("bf4", "0.0001")]):
        fake_job(sweep, num, [f"sweep/bfm_depth_variant={variant}", "sweep=bfm_depth", f"optimizer.lr={lr}"],
                 {"rmse": 0.01 * (num + 1)})
    rows = read_markdown_table(write_tables(sweep)[1]["markdown"])
    assert [(row["Fusion"], row["Num."]) for row in rows] == [
        ("BF (optimizer.lr=0.0001)", "2"), ("BF (optimizer.lr=0.001)", "2"),
        ("BF (optimizer.lr=0.0001)", "4"), ("BF (optimizer.lr=0.001)", "4")]
    assert rows[1]["RMSE ↓"] == "**0.010**"


def test_modules_table_check_marks_and_latex(tmp_path):
    variants = ["neither", "msfm_only", "msfm_bfm"]
    sweep = fake_sweep(tmp_path / "sweep", "modules", {"sweep/modules_variant": ",".join(variants)}, ["sweep=modules"])
    for num, variant in enumerate(variants[:2]):
        fake_job(sweep, num, [f"sweep/modules_variant={variant}", "sweep=modules"], {"delta_1.05": 91.82 + num})
    fake_job(
        sweep,
        2,
        ["sweep/modules_variant=msfm_bfm", "sweep=modules"],
        status="FAILED",
        error="ValueError: bad_value 100%",
    )
    _, paths = write_tables(sweep)
    rows = read_markdown_table(paths["markdown"])
    assert [(row["MSFM"], row["BFM"]) for row in rows] == [("", ""), ("✓", ""), ("✓", "✓")]
    assert rows[1]["δ1.05 ↑"] == "**92.82**"
    latex = paths["latex"].read_text().splitlines()
    # the two completed rows tie at 0.500 in five columns: bold in both
    assert (
        r"     &  & $\mathbf{0.500}$ & $\mathbf{0.500}$ & $\mathbf{0.500}$ & $91.82$ & $\mathbf{0.50}$ & $\mathbf{0.50}$ \\"  # noqa: E501
        in latex
    )
    assert (
        r"    $\surd$ &  & $\mathbf{0.500}$ & $\mathbf{0.500}$ & $\mathbf{0.500}$ & $\mathbf{92.82}$ & $\mathbf{0.50}$ & $\mathbf{0.50}$ \\"  # noqa: E501
        in latex
    )
    assert r"    $\surd$ & $\surd$ & \multicolumn{6}{l}{\emph{failed: ValueError: bad\_value 100\%}} \\" in latex
    assert latex.count(r"    \toprule") == 1 and r"    \begin{tabular}{cccccccc}" in latex


def test_paper_numbers_follow_the_dataset(tmp_path):
    sweep = fusion_sweep_with_two_seeds(tmp_path / "fusion")
    text = write_tables(sweep)[1]["markdown"].read_text()
    paper = {row["Model"]: row for row in read_markdown_table(sweep / "table.md", index=1)}
    assert paper["LWF"]["Throughput(img/s) ↑"] == "230" and paper["BF"]["Throughput(img/s) ↑"] == "**286**"
    assert paper["BF"]["Param(M)"] == "11.31" and paper["no fusion"]["Param(M)"] == "—"
    assert "Test CPU, fp32, batch 8, 320x240" in text
    assert "only the ordering" not in text
    main = fake_sweep(
        tmp_path / "main", "main", {"sweep/main_variant": "raw_depth,htmnet"}, ["sweep=main"], data="cleargrasp"
    )
    fake_job(main, 0, ["sweep/main_variant=raw_depth", "sweep=main"], {"rmse": 0.05}, data="cleargrasp")
    text = write_tables(main)[1]["markdown"].read_text()
    assert 'Tab. 2 "Comparison of different methods on real-world ClearGrasp dataset"' in text
    paper = {row["Method"]: row for row in read_markdown_table(main / "table.md", index=1)}
    assert paper["HTMNet (ours)"]["δ1.05 ↑"] == "**86.32**" and paper["DITR"]["RMSE ↓"] == "**0.019**"
    ours = read_markdown_table(main / "table.md")
    assert [row["Method"] for row in ours] == ["Raw depth", "HTMNet (ours)"]
    assert ours[1]["Status"] == "unfinished: not started"


def test_sweep_name_is_detected_or_asked_for(tmp_path):
    assert detect_sweep(fake_sweep(tmp_path / "a", "modules", {}, ["sweep=modules"])) == "modules"
    bare = tmp_path / "b"
    fake_job(bare, 0, ["sweep/bfm_depth_variant=lwf2"], {"rmse": 0.1})
    with pytest.raises(ValueError, match="--sweep NAME"):
        detect_sweep(bare)
    assert build_table(bare, sweep="bfm_depth").rows[0].label == ("LWF", "2")
    with pytest.raises(ValueError, match="no table layout for sweep 'other'"):
        build_table(bare, sweep="other")
    with pytest.raises(FileNotFoundError, match="sweep folder not found"):
        build_table(tmp_path / "missing", sweep="main")


def test_tables_cli(tmp_path, monkeypatch, capsys):
    sweep = fusion_sweep_with_two_seeds(tmp_path / "sweep")
    result = run_script(monkeypatch, capsys, "tables.py", str(sweep))
    assert result.returncode == 0, result.stderr
    assert "| LWF | 0.012 ± 0.001" in result.stdout.replace("**", "")
    assert (sweep / "table.tex").is_file()
    spec = importlib.util.spec_from_file_location("tables_cli", REPO_ROOT / "tables.py")
    cli = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cli)
    assert cli.main([str(tmp_path / "none")]) == 2
    assert "sweep folder not found" in capsys.readouterr().err
    assert cli.main([str(sweep), "--sweep", "bfm_depth"]) == 0
    assert "# Number of fusion blocks (bfm.depth), bottleneck and layer-wise" in capsys.readouterr().out


def test_latex_escape():
    assert latex_escape("a_b & 50% {x} #1 $ ~ ^ \\") == (
        r"a\_b \& 50\% \{x\} \#1 \$ \textasciitilde{} \textasciicircum{} \textbackslash{}")
    assert latex_escape("✓") == r"$\surd$"


# ---------------------------------------------------------------- the callback

def test_error_summary_names_the_root_cause():
    try:
        try:
            int("x")
        except ValueError as inner:
            raise RuntimeError("Error in call to target 'm.Net':\nmore text") from inner
    except RuntimeError as outer:
        summary = error_summary(outer)
    assert (
        summary
        == "RuntimeError: Error in call to target 'm.Net': <- ValueError: invalid literal for int() with base 10: 'x'"
    )
    assert error_summary(KeyError()) == "KeyError"


def job_config(sweep_dir: Path, num: int, overrides: list[str]):
    return OmegaConf.create({"hydra": {"mode": RunMode.MULTIRUN, "sweep": {"dir": str(sweep_dir)},
                                       "runtime": {"output_dir": str(sweep_dir / str(num))}, "job": {"num": num},
                                       "overrides": {"task": overrides}}})


def test_callback_records_each_job_and_renders_the_tables(tmp_path):
    sweep = fake_sweep(tmp_path / "sweep", "bfm_depth", {"sweep/bfm_depth_variant": "bf2,bf4"}, ["sweep=bfm_depth"])
    callback = SweepTables(sweep="bfm_depth")
    first = job_config(sweep, 0, ["sweep/bfm_depth_variant=bf2", "sweep=bfm_depth"])
    fake_job(sweep, 0, ["sweep/bfm_depth_variant=bf2", "sweep=bfm_depth"], {"rmse": 0.3}, status=None)
    callback.on_job_start(first, task_function=None)
    assert json.loads((sweep / "0" / "status.json").read_text())["status"] == "RUNNING"
    callback.on_job_end(first, JobReturn(status=JobStatus.COMPLETED, _return_value=0.3))
    assert json.loads((sweep / "0" / "status.json").read_text())["return_value"] == 0.3
    rows = read_markdown_table(sweep / "table.md")
    assert [(r["Num."], r["RMSE ↓"], r["Status"]) for r in rows] == [
        ("2", "0.300", ""),
        ("4", "—", "unfinished: not started"),
    ]

    second = job_config(sweep, 1, ["sweep/bfm_depth_variant=bf4", "sweep=bfm_depth"])
    fake_job(sweep, 1, ["sweep/bfm_depth_variant=bf4", "sweep=bfm_depth"], status=None)
    callback.on_job_start(second, task_function=None)
    callback.on_job_end(second, JobReturn(status=JobStatus.FAILED, _return_value=MemoryError("out of memory")))
    status = json.loads((sweep / "1" / "status.json").read_text())
    assert status["status"] == "FAILED" and status["error"] == "MemoryError: out of memory"
    assert "MemoryError" in status["traceback"]
    assert read_markdown_table(sweep / "table.md")[1]["Status"] == "failed: MemoryError: out of memory"


def test_callback_is_silent_outside_multirun(tmp_path):
    config = job_config(tmp_path, 0, [])
    config.hydra.mode = RunMode.RUN
    SweepTables().on_job_end(config, JobReturn(status=JobStatus.COMPLETED, _return_value=None))
    assert not list(tmp_path.rglob("*.json")) and not (tmp_path / "table.md").exists()


# ---------------------------------------------------------------- sweeps end to end (train.py --multirun)

def run_sweep(monkeypatch, capsys, name: str, sweep_dir: Path, *overrides: str) -> subprocess.CompletedProcess:
    """``train.py --multirun`` of the :data:`CHEAP` smoke sweep ``name`` in ``sweep_dir``, in this process
    (:func:`tests.helpers.pipeline.run_script`)."""
    return run_script(monkeypatch, capsys, "train.py", "--multirun", f"sweep={name}", "debug=smoke",
                      f"hydra.sweep.dir={sweep_dir}", *CHEAP, *overrides)


@pytest.mark.slow
def test_fusion_sweep_end_to_end(tmp_path, monkeypatch, capsys):
    sweep = tmp_path / "fusion"
    result = run_sweep(monkeypatch, capsys, "fusion", sweep)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    rows = read_markdown_table(sweep / "table.md")
    assert [row["Model"] for row in rows] == ["LWF", "BF", "no fusion"]
    assert list(rows[0])[1:9] == ["RMSE ↓", "REL ↓", "MAE ↓", "δ1.05 ↑", "δ1.10 ↑", "δ1.25 ↑", "Param(M)",
                                  "Throughput(img/s) ↑"]
    for num, row in enumerate(rows):
        job = sweep / str(num)
        metrics = json.loads((job / "metrics.json").read_text())
        bench = json.loads((job / "bench.json").read_text())
        assert json.loads((job / "status.json").read_text())["status"] == "COMPLETED"
        assert number(row["RMSE ↓"]) == pytest.approx(metrics["metrics"]["rmse"], abs=5e-4)
        assert number(row["δ1.25 ↑"]) == pytest.approx(metrics["metrics"]["delta_1.25"], abs=5e-3)
        assert number(row["Param(M)"]) == pytest.approx(metrics["params_m"], abs=5e-3)
        assert bench["params"] == metrics["params"] and bench["image_size"] == [16, 16]
        assert number(row["Throughput(img/s) ↑"]) == pytest.approx(bench["inference"]["images_per_s"], rel=5e-3)
        assert row["Seeds"] == "42" and row["Status"] == ""
    params = [number(row["Param(M)"]) for row in rows]
    assert params[1] > params[0] > params[2]  # BF > LWF > no fusion, as in the paper's ordering of sizes
    # every job the sweeper launched was found in its folder (none listed as still to start)
    assert "jobs: 3 completed, 0 failed, 0 unfinished." in (sweep / "table.md").read_text()
    assert "# Layer-wise fusion vs. bottleneck fusion" in result.stdout  # printed by on_multirun_end
    assert r"BF & $" in (sweep / "table.tex").read_text()


@pytest.mark.slow
def test_main_sweep_end_to_end_with_failed_jobs(tmp_path, monkeypatch, capsys):
    sweep = tmp_path / "main"
    # seed "oops" makes every second job raise (a seed must be an integer) before it builds anything
    result = run_sweep(monkeypatch, capsys, "main", sweep, "seed=1,oops")
    assert result.returncode == 1  # Hydra re-raises the first failure after the batch
    rows = read_markdown_table(sweep / "table.md")
    names = ["Raw depth", "OpenCV inpainting", "TDCNet-like (no fusion)", "HTMNet (ours)"]
    assert [row["Method"] for row in rows] == [name for name in names for _ in range(2)]
    for done, failed in zip(rows[::2], rows[1::2]):
        assert done["Status"] == "" and done["Seeds"] == "1"
        assert all(0 <= number(done[column]) for column in ("RMSE ↓", "REL ↓", "MAE ↓"))
        assert all(0 <= number(done[column]) <= 100 for column in ("δ1.05 ↑", "δ1.10 ↑", "δ1.25 ↑"))
        assert failed["Seeds"] == "oops" and failed["RMSE ↓"] == "—"
        assert failed["Status"] == "failed: UserInputError: seed must be an integer (or null for none), got 'oops'"
    raw = json.loads((sweep / "0" / "metrics.json").read_text())
    assert number(rows[0]["MAE ↓"]) == pytest.approx(raw["metrics"]["mae"], abs=5e-4)
    assert "jobs: 4 completed, 4 failed, 0 unfinished" in (sweep / "table.md").read_text()
    assert (sweep / "table.tex").read_text().count(r"\multicolumn{6}{l}{\emph{failed") == 4


@pytest.mark.slow
@pytest.mark.parametrize(
    "name,overrides,labels",
    [
        # three of the seven rows, one of each kind, to keep the test short
        (
            "bfm_depth",
            ["sweep/bfm_depth_variant=none,bf2,lwf6"],
            {"Fusion": ["no fusion", "BF", "LWF"], "Num.": ["0", "2", "6"]},
        ),
        ("modules", [], {"MSFM": ["", "✓", "✓"], "BFM": ["", "", "✓"]}),
    ],
)
def test_ablation_sweep_end_to_end(name, overrides, labels, tmp_path, monkeypatch, capsys):
    sweep = tmp_path / name
    result = run_sweep(monkeypatch, capsys, name, sweep, *overrides)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    rows = read_markdown_table(sweep / "table.md")
    for header, expected in labels.items():
        assert [row[header] for row in rows] == expected
    for num, row in enumerate(rows):
        metrics = json.loads((sweep / str(num) / "metrics.json").read_text())["metrics"]
        assert row["Status"] == ""
        assert number(row["RMSE ↓"]) == pytest.approx(metrics["rmse"], abs=5e-4)
        assert number(row["δ1.05 ↑"]) == pytest.approx(metrics["delta_1.05"], abs=5e-3)
    assert "jobs: 3 completed, 0 failed, 0 unfinished." in (sweep / "table.md").read_text()
