"""The front door: `denserradar demo --quick` end to end, and the experiment config."""

import json
from pathlib import Path

import pytest
import yaml

from denserradar.config import ConfigError
from denserradar.pipeline.config import load_experiment_config
from denserradar.pipeline.demo import DEMO, demo_config
from denserradar.pipeline.runner import gt_variants, run_config

REPO = Path(__file__).resolve().parents[1]


def test_paper_config_validates_and_plans_every_run():
    cfg = load_experiment_config(REPO / "configs" / "paper.yaml")
    assert set(cfg.experiment.runs) == {"denserradar", "no_attention", "focal_last", "single_frame_gt", "rpdnet"}
    assert cfg.gt.window == 10 and cfg.model.widths == [64, 128, 256, 512]
    assert cfg.train.data.split == "paper" and cfg.model.loss.focal_weight == 700
    variants = gt_variants(cfg)
    assert (variants["single"].window, variants["single"].factor) == (0, 2)
    assert (variants["single_native"].window, variants["single_native"].factor) == (0, 1)
    assert cfg.experiment.runs["no_attention"].model == {"attention": "none"}
    assert cfg.experiment.cfar_domains == ["cube", "polar"]  # the devkit's cube CFAR = the paper's baselines
    # the paper's first five sequences restrict training (and GT, detect, CFAR) of every run
    assert cfg.experiment.sequences == ["1", "2", "3", "4", "5"]
    rc = run_config(cfg, cfg.experiment.runs["no_attention"])
    assert rc["train"]["data"]["sequences"] == ["1", "2", "3", "4", "5"] and rc["model"]["attention"] == "none"


def test_experiment_config_rejects_unknown_keys(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("experiment:\n  nproc_per_nod: 2\n")
    with pytest.raises(ConfigError, match="nproc_per_nod"):
        load_experiment_config(bad)
    bad.write_text("experiment:\n  runs:\n    a: {label: A, gt: triple}\n")
    with pytest.raises(ConfigError, match="gt"):
        load_experiment_config(bad)


def test_mini_config_file_matches_the_demo():
    mini = yaml.safe_load((REPO / "configs" / "mini.yaml").read_text())
    rows = mini["train"].pop("data")["elevation_rows"]
    assert mini["train"] == DEMO["train"] and mini["model"] == DEMO["model"]
    cfg = demo_config()
    # the demo crops to the rows the simulated LiDAR sees (+-11.25 deg of the mini grid's +-16)
    assert tuple(rows) == cfg.train.data.elevation_rows == (2, 14)
    assert demo_config(overrides={"train": {"data": {"elevation_rows": [0, 16]}}}).train.data.elevation_rows == (0, 16)
    assert set(cfg.experiment.runs) == {"denserradar", "rpdnet"} and cfg.synth.preset == "mini"


def test_ablation_config_reuses_the_demos_runs():
    """configs/ablation_mini.yaml pointed at a demo folder must reuse the demo's world, GT and checkpoints:
    every section but the runs equals the demo's, and A and RPD-Net train with the demo's exact config."""
    from denserradar.pipeline.config import load_experiment_config
    from denserradar.pipeline.runner import run_config

    demo = demo_config()
    abl = load_experiment_config(REPO / "configs" / "ablation_mini.yaml")
    d, a = demo.model_dump(mode="json"), abl.model_dump(mode="json")
    for section in d:
        if section != "experiment":
            assert d[section] == a[section], section
    de, ae = d["experiment"], a["experiment"]
    # the native-resolution GT column is the ablation's extra (the demo leaves it out for time)
    assert {k: v for k, v in de.items() if k not in ("runs", "out", "native_gt_column")} == \
        {k: v for k, v in ae.items() if k not in ("runs", "out", "native_gt_column")}
    assert not de["native_gt_column"] and ae["native_gt_column"]
    for name in ("denserradar", "rpdnet"):
        assert run_config(demo, demo.experiment.runs[name]) == run_config(abl, abl.experiment.runs[name])
    assert set(abl.experiment.runs) == {"denserradar", "no_attention", "focal_last", "single_frame_gt", "rpdnet"}


def test_every_run_of_the_demo_trains_on_the_dense_runs_frames():
    """A run on single-frame GT (D, RPD-Net) has GT window 0, so the blocks split alone would keep the training
    frames that the dense runs drop near a validation block: the protocol gives it the dense GT's window as its
    gap, and the split of the demo's 3 x 60 frames is then A's exactly (else D trains on more frames). A dense
    run's config is untouched and an explicit gap is kept."""
    from denserradar.io.types import FrameKey
    from denserradar.train.split import split_frames

    cfg = load_experiment_config(REPO / "configs" / "ablation_mini.yaml")
    keys = [FrameKey(f"{s:02d}", i) for s in (1, 2, 3) for i in range(60)]

    def split(run_name: str, gt_window: int) -> dict:
        data = run_config(cfg, cfg.experiment.runs[run_name])["train"]["data"]
        return split_frames(keys, method=data["split"], val_fraction=data["val_fraction"],
                            block_frames=data["block_frames"], gap_frames=data["gap_frames"], gt_window=gt_window,
                            seed=data["split_seed"])

    a = split("denserradar", cfg.gt.window)
    assert run_config(cfg, cfg.experiment.runs["denserradar"])["train"]["data"]["gap_frames"] is None
    assert a["dropped"]  # the dense runs lose frames to the gap ...
    for name in ("single_frame_gt", "rpdnet"):
        assert run_config(cfg, cfg.experiment.runs[name])["train"]["data"]["gap_frames"] == cfg.gt.window == 10
        assert split(name, 0)["train"] == a["train"], name  # ... and so do the single-frame-GT runs
    explicit = cfg.experiment.runs["single_frame_gt"].model_copy(update={"train": {"data": {"gap_frames": 0}}})
    assert run_config(cfg, explicit)["train"]["data"]["gap_frames"] == 0
    ungapped = split_frames(keys, method="blocks", val_fraction=a["params"]["val_fraction"],
                            block_frames=a["params"]["block_frames"], gap_frames=0, gt_window=0,
                            seed=a["params"]["seed"])
    assert ungapped["val"] == a["val"] and len(ungapped["train"]) > len(a["train"])  # what D trained on before


def test_cfar_skip_leaves_out_one_row_of_the_method_domain_product():
    """The demo leaves out the cube OS-CFAR (its costliest step) and keeps the cube CA-CFAR and both polar rows;
    an entry that names no row of the product is refused at load, naming it."""
    from denserradar.pipeline.runner import scored_tables

    demo = demo_config()
    assert demo.experiment.cfar_rows() == [("ca", "cube"), ("ca", "polar"), ("os", "polar")]
    rows = scored_tables(demo)[0].rows
    assert "CA-CFAR" in rows and "CA-CFAR (polar)" in rows and "OS-CFAR (polar)" in rows and "OS-CFAR" not in rows
    assert demo_config(quick=True).experiment.cfar_rows() == [("ca", "cube"), ("os", "cube")]
    with pytest.raises(ConfigError, match="os/radial"):
        load_experiment_config(overrides={"experiment": {"cfar_skip": ["os/radial"]}})


def test_gate_check_config_is_the_demo_plus_the_ungated_column():
    """configs/gate_check.yaml pointed at a demo folder must reuse all of the demo (world, GT, checkpoints,
    detections, CFAR) and add only the GT without the radar gate, the native-resolution GT and their columns."""
    from denserradar.pipeline.runner import scored_tables

    demo = demo_config()
    check = load_experiment_config(REPO / "configs" / "gate_check.yaml")
    d, c = demo.model_dump(mode="json"), check.model_dump(mode="json")
    for section in d:
        if section != "experiment":
            assert d[section] == c[section], section
    extra = ("out", "ungated_gt_column", "native_gt_column")  # the check's columns beyond the demo's
    assert {k: v for k, v in d["experiment"].items() if k not in extra} == \
        {k: v for k, v in c["experiment"].items() if k not in extra}  # runs and labels too
    assert not demo.experiment.ungated_gt_column and check.experiment.ungated_gt_column
    for name in demo.experiment.runs:
        assert run_config(demo, demo.experiment.runs[name]) == run_config(check, check.experiment.runs[name])
    demo_gt, check_gt = gt_variants(demo), gt_variants(check)
    assert set(check_gt) - set(demo_gt) == {"dense_ungated", "dense_native"}
    assert all(check_gt[v] == g for v, g in demo_gt.items())
    assert check_gt["dense_ungated"] == demo_gt["dense"].model_copy(update={"gate": "none"})
    assert [t.folder for t in scored_tables(demo)] == ["comparison"]
    assert [t.folder for t in scored_tables(check)] == ["comparison", "comparison_native", "comparison_ungated"]


def test_experiment_odometry_section_sets_the_odometry_block(tmp_path):
    """An experiment's `odometry:` overrides reach the block's OdometryConfig; only `points` is the block's own
    (the 20k K-Radar budget scaled to the grid) unless the section sets it."""
    from denserradar.geometry.grid import RadarGrid
    from denserradar.pipeline.odometry import odometry_config

    path = tmp_path / "odo.yaml"
    path.write_text("odometry: {voxel_m: 0.8, ransac_iterations: 9, target: scan}\n")
    cfg = load_experiment_config(path)
    ocfg = odometry_config(cfg, RadarGrid.mini())
    assert (ocfg.voxel_m, ocfg.ransac_iterations, ocfg.target, ocfg.points) == (0.8, 9, "scan", 1940)
    path.write_text("odometry: {points: 500}\n")
    assert odometry_config(load_experiment_config(path), RadarGrid.mini()).points == 500
    assert odometry_config(load_experiment_config(None), RadarGrid.mini()).voxel_m == 0.5  # the default


def test_odometry_block_budget_follows_the_runs_budget_scaling():
    from denserradar.geometry.grid import RadarGrid
    from denserradar.pipeline.config import load_project_config
    from denserradar.pipeline.odometry import ODOMETRY_BUDGET_KRADAR, odometry_points

    cfg = load_project_config(None)
    grid = RadarGrid.mini()  # 128·16·48 = 98304 cells of 256·37·107 = 1013504: 20000 → 1939.9 → 1940
    assert cfg.budgets.scale_to_grid and odometry_points(cfg, grid) == 1940
    cfg.budgets.scale_to_grid = False  # the evaluation then uses its budgets as given, and so does the block
    assert odometry_points(cfg, grid) == ODOMETRY_BUDGET_KRADAR


@pytest.mark.slow
def test_demo_quick_end_to_end(tmp_path):
    from denserradar.pipeline.demo import run_demo

    res = run_demo(tmp_path / "demo", quick=True)
    out = tmp_path / "demo"
    table = (out / "results" / "train" / "comparison" / "table.md").read_text()
    for method in ("DenserRadar", "RPD-Net", "CA-CFAR", "OS-CFAR", "DenserRadar (coverage)"):
        assert method in table
    assert list((out / "results" / "train" / "comparison").rglob("*.png")), "figures written"
    summary = (out / "summary.md").read_text()
    assert "Table II" in summary and "Step timings" in summary
    assert set(res.comparison.methods) == {"DenserRadar", "DenserRadar (coverage)", "RPD-Net", "CA-CFAR", "OS-CFAR"}
    # scored on the training world's held-out frames and on the three unseen worlds
    assert {w for w, _ in res.results} == {"train", "unseen_clear", "unseen_rain", "unseen_snow"}
    assert "heavy snow" in summary and "rain" in summary and "held-out frames" in summary
    # the odometry block per world: the compared methods plus the LiDAR odometry reference, on the truth
    for world in ("train", "unseen_clear"):
        odo = json.loads((out / "results" / world / "odometry" / "summary.json").read_text())["methods"]
        assert {"DenserRadar", "RPD-Net", "CA-CFAR"} <= set(odo) and any(k.startswith("LiDAR odometry") for k in odo)
        assert "DenserRadar (coverage)" in odo  # the read-out that serves the odometry (benchmarks/odometry.md)
        assert all(v["frames"] > 0 for v in odo.values())
    assert "Radar odometry" in summary and (out / "results" / "train" / "odometry" / "trajectories.png").is_file()
    # A rerun reuses every cached step: no frame, checkpoint, cache, GT or prediction file is written again
    # (per-sequence files such as sim_truth/ego_poses.npz are rewritten identically; frames never are).
    outputs = [p for p in out.rglob("*") if p.is_file() and p.suffix in (".mat", ".pt", ".npy", ".npz", ".pcd")
               and not {"sim_truth", "results"} & set(p.parts) and p.name not in ("info_arr.mat", "arr_doppler.mat")]
    mtimes = {p: p.stat().st_mtime_ns for p in outputs}
    assert any(p.name == "checkpoint.pt" for p in outputs)
    run_demo(out, quick=True)
    assert {p: p.stat().st_mtime_ns for p in outputs} == mtimes


@pytest.mark.slow
def test_experiment_end_to_end_writes_both_tables(tmp_path, capsys):
    """A tiny cross-world protocol: two ablation runs x two seeds + one CFAR, scored on the training world's
    held-out frames and on an unseen world -> Table II and Table III per world, mean ± std over seeds."""
    from denserradar.pipeline.runner import run_protocol

    cfg_path = tmp_path / "tiny.yaml"
    cfg_path.write_text(
        "synth: {preset: mini, sequences: 2, frames: 14, seed: 5}\n"
        "gt: {window: 1}\n"
        "train: {steps: 2, batch_size: 1, val_every: 0, checkpoint_every: 2, log_every: 1, tensorboard: false}\n"
        "experiment:\n"
        "  workers: 1\n  figure_frames: 0\n  cfar_methods: [ca]\n  cfar_domains: [cube]\n  seeds: [0, 1]\n"
        "  native_gt_column: true\n"
        "  test_worlds:\n"
        "    unseen: {label: 'unseen streets (seed 6)', synth: {seed: 6, sequences: 1, frames: 6}}\n"
        "  runs:\n"
        "    a: {label: A, table: both, coverage_row: true}\n"
        "    b: {label: 'B: no attention', model: {attention: none}, seeds: [0]}\n")
    cfg = load_experiment_config(cfg_path)
    assert set(cfg.experiment.runs) == {"a", "b"}  # a YAML `runs` replaces the default five
    res = run_protocol(cfg, out=tmp_path / "exp", quiet=True)
    printed = capsys.readouterr()
    # quiet: no step announcements (✓), no progress bars (tqdm's "%|") of GT, training, detect, CFAR, eval
    assert "✓" not in printed.err + printed.out and "%|" not in printed.err + printed.out, printed.err[-2000:]
    out = tmp_path / "exp"
    for world in ("train", "unseen"):
        comparison = (out / "results" / world / "comparison" / "table.md").read_text()
        ablation = (out / "results" / world / "ablation" / "table.md").read_text()
        assert "A [seed 1]" in comparison and "CA-CFAR" in comparison and "no attention" not in comparison
        assert "A (coverage) [seed 0]" in comparison
        assert "B: no attention" in ablation and "CA-CFAR" not in ablation
        seeds = (out / "results" / world / "comparison" / "table_seeds.md").read_text()
        assert "| A | 2 |" in seeds and "| CA-CFAR | 1 |" in seeds and "A vs" in seeds
    assert "unseen streets (seed 6)" in (out / "results" / "unseen" / "comparison" / "table_seeds.md").read_text()
    # the extra column: the same rows scored against the native-resolution GT (factor 1)
    native = res.results[("unseen", "comparison_native")]
    assert set(native.methods) == set(res.results[("unseen", "comparison")].methods)
    assert "native-resolution" in (out / "results" / "unseen" / "comparison_native" / "table_seeds.md").read_text()
    summary = (out / "summary.md").read_text()
    assert "Table III" in summary and "unseen streets (seed 6)" in summary and "held-out frames" in summary
    # the unseen world is scored on all its frames, the training world on its held-out frames only
    assert len(res.results[("unseen", "comparison")].frames) == 6
    assert len(res.results[("train", "comparison")].frames) < 28
    assert {p.name for p in (out / "runs").iterdir()} >= {"a__s0", "a__s1", "b"}
    # the odometry block scores every method's points against the GT voxels' radial velocity (issue 25)
    odo = json.loads((out / "results" / "unseen" / "odometry" / "summary.json").read_text())["methods"]
    assert {"A [seed 0]", "A [seed 1]", "CA-CFAR"} <= set(odo)
    assert all("point_velocity_rmse_mps" in odo[m] for m in ("A [seed 0]", "CA-CFAR"))
    assert "point_velocity_rmse_mps" not in odo[next(m for m in odo if m.startswith("LiDAR odometry"))]
    # A changed run config never reuses the old checkpoint silently.
    cfg.experiment.runs["b"] = cfg.experiment.runs["b"].model_copy(update={"train": {"lr": 0.5}})
    with pytest.raises(ConfigError, match="another config"):
        run_protocol(cfg, out=tmp_path / "exp", quiet=True)


def test_cross_world_config_validation(tmp_path):
    def load(worlds: str, extra: str = ""):
        path = tmp_path / "w.yaml"
        path.write_text("synth: {seed: 5}\nexperiment:\n" + extra + "  test_worlds:\n" + worlds)
        return load_experiment_config(path)

    cfg = load("    snow: {label: snow, synth: {seed: 9, weather: heavysnow}}\n")
    assert cfg.experiment.test_worlds["snow"].synth == {"seed": 9, "weather": "heavysnow"}
    with pytest.raises(ConfigError, match="same synth.seed"):
        load("    snow: {label: snow, synth: {weather: heavysnow}}\n")  # same streets, only the weather
    with pytest.raises(ConfigError, match="unchanged"):
        load("    same: {label: same, synth: {seed: 5}}\n")
    with pytest.raises(ConfigError, match="sed"):
        load("    typo: {label: t, synth: {sed: 3}}\n")
    with pytest.raises(ConfigError, match="weather"):
        load("    w: {label: w, synth: {seed: 8, weather: blizzard}}\n")
    with pytest.raises(ConfigError, match="training world"):
        load("    empty: {label: e}\n")
    with pytest.raises(ConfigError, match="not both"):
        load(f"    both: {{label: b, data: {tmp_path}, synth: {{seed: 3}}}}\n")
    with pytest.raises(ConfigError, match="training data"):
        load(f"    same: {{label: s, data: {tmp_path}}}\n", extra=f"  data: {tmp_path}\n")
    with pytest.raises(ConfigError, match="seeds"):
        load("    u: {label: u, synth: {seed: 8}}\n", extra="  seeds: [1, 1]\n")
    with pytest.raises(ConfigError, match="nothing to score"):
        load("    {}\n", extra="  score_training_world: false\n")


def test_model_region_follows_the_elevation_crop(tmp_path):
    """configs/paper.yaml keeps stored rows 8:28 of K-Radar's 37 (physical +10° … −9°): every method is
    scored inside −9.5° … 10.5°."""
    from denserradar.geometry.grid import RadarGrid
    from denserradar.io.axes import write_grid
    from denserradar.pipeline.runner import model_region

    write_grid(RadarGrid.kradar(), tmp_path)
    cfg = load_experiment_config(REPO / "configs" / "paper.yaml")
    region = model_region(cfg, tmp_path)
    assert region.elevation_deg == pytest.approx((-9.5, 10.5)) and region.range_m is None
    # the demo's models see the mini grid's rows inside the simulated LiDAR's +-11.25 deg (+11 ... -11)
    mini = tmp_path / "mini"
    write_grid(RadarGrid.mini(), mini)
    assert model_region(demo_config(), mini).elevation_deg == pytest.approx((-12.0, 12.0))
    full = model_region(demo_config(overrides={"train": {"data": {"elevation_rows": [0, 16]}}}), mini)
    assert full.elevation_deg == pytest.approx((-16.0, 16.0))  # every row: the whole grid


def test_experiment_check_names_the_ungated_gt_and_its_table(tmp_path):
    from typer.testing import CliRunner

    from denserradar.cli import app

    out = tmp_path / "plan"
    res = CliRunner().invoke(app, ["experiment", "-c", str(REPO / "configs" / "gate_check.yaml"), "--check",
                                   "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "dense_ungated (window 10, factor 2, gate none)" in res.output
    assert "dense (window 10, factor 2, gate top30)" in res.output
    assert "comparison_ungated (against GT dense_ungated)" in res.output
    assert not out.exists()  # --check runs nothing


def test_runs_sharing_a_label_are_one_row_with_each_runs_seed(tmp_path):
    """The scale study's second seed is its own run (`denserradar_s1`, seeds [1]) beside `denserradar` (seed
    0) under one label: the row pools both as `label [seed 0]` / `label [seed 1]` (their names carry no
    `__sK` suffix), with their coverage rows likewise."""
    from denserradar.pipeline.config import load_experiment_config
    from denserradar.pipeline.runner import Protocol, World

    path = tmp_path / "exp.yaml"
    path.write_text("experiment:\n  seeds: [0]\n  runs:\n"
                    "    denserradar: {label: 'DenserRadar (A)', coverage_row: true}\n"
                    "    denserradar_s1: {label: 'DenserRadar (A)', coverage_row: true, seeds: [1]}\n"
                    "    single_frame_gt: {label: 'D', gt: single}\n")
    proto = Protocol(load_experiment_config(path), out=tmp_path / "out", quiet=True)
    assert proto.methods_of["DenserRadar (A)"] == ["denserradar", "denserradar_s1"]
    world = World("w", "w", tmp_path, "all", gt={})
    world.preds = {m: tmp_path / m for m in ("denserradar", "denserradar_s1", "denserradar_coverage",
                                             "denserradar_s1_coverage", "single_frame_gt")}
    names = proto._row_methods(world, ["DenserRadar (A)", "DenserRadar (A) (coverage)", "D"])
    assert list(names) == ["DenserRadar (A) [seed 0]", "DenserRadar (A) [seed 1]",
                           "DenserRadar (A) (coverage) [seed 0]", "DenserRadar (A) (coverage) [seed 1]", "D"]
    assert names["DenserRadar (A) [seed 1]"] == tmp_path / "denserradar_s1"
