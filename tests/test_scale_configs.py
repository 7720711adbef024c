"""configs/scale.yaml and configs/scale_study.yaml (issue 23): the study shares the recipe's world, GT,
test worlds and training sections (so it reuses them in the same --out), every study run belongs to one
stage of benchmarks/scale_study.py, and both configs validate as `experiment --check` does."""

import importlib.util
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]


def _load(name: str) -> dict:
    return yaml.safe_load((ROOT / "configs" / name).read_text())


def _study_module():
    spec = importlib.util.spec_from_file_location("scale_study", ROOT / "benchmarks" / "scale_study.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_study_shares_the_recipe_sections_and_its_two_runs():
    recipe, study = _load("scale.yaml"), _load("scale_study.yaml")
    assert {k: v for k, v in recipe.items() if k != "experiment"} == \
        {k: v for k, v in study.items() if k != "experiment"}
    r_exp, s_exp = dict(recipe["experiment"]), dict(study["experiment"])
    r_runs, s_runs = r_exp.pop("runs"), s_exp.pop("runs")
    assert r_exp == s_exp
    for key, run in r_runs.items():
        assert s_runs[key] == run  # same name, same config: the study reuses the recipe's finished runs
    # the run names: A contains "denserradar", D "single"
    assert any("denserradar" in k for k in r_runs) and any("single" in k for k in r_runs)


def test_every_study_run_is_in_exactly_one_stage_and_stage_1_is_the_recipe():
    study, mod = _load("scale_study.yaml"), _study_module()
    staged = [r for s in mod.STAGES.values() for r in s]
    assert sorted(staged) == sorted(study["experiment"]["runs"])
    assert len(staged) == len(set(staged))
    assert set(mod.STAGES[1]) == set(_load("scale.yaml")["experiment"]["runs"])
    two = mod.study_config(stage=2)["experiment"]["runs"]
    assert set(two) == set(mod.STAGES[1]) | set(mod.STAGES[2])


def test_both_configs_validate():
    from denserradar.pipeline.config import ExperimentConfig, check_worlds

    for name in ("scale.yaml", "scale_study.yaml"):
        cfg = ExperimentConfig.model_validate(_load(name))
        check_worlds(cfg)
        steps = {k: (r.train or {}).get("steps", cfg.train.steps) for k, r in cfg.experiment.runs.items()}
        assert max(steps.values()) == 4000


def test_the_angles_config_is_the_recipe_on_the_paper_angle_grid():
    """configs/scale_angles.yaml is configs/scale.yaml on `kradar-angles` (its LiDAR-visible rows) and nothing else."""
    from denserradar.geometry.grid import RadarGrid
    from denserradar.pipeline.config import ExperimentConfig, check_worlds

    recipe, angles = _load("scale.yaml"), _load("scale_angles.yaml")
    check_worlds(ExperimentConfig.model_validate(angles))
    assert angles["synth"].pop("preset") == "kradar-angles" and recipe["synth"].pop("preset") == "mini"
    rows = angles["train"]["data"].pop("elevation_rows")
    recipe["train"]["data"].pop("elevation_rows")
    assert angles["experiment"].pop("out") != recipe["experiment"].pop("out")
    assert angles == recipe
    el = RadarGrid.kradar_angles().elevation_deg
    inside = el[rows[0]:rows[1]]
    assert len(inside) == 23 and max(abs(inside)) <= 11.25  # the rows the simulated OS2-64 sees
    assert min(abs(el[rows[0] - 1]), abs(el[rows[1]])) > 11.25  # and no row it sees left out


def test_ablations_are_not_points_of_the_learning_curves(tmp_path):
    """B (no attention) and C (focal at the end only) train on A's GT but are other models: the curves of A and D
    hold only the recipe's runs (a B point at A's frames and steps once drew a drop in A's curve)."""
    import json

    mod = _study_module()
    study = _load("scale_study.yaml")
    runs = study["experiment"]["runs"]
    keys = ("denserradar", "single_frame_gt", "no_attention", "focal_last")
    for key in keys:  # the finished runs' metrics.json, as training writes them
        (tmp_path / "runs" / key).mkdir(parents=True)
        (tmp_path / "runs" / key / "metrics.json").write_text(json.dumps({"train_frames": 1420, "step": 4000}))
    points = mod.run_points(tmp_path, study)
    assert set(points) == set(keys)
    budgets = [5000]
    summary = {"budgets": budgets, "methods": {p["label"]: {"budgets": {"5000": {"rpcd": 0.3, "rpca": 0.9}}}
                                               for p in points.values()}}
    rows = mod.curve_table(points, {"w": {"ablation": summary}}, "w")
    family = {r["label"]: r["family"] for r in rows}
    assert family[runs["denserradar"]["label"]] == "A" and family[runs["single_frame_gt"]["label"]] == "D"
    assert family[runs["no_attention"]["label"]] == runs["no_attention"]["label"]
    assert family[runs["focal_last"]["label"]] == runs["focal_last"]["label"]


def test_the_angles_point_that_fits_the_disk_is_the_studys_ten_sequence_point():
    """configs/scale_angles_f10.yaml is configs/scale_angles.yaml with the mini study's 10-sequence, 960-step point
    (a_f10_s960 / d_f10_s960): the same first 10 streets, the same steps, runs and test worlds, a second seed, and A
    at 2,000 steps."""
    from denserradar.pipeline.config import ExperimentConfig, check_worlds

    angles, small, study = _load("scale_angles.yaml"), _load("scale_angles_f10.yaml"), _load("scale_study.yaml")
    check_worlds(ExperimentConfig.model_validate(small))
    study_runs = study["experiment"]["runs"]
    point = study_runs["a_f10_s960"]["train"]
    assert small["synth"].pop("sequences") == len(point["data"]["sequences"]) == 10
    assert point["data"]["sequences"] == [str(i) for i in range(1, 11)]  # sequences 1-10: the streets simulated first
    assert small["train"].pop("steps") == point["steps"] == study_runs["d_f10_s960"]["train"]["steps"]
    angles["synth"].pop("sequences"), angles["train"].pop("steps")
    assert small["experiment"].pop("out") != angles["experiment"].pop("out")
    # the recipe's two runs, a second seed of each as the study trains it, and A trained longer
    runs = small["experiment"].pop("runs")
    assert {k: runs.pop(k) for k in angles["experiment"]["runs"]} == angles["experiment"].pop("runs")
    longer = runs.pop("a_f10_s2000")
    assert longer["train"] == {"steps": 2000} and set(longer) == {"label", "table", "train"}  # only the steps differ
    assert runs and all(run == study_runs[key] and run["seeds"] == [1] for key, run in runs.items())
    assert small == angles


def test_one_point_on_two_grids_by_budget_index():
    """`scale_study.py grids`: A ÷ D and A ÷ CFAR at one (frames, steps) point, a lead called beyond the spread only
    with two seeds on each side and a difference above the two stds summed, the stitching-only share from the
    recovery counts; another point's rows and budgets keyed differently (each grid scales them) do not mix in."""
    mod = _study_module()

    def row(family, frames, steps, seeds, rpcd, std):
        return {"label": family, "family": family, "frames": frames, "steps": steps, "seeds": seeds,
                "budgets": {str(b): {"rpcd": r, "rpcd_std": s, "rpca": 0.9, "rpca_std": 0.0}
                            for b, r, s in zip((1250, 2500), rpcd, std)}}

    report = {"curves": {"w": [row("A", 400, 960, 2, (0.30, 0.50), (0.01, 0.01)),
                               row("D", 400, 960, 2, (0.20, 0.49), (0.01, 0.01)),
                               row("A", 1420, 4000, 2, (0.9, 0.9), (0.0, 0.0))]},
              "comparison": {"w": {"comparison": {"CA-CFAR": {"1250": {"rpcd": 0.1, "rpca": 0.5},
                                                              "2500": {"rpcd": 0.25, "rpca": 0.4}},
                                                  "DenserRadar (A)": {"1250": {"rpcd": 0.9, "rpca": 1.0},
                                                                      "2500": {"rpcd": 0.9, "rpca": 1.0}}}}},
              "recovery": {"w": {"methods": {"A": {"1250": [{"single_cells": 10, "only_cells": 5},
                                                            {"single_cells": 30, "only_cells": 10}]}}}}}
    g = mod.grid_point(report, "w", 400, 960)
    assert g["budgets"] == [1250, 2500]
    assert g["a_over_d"] == [0.30 / 0.20, 0.50 / 0.49]
    assert g["a_beyond_spread"] == [True, False] and g["d_beyond_spread"] == [False, False]  # 0.10 > 0.02; 0.01 < 0.02
    assert list(g["a_over_cfar"]) == ["CA-CFAR"]  # the learned comparison rows are not baselines
    assert g["a_over_cfar"]["CA-CFAR"] == pytest.approx([3.0, 2.0])
    assert g["only_share"] == 10 / 40  # the last (whole-range, all-parts) row
    one_seed = {**report, "curves": {"w": [dict(r, seeds=1) for r in report["curves"]["w"]]}}
    assert mod.grid_point(one_seed, "w", 400, 960)["a_beyond_spread"] == [False, False]
    with pytest.raises(SystemExit, match="no A and D rows at 120 frames"):
        mod.grid_point(report, "w", 120, 960)


def test_a_curve_row_holds_the_seeds_mean_and_sample_std():
    """Two seeds of one label: the row's mean, and the std with n - 1 that the experiment's seed tables use (the
    spread `grids` and the docs call a lead beyond); one seed: std 0."""
    mod = _study_module()
    points = {"a": {"label": "A", "gt": "dense", "model": "denserradar", "recipe": True, "frames": 400, "steps": 960},
              "a1": {"label": "A", "gt": "dense", "model": "denserradar", "recipe": True, "frames": 400, "steps": 960},
              "d": {"label": "D", "gt": "single", "model": "denserradar", "recipe": True, "frames": 400, "steps": 960}}
    summary = {"budgets": [485], "methods": {
        "A [seed 0]": {"budgets": {"485": {"rpcd": 0.3, "rpca": 0.9}}},
        "A [seed 1]": {"budgets": {"485": {"rpcd": 0.5, "rpca": 0.9}}},
        "D": {"budgets": {"485": {"rpcd": 0.4, "rpca": 0.8}}}}}
    rows = {r["family"]: r for r in mod.curve_table(points, {"w": {"ablation": summary}}, "w")}
    assert rows["A"]["seeds"] == 2 and rows["A"]["budgets"]["485"]["rpcd"] == pytest.approx(0.4)
    assert rows["A"]["budgets"]["485"]["rpcd_std"] == pytest.approx(0.02 ** 0.5)  # sqrt(((-0.1)² + 0.1²) / 1)
    assert rows["D"]["seeds"] == 1 and rows["D"]["budgets"]["485"]["rpcd_std"] == 0.0


def test_grids_names_a_bad_report_file_and_writes_nothing(tmp_path):
    """`scale_study.py grids` on a missing file, a file that is not JSON, or JSON that is not a study report: one
    line naming the file, and no --json output left behind."""
    import argparse

    mod = _study_module()
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    other = tmp_path / "other.json"
    other.write_text('{"methods": {}}')
    out = tmp_path / "grids.json"
    for path, words in ((tmp_path / "missing.json", "cannot read"), (bad, "cannot read"), (other, "not a study report")):
        args = argparse.Namespace(reports=[str(path)], frames=400, steps=960, worlds=None, json=str(out))
        with pytest.raises(SystemExit, match=f"{path}: {words}"):
            mod.cmd_grids(args)
        assert not out.exists()
    # a report without the point asked for names its file too
    report = tmp_path / "study.json"
    report.write_text('{"curves": {"w": []}, "comparison": {}}')
    args = argparse.Namespace(reports=[str(report)], frames=400, steps=960, worlds=None, json=str(out))
    with pytest.raises(SystemExit, match=f"{report}: w has no A and D rows at 400 frames"):
        mod.cmd_grids(args)
    assert not out.exists()
