"""The scale study (issue 23): learning curves of A (dense stitched GT) and D (single-frame GT) over
training frames x steps, and what A recovers that D does not.

    python benchmarks/scale_study.py run --out runs/scale --stage 2      # train + score stages 1..2
    python benchmarks/scale_study.py report --out runs/scale --json benchmarks/scale_study.json \
        --figures benchmarks/figures
    python benchmarks/scale_study.py grids benchmarks/scale_study.json benchmarks/scale_angles_f10.json \
        --frames 400 --steps 960                                          # one point on two grids

``run`` writes ``OUT/study_config.yaml`` = ``configs/scale_study.yaml`` with the runs of the stages asked
for (stage 1 is ``configs/scale.yaml``'s two runs) and runs ``denserradar experiment`` on it, so every step
resumes after a kill and every finished run, world and GT in OUT is reused. ``report`` reads what the
experiment scored (``OUT/results/<world>/<table>/summary.json``, each run's ``metrics.json``), prints the
learning-curve tables, draws RPCD and RPCA against training steps per frame count and method, and measures,
on every test world, the share of the GT cells only stitching provides (dense GT minus the single-frame GT
of the same frame) that each method's points cover within δd, by range band and object/static part.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

from denserradar.io.atomic import write_text

ROOT = Path(__file__).resolve().parents[1]
STUDY_CONFIG = ROOT / "configs" / "scale_study.yaml"
sys.path.insert(0, str(Path(__file__).resolve().parent))

# stage -> runs (configs/scale_study.yaml's keys); stage 1 is configs/scale.yaml
STAGES: dict[int, tuple[str, ...]] = {
    1: ("denserradar", "single_frame_gt"),
    2: ("a_f34_s960", "d_f34_s960", "a_f3_s960", "d_f3_s960", "a_f3_s120", "d_f3_s120", "a_f34_s120",
        "d_f34_s120", "a_f10_s960", "d_f10_s960"),
    3: ("rpdnet", "a_f3_s4000", "d_f3_s4000"),
    4: ("denserradar_s1", "single_frame_gt_s1", "no_attention", "focal_last", "a_f10_s4000",
        "d_f10_s4000"),
    5: ("a_f10_s960_s1", "d_f10_s960_s1"),
}
BANDS_M = (0.0, 10.0, 20.0, 30.0, 45.0, 60.0)
BRIGHT_DB = 10.0  # a GT cell is radar-bright when its native cell is this far over the frame's median cell


def study_config(stage: int | None = None, runs: list[str] | None = None) -> dict:
    """configs/scale_study.yaml with only the runs of stages 1..``stage`` (or the named ``runs``)."""
    cfg = yaml.safe_load(STUDY_CONFIG.read_text())
    every = cfg["experiment"]["runs"]
    if runs is None:
        runs = [r for s in sorted(STAGES) if stage is None or s <= stage for r in STAGES[s]]
    unknown = [r for r in runs if r not in every]
    if unknown:
        raise SystemExit(f"{STUDY_CONFIG}: no run named {', '.join(unknown)} (runs: {', '.join(every)})")
    cfg["experiment"]["runs"] = {k: v for k, v in every.items() if k in runs}
    return cfg


def cmd_run(args) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = study_config(args.stage, args.runs.split(",") if args.runs else None)
    path = out / "study_config.yaml"
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(f"# written by {Path(__file__).name} run (stage {args.stage}, runs {args.runs})\n"
                   + yaml.safe_dump(cfg, sort_keys=False))
    os.replace(tmp, path)
    cmd = [sys.executable, "-m", "denserradar", "experiment", "--config", str(path), "--out", str(out),
           "--no-progress"]
    print("running:", " ".join(cmd), flush=True)
    if not args.dry_run:
        raise SystemExit(subprocess.call(cmd))


# ----------------------------------------------------------------------------------------------- report
def run_points(out: Path, cfg: dict) -> dict[str, dict]:
    """``{run key: {label, method, gt, frames, steps, seed}}`` of the finished runs in OUT (training frames
    and steps read from each run's ``metrics.json``)."""
    points = {}
    exp = cfg["experiment"]
    for key, run in exp["runs"].items():
        seeds = run.get("seeds") or exp.get("seeds") or [0]
        for seed in seeds:
            name = key if len(seeds) == 1 else f"{key}__s{seed}"
            metrics = out / "runs" / name / "metrics.json"
            if not metrics.is_file():
                continue
            m = json.loads(metrics.read_text())
            model = run.get("model") or {}
            points[name] = {"run": key, "label": run["label"], "gt": run.get("gt", "dense"),
                            "model": model.get("name", "denserradar"),
                            # the recipe's model and loss (not an ablation such as B or C): a learning-curve point
                            "recipe": not (set(model) - {"name"}),
                            "frames": int(m["train_frames"]), "steps": int(m["step"]), "seed": int(seed)}
    return points


def scored(out: Path) -> dict[str, dict[str, dict]]:
    """``{world: {table folder: summary.json}}`` of OUT/results."""
    res: dict[str, dict[str, dict]] = {}
    for summary in sorted((out / "results").glob("*/*/summary.json")):
        res.setdefault(summary.parent.parent.name, {})[summary.parent.name] = json.loads(summary.read_text())
    return res


def method_scores(summary: dict, label: str) -> list[dict]:
    """The per-seed ``budgets`` dicts of a row label in an evaluate summary (``label`` or ``label [seed k]``)."""
    return [v["budgets"] for k, v in summary["methods"].items() if k == label or k.startswith(f"{label} [seed ")]


def curve_table(points: dict, results: dict, world: str, table: str = "ablation") -> list[dict]:
    """One row per (method family, frames, steps): RPCD/RPCA mean and sample std (n - 1) over seeds at every budget."""
    summary = results.get(world, {}).get(table)
    if summary is None:
        return []
    rows = []
    by_label: dict[str, list[dict]] = {}
    for p in points.values():
        by_label.setdefault(p["label"], []).append(p)
    for label, ps in by_label.items():
        per_seed = method_scores(summary, label)
        if not per_seed:
            continue
        recipe = ps[0]["model"] == "denserradar" and ps[0]["recipe"]
        family = "A" if recipe and ps[0]["gt"] == "dense" else ("D" if recipe and ps[0]["gt"] == "single" else label)
        row = {"label": label, "family": family, "frames": ps[0]["frames"], "steps": ps[0]["steps"],
               "seeds": len(per_seed), "budgets": {}}
        for b in summary["budgets"]:
            rpcd = np.array([s[str(b)]["rpcd"] for s in per_seed], dtype=float)
            rpca = np.array([s[str(b)]["rpca"] for s in per_seed], dtype=float)
            # a model with fewer candidates than the budget (above detect's min_score) scores fewer points
            points = np.array([s[str(b)].get("mean_points", b) for s in per_seed], dtype=float)
            # the sample std (n - 1), as the experiment's own seed tables (report/tables.py) give it
            ddof = 1 if len(per_seed) > 1 else 0
            row["budgets"][str(b)] = {"rpcd": float(rpcd.mean()), "rpcd_std": float(rpcd.std(ddof=ddof)),
                                      "rpca": float(rpca.mean()), "rpca_std": float(rpca.std(ddof=ddof)),
                                      "mean_points": float(points.mean()),
                                      "within_tolerance": all(s[str(b)].get("within_tolerance", True)
                                                              for s in per_seed)}
        rows.append(row)
    rows.sort(key=lambda r: (r["family"], r["frames"], r["steps"]))
    return rows


def print_curves(world: str, rows: list[dict], budgets: list[int]) -> None:
    print(f"\n{world}: RPCD / RPCA (mean over seeds; ± std where 2+ seeds)")
    print("| method | train frames | steps | seeds | " + " | ".join(f"∼{b}" for b in budgets) + " |")
    print("|---|---|---|---|" + "---|" * len(budgets))
    for r in rows:
        cells = []
        for b in budgets:
            s = r["budgets"][str(b)]
            sd = f"±{s['rpcd_std']:.3f}" if r["seeds"] > 1 else ""
            short = "" if s.get("within_tolerance", True) else f" ({s['mean_points']:,.0f} pts)"
            cells.append(f"{s['rpcd']:.3f}{sd} / {s['rpca']:.3f}{short}")
        print(f"| {r['label']} | {r['frames']} | {r['steps']} | {r['seeds']} | " + " | ".join(cells) + " |")


def print_comparison(world: str, table: str, rows: dict[str, dict], budgets: list[int],
                     reference: str = "DenserRadar (A)") -> None:
    """The Table II rows of one world and GT (gated ``comparison`` or ``comparison_ungated``), with the
    reference row's RPCD and RPCA as multiples of every other row's."""
    if reference not in rows:
        return
    print(f"\n{world}, {table}: RPCD / RPCA; then {reference} ÷ row (RPCD, RPCA)")
    print("| method | " + " | ".join(f"∼{b}" for b in budgets) + " | ÷ " + " | ÷ ".join(f"∼{b}" for b in budgets) + " |")
    print("|---|" + "---|" * (2 * len(budgets)))
    ref = rows[reference]
    for name, r in rows.items():
        cells = [f"{r[b]['rpcd']:.3f} / {r[b]['rpca']:.3f}" for b in budgets]
        def ratio(a: float, d: float) -> str:
            return f"{a / d:.2f}" if d > 1e-6 else "∞"

        ratios = ["—" if name == reference else f"{ratio(ref[b]['rpcd'], r[b]['rpcd'])}, {ratio(ref[b]['rpca'], r[b]['rpca'])}"
                  for b in budgets]
        print(f"| {name} | " + " | ".join(cells) + " | " + " | ".join(ratios) + " |")


def draw_curves(curves: dict[str, list[dict]], budgets: list[int], path: Path, *,
                references: dict[str, dict[str, dict]] | None = None, worlds: list[str] | None = None,
                steps_of: dict[str, int] | None = None) -> None:
    """RPCD and RPCA against training steps (log x), one line per (A or D, training frames), one panel row per
    world and metric, one column per budget. ``references``: ``{world: {row label: {budget: {rpcd, rpca}}}}``
    of the world's comparison table; its CFAR rows are drawn as horizontal lines, a learned row that is not
    A or D (RPD-Net) as a star at its training steps (``steps_of``: ``{row label: steps}``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    worlds = [w for w in (worlds or list(curves)) if curves.get(w)]
    if not worlds:
        return
    fig, axes = plt.subplots(2 * len(worlds), len(budgets), figsize=(3.2 * len(budgets), 2.5 * 2 * len(worlds)),
                             squeeze=False)
    colours = {}
    for wi, world in enumerate(worlds):
        rows = [r for r in curves[world] if r["family"] in ("A", "D")]
        refs = (references or {}).get(world, {})
        for bi, b in enumerate(budgets):
            for mi, metric in enumerate(("rpcd", "rpca")):
                ax = axes[2 * wi + mi, bi]
                for (family, frames), grp in itertools.groupby(sorted(rows, key=lambda r: (r["family"], r["frames"],
                                                                                           r["steps"])),
                                                               key=lambda r: (r["family"], r["frames"])):
                    grp = list(grp)
                    colour = colours.setdefault(frames, f"C{len(colours)}")
                    ax.plot([r["steps"] for r in grp], [r["budgets"][str(b)][metric] for r in grp],
                            "-o" if family == "A" else "--s", color=colour, ms=3,
                            label=f"{family}, {frames} frames")
                for ri, (label, vals) in enumerate(sorted(refs.items())):
                    v = (vals.get(b) or vals.get(str(b)) or {}).get(metric)
                    if v is None:
                        continue
                    if "CFAR" in label:
                        ax.axhline(v, color="0.5", lw=0.8, ls=(0, (1, 1 + ri)), label=label)
                    elif label in (steps_of or {}) and label not in {r["label"] for r in rows}:
                        ax.plot([steps_of[label]], [v], "*", color="k", ms=7, label=label)
                ax.set_xscale("log")
                ticks = sorted({r["steps"] for r in curves[world]} | set((steps_of or {}).values()))
                ax.set_xticks(ticks, [f"{s:,}" for s in ticks])
                ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
                ax.set_title(f"{world}, ∼{b}", fontsize=8)
                ax.set_ylabel(metric.upper(), fontsize=8)
                ax.tick_params(labelsize=7)
                if 2 * wi + mi == 2 * len(worlds) - 1:
                    ax.set_xlabel("training steps (batch 2)", fontsize=8)
    axes[0, 0].legend(fontsize=6)
    fig.suptitle("Learning curves: A (dense GT, solid) vs D (single-frame GT, dashed); grey: CFAR, star: RPD-Net",
                 fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.98))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def single_gt(out: Path, world: str, cfg: dict) -> Path:
    """The single-frame GT (window 0) of a test world, built once into OUT/worlds/<world>/gt/single_study."""
    from denserradar.gt.config import GTConfig
    from denserradar.gt.runner import run_gt

    folder = out / "worlds" / world / "gt" / "single_study"
    gcfg = GTConfig.model_validate({**(cfg.get("gt") or {}), "window": 0})
    run_gt(gcfg, out / "worlds" / world / "data", folder, workers=2, save_stitched=False, progress=False)
    return folder


def recovery(out: Path, world: str, cfg: dict, summary: dict, labels: dict[str, str], *,
             delta_density_m: float) -> dict:
    """Share of the stitching-only GT cells (dense GT minus the single-frame GT of the frame) and of the
    single-scan cells that each method covers within δd (a point within ``delta_density_m``), per range band
    and object/static part, at every budget (the method's points with score above the budget's threshold,
    as the evaluation keeps them). Frames whose ±window is cut by the sequence's ends are left out.

    ``labels``: ``{method name in summary.json: row label}``. Returns ``{label: {budget: rows}}``."""
    from scipy.spatial import cKDTree
    from stitch_share import object_mask

    from denserradar.gt.config import GTConfig
    from denserradar.gt.gate import doppler_max_log_power
    from denserradar.io.dataset import open_dataset
    from denserradar.io.gt_store import GTStore, load_gt
    from denserradar.io.predictions import open_predictions
    from denserradar.metrics.evaluate import in_region
    from denserradar.metrics.config import EvalConfig

    window = int((cfg.get("gt") or {}).get("window", 10))
    dense = GTStore(out / "worlds" / world / "gt" / "dense")
    single = GTStore(single_gt(out, world, cfg))
    grid = dense.fine_grid
    shape = np.array(grid.spatial_shape)
    sequences = {s.name: s for s in open_dataset(out / "worlds" / world / "data")}
    split_cfg = GTConfig().split
    # the region the evaluation cut the GT and every method to (its results folder's config)
    region_cfg = yaml.safe_load((out / "results" / world / "ablation" / "config.yaml").read_text()).get("region")
    region = EvalConfig.model_validate({"region": region_cfg} if region_cfg else {}).region
    bands = [(lo, hi) for lo, hi in itertools.pairwise(BANDS_M) if lo < grid.max_range_m]
    # per frame: GT centres of the stitching-only and single-scan cells, their band and part
    frames = []
    for key in dense.frames():
        occ_d, _, meta = load_gt(dense.path(key))
        if int(meta.get("window_frames", 0)) < 2 * window + 1 or not single.has(key):
            continue
        occ_s, _, _ = load_gt(single.path(key))
        lin_d = np.ravel_multi_index(occ_d.astype(np.int64).T, shape)
        lin_s = np.ravel_multi_index(occ_s.astype(np.int64).T, shape)
        only = ~np.isin(lin_d, lin_s)
        xyz = grid.index_to_cartesian(occ_d.astype(np.float64))
        keep = in_region(xyz, region) if region.active else np.ones(len(xyz), dtype=bool)
        seq = sequences[key.sequence]
        obj = object_mask(xyz, seq.read_labels(key.radar_index).boxes, seq.calibration.radar_to_lidar,
                          box_scale=split_cfg.box_scale, box_margin_m=split_cfg.box_margin_m)
        rng = np.linalg.norm(xyz, axis=1)
        band = np.digitize(rng, [hi for _, hi in bands[:-1]])
        # can the radar see the cell? its native cell's Doppler-max power over the frame's median cell (dB)
        log_p = doppler_max_log_power(seq.read_radar(key.radar_index).power)
        native = occ_d.astype(np.int64) // dense.factor
        over_db = 10.0 * (log_p[native[:, 0], native[:, 1], native[:, 2]] - np.median(log_p))
        frames.append((key, xyz[keep], only[keep], obj[keep], band[keep], over_db[keep]))
    bright = {"threshold_db": BRIGHT_DB}
    for kind, name in ((False, "single"), (True, "only")):
        over = np.concatenate([f[5][f[2] == kind] for f in frames]) if frames else np.zeros(0)
        bright[name] = {"cells": int(len(over)), "bright_share": float(np.mean(over >= BRIGHT_DB)) if len(over) else
                        float("nan"), "median_over_db": float(np.median(over)) if len(over) else float("nan")}
    result: dict[str, dict] = {}
    for method, label in labels.items():
        entry = summary["methods"].get(method)
        if entry is None:
            continue
        preds = open_predictions(method, summary["predictions"][method])
        per_budget = {}
        for b, bres in entry["budgets"].items():
            thr = float(bres["threshold"])  # JSON keeps ±inf as a string
            counts = np.zeros((len(bands), 2, 2, 2), dtype=np.int64)  # band, part, (single, only), (n, covered)
            for key, xyz, only, obj, band, _ in frames:
                got = preds.load(key)
                pxyz, pscore = got if got is not None else (np.zeros((0, 3)), np.zeros(0))
                sel = pscore > thr
                pxyz = pxyz[sel]
                if region.active and len(pxyz):
                    pxyz = pxyz[in_region(pxyz, region)]
                if len(pxyz):
                    d, _ = cKDTree(pxyz).query(xyz, k=1, distance_upper_bound=delta_density_m)
                    cov = np.isfinite(d)
                else:
                    cov = np.zeros(len(xyz), dtype=bool)
                for part in (0, 1):
                    for kind in (0, 1):
                        m = (obj == bool(part)) & (only == bool(kind))
                        np.add.at(counts[:, part, kind, 0], band[m], 1)
                        np.add.at(counts[:, part, kind, 1], band[m & cov], 1)
            rows = []
            for bi, (lo, hi) in enumerate(bands + [(0.0, grid.max_range_m)]):
                c = counts[bi] if bi < len(bands) else counts.sum(axis=0)
                for part, name in ((0, "static"), (1, "objects"), (None, "all")):
                    cc = c[part] if part is not None else c.sum(axis=0)
                    rows.append({"band_m": [lo, min(hi, grid.max_range_m)], "part": name,
                                 "single_cells": int(cc[0, 0]), "single_covered": int(cc[0, 1]),
                                 "only_cells": int(cc[1, 0]), "only_covered": int(cc[1, 1])})
            per_budget[b] = rows
        result[label] = per_budget
    return {"frames": len(frames), "delta_density_m": delta_density_m, "radar_brightness": bright, "methods": result}


def cmd_report(args) -> None:
    out = Path(args.out)
    cfg_path = out / "study_config.yaml"
    cfg = yaml.safe_load(cfg_path.read_text()) if cfg_path.is_file() else study_config()
    full = study_config()  # every run of the study, finished or not, to find their folders
    points = run_points(out, full)
    results = scored(out)
    if not results:
        raise SystemExit(f"{out}/results: nothing scored yet (run `{Path(__file__).name} run --out {out}` first)")
    budgets = next(iter(next(iter(results.values())).values()))["budgets"]
    report = {"out": str(out), "points": points, "curves": {}, "comparison": {}, "recovery": {}}
    for world in results:
        rows = curve_table(points, results, world)
        report["curves"][world] = rows
        print_curves(world, rows, budgets)
        for table in ("comparison", "comparison_ungated"):
            summary = results[world].get(table)
            if summary is None:
                continue
            report["comparison"].setdefault(world, {})[table] = {
                k: {b: {"rpcd": v["budgets"][str(b)]["rpcd"], "rpca": v["budgets"][str(b)]["rpca"]}
                    for b in budgets} for k, v in summary["methods"].items()}
            print_comparison(world, table, report["comparison"][world][table], budgets)
    if args.figures:
        # the worlds no recipe was chosen on (report_*), or every world if the study has none
        shown = [w for w in report["curves"] if w.startswith("report")] or list(report["curves"])
        refs = {w: (report["comparison"].get(w) or {}).get("comparison", {}) for w in shown}
        draw_curves(report["curves"], budgets, Path(args.figures) / "scale_learning_curves.png", references=refs,
                    worlds=shown, steps_of={p["label"]: p["steps"] for p in points.values()})
        print(f"\nfigure: {Path(args.figures) / 'scale_learning_curves.png'} ({', '.join(shown)})")
    if not args.no_recovery:
        delta = float(((cfg.get("eval") or {}).get("delta_density_m")) or 0.3)
        for world in results:
            summary = results[world].get("ablation")
            if summary is None:
                continue
            # every A and D row (each seed its own entry)
            ad = {p["label"] for p in points.values() if p["model"] == "denserradar" and p["recipe"]}
            labels = {m: m for m in summary["methods"] if any(m == a or m.startswith(a + " [seed ") for a in ad)}
            rec = recovery(out, world, cfg, summary, labels, delta_density_m=delta)
            report["recovery"][world] = rec
            print(f"\n{world}: share of GT cells covered within δd = {delta} m ({rec['frames']} frames), "
                  "single-scan cells | stitching-only cells, all parts, 0-max range")
            rb = rec["radar_brightness"]
            print(f"  radar-bright (native cell >= +{rb['threshold_db']:.0f} dB over the frame's median cell): "
                  f"single-scan cells {rb['single']['bright_share']:.1%} (median +{rb['single']['median_over_db']:.1f} dB), "
                  f"stitching-only cells {rb['only']['bright_share']:.1%} (median +{rb['only']['median_over_db']:.1f} dB)")
            for label, per_budget in rec["methods"].items():
                cells = []
                for b, rows in per_budget.items():
                    r = rows[-1]
                    cells.append(f"∼{b}: {r['single_covered'] / max(1, r['single_cells']):.3f} | "
                                 f"{r['only_covered'] / max(1, r['only_cells']):.3f}")
                print(f"  {label}: " + "; ".join(cells))
    if args.json:
        write_text(args.json, json.dumps(report, separators=(",", ":")) + "\n")  # ~0.4 MB: one line
        print(f"\nwrote {args.json}")


def grid_point(report: dict, world: str, frames: int, steps: int, *, source: str | None = None) -> dict:
    """One study point of a ``report --json`` file on one world: A and D (mean ± sample std over seeds), the CFAR rows,
    A ÷ D and A ÷ each CFAR row's RPCD, and the stitching-only share of the dense GT, by budget *index* (each
    grid scales the budgets to its cells, so budget k of one grid is budget k of the other).

    Returns ``{budgets, A, D: {seeds, rpcd, rpcd_std, rpca, rpca_std: [per budget]}, cfar: {row: {rpcd, rpca}},
    a_over_d: [..], a_beyond_spread: [..], d_beyond_spread: [..], a_over_cfar: {row: [..]}, only_share}``.
    A lead is "beyond the spread" when the mean difference exceeds the two stds summed (evaluate's ✓). ``source``:
    the file the report came from, for the error when the point is missing."""
    rows = [r for r in report["curves"].get(world, []) if r["frames"] == frames and r["steps"] == steps]
    fam = {r["family"]: r for r in rows if r["family"] in ("A", "D")}
    if set(fam) != {"A", "D"}:
        raise SystemExit(f"{source or report.get('out', '?')}: {world} has no A and D rows at {frames} frames x {steps} steps "
                         f"(points: {sorted({(r['family'], r['frames'], r['steps']) for r in report['curves'].get(world, [])})})")
    budgets = list(fam["A"]["budgets"])
    out = {"budgets": [int(b) for b in budgets]}
    for f in ("A", "D"):
        out[f] = {"seeds": fam[f]["seeds"], **{k: [fam[f]["budgets"][b][k] for b in budgets]
                                              for k in ("rpcd", "rpcd_std", "rpca", "rpca_std")}}
    a, d = out["A"], out["D"]
    out["a_over_d"] = [x / y for x, y in zip(a["rpcd"], d["rpcd"])]
    spread = [sa + sd for sa, sd in zip(a["rpcd_std"], d["rpcd_std"])]
    two = a["seeds"] > 1 and d["seeds"] > 1  # no spread is known from one seed
    out["a_beyond_spread"] = [bool(two and x - y > s) for x, y, s in zip(a["rpcd"], d["rpcd"], spread)]
    out["d_beyond_spread"] = [bool(two and y - x > s) for x, y, s in zip(a["rpcd"], d["rpcd"], spread)]
    comp = (report["comparison"].get(world) or {}).get("comparison", {})
    out["cfar"] = {k: {m: [v[b][m] for b in budgets] for m in ("rpcd", "rpca")}  # budgets: the JSON's str keys
                   for k, v in comp.items() if "CFAR" in k}
    out["a_over_cfar"] = {k: [x / y for x, y in zip(a["rpcd"], v["rpcd"])] for k, v in out["cfar"].items()}
    rec = (report.get("recovery") or {}).get(world) or {}
    per_budget = next(iter((rec.get("methods") or {}).values()), None)  # any method's rows hold the GT's counts
    whole = next(iter(per_budget.values()))[-1] if per_budget else None  # the full-range, all-parts row
    out["only_share"] = (whole["only_cells"] / max(1, whole["only_cells"] + whole["single_cells"])
                         if whole else None)
    return out


def load_report(path: str | Path) -> dict:
    """A ``report --json`` file; a missing, unreadable or foreign file is one line naming it."""
    try:
        report = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SystemExit(f"{path}: cannot read a study report ({exc})") from exc
    if not isinstance(report, dict) or not isinstance(report.get("curves"), dict):
        raise SystemExit(f"{path}: not a study report (no 'curves'; write one with `{Path(__file__).name} report "
                         "--out OUT --json FILE`)")
    return report


def cmd_grids(args) -> None:
    """A and D and the CFAR rows at one (frames, steps) point of two studies on different grids."""
    stems = [Path(p).stem for p in args.reports]
    # each study's row name: its file's stem, or its path where two files share one
    sources = {(stem if stems.count(stem) == 1 else str(p)): p for stem, p in zip(stems, args.reports)}
    reports = {name: load_report(p) for name, p in sources.items()}
    worlds = args.worlds.split(",") if args.worlds else sorted(set.intersection(*(set(r["curves"])
                                                                                   for r in reports.values())))
    table = {}
    for world in worlds:
        print(f"\n{world}: {args.frames} training frames x {args.steps} steps; RPCD / RPCA (A, D: mean ± sample std "
              "over seeds); budgets scaled to each grid, compared by index")
        print("| study | row | seeds | budget 1 | budget 2 | budget 3 | budget 4 |")
        print("|---|---|---|---|---|---|---|")
        for name, rep in reports.items():
            g = grid_point(rep, world, args.frames, args.steps, source=sources[name])
            table.setdefault(world, {})[name] = g
            print(f"| {name} | budget (points per frame) | | " + " | ".join(f"∼{b}" for b in g["budgets"]) + " |")
            for f in ("A", "D"):
                r = g[f]
                cells = [f"{x:.3f}±{sx:.3f} / {y:.3f}" for x, sx, y in zip(r["rpcd"], r["rpcd_std"], r["rpca"])]
                print(f"| {name} | {f} | {r['seeds']} | " + " | ".join(cells) + " |")
            # whose lead exceeds the two seeds' sample stds summed (evaluate's ✓)
            flags = [("A ✓" if fa else ("D ✓" if fd else "")) for fa, fd in zip(g["a_beyond_spread"], g["d_beyond_spread"])]
            print(f"| {name} | A ÷ D | | " + " | ".join(f"{x:.3f} {fl}".strip() for x, fl in zip(g["a_over_d"], flags))
                  + " |")
            for k, v in g["a_over_cfar"].items():
                print(f"| {name} | A ÷ {k} | | " + " | ".join(f"{x:.2f}" for x in v) + " |")
            if g["only_share"] is not None:
                print(f"| {name} | stitching-only share of the dense GT | | {g['only_share']:.1%} | | | |")
    if args.json:
        write_text(args.json, json.dumps(table, indent=1) + "\n")
        print(f"\nwrote {args.json}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="train and score the study's runs (resumable)")
    r.add_argument("--out", required=True)
    r.add_argument("--stage", type=int, default=None, help="stages 1..N (default: every stage)")
    r.add_argument("--runs", default=None, help="comma-separated run keys instead of stages")
    r.add_argument("--dry-run", action="store_true", help="write the config and print the command only")
    r.set_defaults(func=cmd_run)
    p = sub.add_parser("report", help="tables, figures and the stitching-only recovery from a study folder")
    p.add_argument("--out", required=True)
    p.add_argument("--json", default=None)
    p.add_argument("--figures", default=None)
    p.add_argument("--no-recovery", action="store_true")
    p.set_defaults(func=cmd_report)
    g = sub.add_parser("grids", help="one (frames, steps) point of two or more studies' report JSONs side by side")
    g.add_argument("reports", nargs="+", help="report --json files, e.g. benchmarks/scale_study.json")
    g.add_argument("--frames", type=int, required=True, help="training frames of the point (metrics.json)")
    g.add_argument("--steps", type=int, required=True)
    g.add_argument("--worlds", default=None, help="comma-separated test worlds (default: those every study has)")
    g.add_argument("--json", default=None)
    g.set_defaults(func=cmd_grids)
    args = ap.parse_args()
    args.func(args)


if __name__ == "__main__":
    main()
