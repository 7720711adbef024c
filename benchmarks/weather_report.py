"""Per-weather Table II of a finished experiment, with the ratios the all-weather issue (24) asks about.

    python benchmarks/weather_report.py runs/allweather                       # every world of the folder
    python benchmarks/weather_report.py runs/allweather --clear clear --baseline CA-CFAR --json out.json

Reads ``OUT/results/<world>/comparison/summary.json`` (every method at every budget, one entry per training
seed: ``"<label> [seed N]"``) and prints, per world, RPCD / RPCA as mean ± std over the seeds of each row; then
each learned row's ratio to ``--baseline`` (default the devkit's cube CA-CFAR) per world and budget, with the
issue's bar (≥ 1.5× RPCD and RPCA at every budget) checked on the seed means; then each learned row's RPCD in
every world over its RPCD in ``--clear`` (the issue's ``snow ≥ 0.8 × clear``).

The development-world view: ``OUT/runs/<run>/metrics.json`` holds each run's validation RPCD / RPCA on the
training world's held-out frames (``train.val_budget`` points); ``--dev`` prints them per row, the numbers a
recipe is chosen on (the test worlds are for reporting).
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import numpy as np

SEED = re.compile(r"^(.*) \[seed (\d+)\]$")


def world_rows(summary: dict) -> dict[str, dict[str, list[tuple[float, float]]]]:
    """``{row label: {budget: [(rpcd, rpca) per seed]}}`` of one ``evaluate`` summary."""
    rows: dict[str, dict[str, list[tuple[float, float]]]] = {}
    for name, method in summary["methods"].items():
        m = SEED.match(name)
        label = m.group(1) if m else name
        for budget, v in method["budgets"].items():
            rows.setdefault(label, {}).setdefault(budget, []).append((float(v["rpcd"]), float(v["rpca"])))
    return rows


def load(out: Path) -> dict[str, dict]:
    """``{world: world_rows}`` of every scored world of the experiment folder ``out``."""
    worlds = {}
    for path in sorted((out / "results").glob("*/comparison/summary.json")):
        worlds[path.parent.parent.name] = world_rows(json.loads(path.read_text()))
    if not worlds:
        raise SystemExit(f"error: {out}/results/*/comparison/summary.json: no scored world (run the experiment first)")
    return worlds


def mean(values: list[tuple[float, float]]) -> np.ndarray:
    return np.asarray(values, dtype=float).mean(axis=0)


def print_tables(worlds: dict, baseline: str, clear: str | None) -> dict:
    report: dict = {"worlds": {}, "ratios": {}, "weather_over_clear": {}}
    budgets = sorted(next(iter(next(iter(worlds.values())).values())), key=int)
    head = " | " + " | ".join(f"∼{b}" for b in budgets) + " |"
    for world, rows in worlds.items():
        print(f"\n### {world}\n\n| method | seeds{head}\n|---|---|" + "---|" * len(budgets))
        report["worlds"][world] = {}
        for label, per_budget in rows.items():
            cells = []
            for b in budgets:
                a = np.asarray(per_budget[b], dtype=float)
                sd = a.std(axis=0, ddof=1) if len(a) > 1 else np.zeros(2)
                cells.append(f"{a[:, 0].mean():.3f}±{sd[0]:.3f} / {a[:, 1].mean():.3f}±{sd[1]:.3f}")
                report["worlds"][world].setdefault(label, {})[b] = {"rpcd": a[:, 0].tolist(), "rpca": a[:, 1].tolist()}
            print(f"| {label} | {len(per_budget[budgets[0]])} | " + " | ".join(cells) + " |")
    learned = [label for label, per in next(iter(worlds.values())).items() if len(per[budgets[0]]) > 1]
    print(f"\n### Learned rows ÷ {baseline} (RPCD / RPCA of the seed means; ✓ = both ≥ 1.5× at every budget)\n")
    print(f"| world | method{head}\n|---|---|" + "---|" * len(budgets))
    for world, rows in worlds.items():
        if baseline not in rows:
            continue
        for label in learned:
            ratios = [mean(rows[label][b]) / mean(rows[baseline][b]) for b in budgets]
            ok = all(r[0] >= 1.5 and r[1] >= 1.5 for r in ratios)
            report["ratios"].setdefault(world, {})[label] = [r.tolist() for r in ratios]
            print(f"| {world} | {label} {'✓' if ok else '✗'} | " + " | ".join(f"{r[0]:.2f} / {r[1]:.2f}" for r in ratios)
                  + " |")
    if clear is not None and clear in worlds:
        print(f"\n### Each world's RPCD ÷ the {clear} world's (seed means; the issue's bar for snow: ≥ 0.8)\n")
        print(f"| world | method{head}\n|---|---|" + "---|" * len(budgets))
        for world, rows in worlds.items():
            if world == clear:
                continue
            for label in learned:
                r = [mean(rows[label][b])[0] / mean(worlds[clear][label][b])[0] for b in budgets]
                report["weather_over_clear"].setdefault(world, {})[label] = r
                print(f"| {world} | {label} | " + " | ".join(f"{x:.2f}" for x in r) + " |")
    return report


def print_dev(out: Path) -> dict:
    """Validation RPCD / RPCA on the training world's held-out frames, per run (development data)."""
    dev: dict[str, list[tuple[float, float]]] = {}
    for path in sorted((out / "runs").glob("*/metrics.json")):
        m = json.loads(path.read_text())["metrics"]
        if "val_rpcd" in m:
            dev.setdefault(re.sub(r"__s\d+$", "", path.parent.name), []).append((m["val_rpcd"], m["val_rpca"]))
    print("\n### Development: validation on the training world's held-out frames (train.val_budget points)\n")
    print("| run | seeds | val RPCD | val RPCA |\n|---|---|---|---|")
    for run, values in dev.items():
        a = np.asarray(values, dtype=float)
        sd = a.std(axis=0, ddof=1) if len(a) > 1 else np.zeros(2)
        print(f"| {run} | {len(a)} | {a[:, 0].mean():.3f}±{sd[0]:.3f} | {a[:, 1].mean():.3f}±{sd[1]:.3f} |")
    return {k: [list(v) for v in vs] for k, vs in dev.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path, help="a finished `denserradar experiment` folder")
    ap.add_argument("--baseline", default="CA-CFAR", help="the row every learned row is divided by (CA-CFAR)")
    ap.add_argument("--clear", default="clear", help="the clear-weather world the others are divided by")
    ap.add_argument("--dev", action="store_true", help="also the runs' validation metrics (development data)")
    ap.add_argument("--json", type=Path, help="also write every number here")
    args = ap.parse_args()
    report = print_tables(load(args.out), args.baseline, args.clear)
    if args.dev:
        report["development"] = print_dev(args.out)
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
