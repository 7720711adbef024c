"""The generative detector (flowmatch) against DenserRadar: cost on CPU, and quality against sampling steps.

    python benchmarks/bench_generative.py                   # mini grid: train step, latency per frame (~3 min)
    python benchmarks/bench_generative.py --reps 10 --json out.json
    python benchmarks/bench_generative.py --grid paper --infer-only --reps 2   # paper-scale latency (~2 min)
    python benchmarks/bench_generative.py --toy             # planted-cell toy: DenserRadar vs flowmatch, both losses
    python benchmarks/bench_generative.py --quality RUN --data DATA --gt GT_DIR --out OUT --steps 1,2,4
        # a trained flowmatch run: detect at each number of sampling steps and score every cloud with
        # `evaluate` (RPCD / RPCA at the fixed budgets), DenserRadar's detections beside it with --pred NAME=DIR

Both models are built through the registry (``models/registry.py``) from the config that
``configs/generative.yaml`` trains them with (``model.loss.focal_weight`` 20, default widths), on the mini grid
after the experiment's elevation crop, ``(D, R, E, A) = (16, 128, 12, 48)``, and timed with the same batch,
threads (2) and mixed-precision rule (``train.amp: auto``) as ``denserradar train``. The measurements run in one
subprocess, interleaved round by round (both models see the same load). Timings are the median over
``--reps`` after one warm-up round, in wall and in process CPU seconds; the machine's load average is
printed with them (timings on a loaded machine are upper bounds of the idle ones).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

MINI_CROPPED = (16, 128, 12, 48)  # RadarGrid.mini() with train.data.elevation_rows [2, 14]
MODEL = {"loss": {"focal_weight": 20.0}}  # configs/generative.yaml's model section
# configs/paper.yaml: the kradar grid (64 Doppler x 256 range x 37 elevation x 107 azimuth) after its crop to
# elevation rows [8, 28], and its widths (the paper's)
GRIDS = {"mini": (MINI_CROPPED, {}), "paper": ((64, 256, 20, 107), {"widths": [64, 128, 256, 512]})}


def build(name: str, shape, *, flowmatch: dict | None = None, model: dict | None = None):
    import torch

    from denserradar.models.config import ModelConfig
    from denserradar.models.registry import build_task
    from denserradar.train.batching import amp_dtype_for
    from denserradar.train.config import TrainConfig

    torch.manual_seed(0)
    model = ModelConfig.model_validate({**MODEL, **(model or {}), "name": name,
                                        **({"flowmatch": flowmatch} if flowmatch else {})})
    train = TrainConfig(lr=2e-3)
    task = build_task(name, model, train, doppler_bins=shape[0])
    task.configure(amp_dtype=amp_dtype_for(train.amp, torch.device("cpu")), channels_last=train.channels_last)
    task.setup()
    return task


def fake_batch(shape, batch: int, *, occupancy: float = 0.01, seed: int = 0) -> dict:
    import torch

    g = torch.Generator().manual_seed(seed)
    fine = tuple(2 * n for n in shape[1:])
    target = (torch.rand((batch, *fine), generator=g) < occupancy).float()
    return {"input": torch.randn((batch, *shape), generator=g), "log_power_max": torch.randn((batch, *shape[1:])),
            "target": target, "mask": torch.ones_like(target, dtype=torch.bool),
            "key": [f"bench/{i:05d}" for i in range(batch)]}


def timed(fn) -> tuple[float, float]:
    """(wall s, process CPU s) of one call of ``fn``."""
    w0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - w0, time.process_time() - c0


def worker(spec: dict) -> dict:
    """Every measurement in one process, *interleaved*: round r times one training step of each model, then
    one frame of inference of DenserRadar and of flowmatch at each K, so both see the same machine load.
    Returns per row the median wall and process-CPU seconds over the rounds after the warm-up round."""
    import torch

    torch.set_num_threads(spec.get("threads", 2))
    shape, reps, steps = tuple(spec["shape"]), spec["reps"], spec["steps"]
    model = spec.get("model") or {}
    tasks = {"denserradar": build("denserradar", shape, model=model), "flowmatch": build("flowmatch", shape, model=model)}
    train = not spec.get("infer_only", False)
    train_batch = fake_batch(shape, spec["batch"]) if train else None
    infer_batch = fake_batch(shape, 1)
    rows = [("denserradar", None)] + [("flowmatch", k) for k in steps]
    train_t = {name: [] for name in tasks}
    infer_t = {row: [] for row in rows}
    for r in range(reps + 1):
        for name, task in tasks.items():
            if not train:
                break
            task.train_mode()
            train_t[name].append(timed(lambda task=task, r=r: task.training_step(train_batch, r)))
        for name, k in rows:
            task = tasks[name]
            task.eval_mode()
            run = ((lambda task=task: task.predict(infer_batch)) if k is None
                   else (lambda task=task, k=k: task.sample(infer_batch, steps=k)))
            infer_t[(name, k)].append(timed(run))

    def median(pairs, i):
        return statistics.median(p[i] for p in pairs[1:]) if pairs else float("nan")  # round 0 is the warm-up

    return {"rows": [{"model": name, "sampling_steps": k, "params": tasks[name].num_parameters(),
                      "amp": str(tasks[name].amp_dtype),
                      "train_wall_s_per_step": median(train_t[name], 0), "train_cpu_s_per_step": median(train_t[name], 1),
                      "infer_wall_s_per_frame": median(infer_t[(name, k)], 0),
                      "infer_cpu_s_per_frame": median(infer_t[(name, k)], 1)} for name, k in rows]}


def run(spec: dict) -> dict:
    src = Path(__file__).resolve().parents[1] / "src"
    env = {**os.environ, "PYTHONPATH": f"{src}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    res = subprocess.run([sys.executable, __file__, "--worker", json.dumps(spec)], capture_output=True, text=True,
                         env=env, check=False)
    if res.returncode:
        raise RuntimeError(res.stderr.strip().splitlines()[-1] if res.stderr.strip() else "worker failed")
    return json.loads(res.stdout.strip().splitlines()[-1])


def cost_table(reps: int, batch: int, steps: list[int], *, grid: str = "mini", infer_only: bool = False) -> list[dict]:
    """Train step (batch ``batch``) and latency per frame of DenserRadar and flowmatch at each K on ``grid``."""
    shape, model = GRIDS[grid]
    load = os.getloadavg()
    rows = run({"shape": list(shape), "reps": reps, "batch": batch, "steps": steps, "model": model,
                "infer_only": infer_only})["rows"]
    load_end = os.getloadavg()
    for r in rows:
        r["load_average_1min"] = [load[0], load_end[0]]
        r["shape"] = list(shape)
    return rows


def print_cost(rows: list[dict], batch: int) -> None:
    ref = rows[0]
    a, b = ref["load_average_1min"]
    print(f"grid {tuple(ref['shape'])} (D, R, E, A), 2 threads, train batch {batch}, amp {ref['amp']}; 1-min load "
          f"average {a:.2f} at start, {b:.2f} at end, on {os.cpu_count()} cores (wall times inflate with load; "
          f"process CPU time less so)")
    print("| model | K | params | train wall s/step | train CPU s/step | × (CPU) | infer wall s/frame | "
          "infer CPU s/frame | × (CPU) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['model']} | {r['sampling_steps'] or '–'} | {r['params']:,} | {r['train_wall_s_per_step']:.3f} | "
              f"{r['train_cpu_s_per_step']:.3f} | {r['train_cpu_s_per_step'] / ref['train_cpu_s_per_step']:.2f} | "
              f"{r['infer_wall_s_per_frame']:.3f} | {r['infer_cpu_s_per_frame']:.3f} | "
              f"{r['infer_cpu_s_per_frame'] / ref['infer_cpu_s_per_frame']:.2f} |")


def planted_frames(frames: int, seed: int, *, amplitude: float = 3.0, cells: int = 6, shape=(4, 8, 4, 8)) -> dict:
    """A batch of toy frames: unit-normal radar ``(frames, D, R, E, A)`` with ``cells`` native cells per frame
    raised by ``amplitude`` in one random Doppler bin; the GT (on the ×2 grid) occupies 3 of each raised cell's
    8 children (the pattern of tests/conftest.py), every voxel observed."""
    import torch

    g = torch.Generator().manual_seed(seed)
    d, r, e, a = shape
    radar = torch.randn((frames, d, r, e, a), generator=g)
    target = torch.zeros((frames, 2 * r, 2 * e, 2 * a))
    for b in range(frames):
        picked = torch.stack([torch.randint(0, n, (cells,), generator=g) for n in (r, e, a)], 1)
        for ri, ei, ai in picked.tolist():
            radar[b, int(torch.randint(0, d, (1,), generator=g)), ri, ei, ai] += amplitude
            for dr, de, da in ((0, 0, 0), (1, 1, 1), (1, 0, 1)):
                target[b, 2 * ri + dr, 2 * ei + de, 2 * ai + da] = 1.0
    return {"input": radar, "target": target, "mask": torch.ones_like(target, dtype=torch.bool),
            "key": [f"{seed}/{i + 1:05d}" for i in range(frames)]}


def top_k_precision(score, target) -> float:
    """Mean over frames of the share of GT voxels among the top-|GT| scores (score, target (B, fR, fE, fA))."""
    import torch

    shares = []
    for s, t in zip(score, target):
        k = int(t.sum())
        shares.append(float(t.flatten()[torch.topk(s.flatten(), k).indices].sum()) / k)
    return sum(shares) / len(shares)


def toy_comparison(seeds: list[int], steps: int, k_values: list[int]) -> None:
    """Held-out top-|GT| precision of DenserRadar and flowmatch (both losses, each K) trained with the same
    steps on the planted-cell toy (16 training frames, batch 2, widths 8-8-16-16, lr 5e-3; 8 test frames)."""
    import torch

    from denserradar.models.config import FlowMatchConfig, ModelConfig
    from denserradar.models.registry import build_task
    from denserradar.train.config import TrainConfig

    torch.set_num_threads(1)
    print(f"toy: {steps} steps, batch 2, held-out top-|GT| precision on 8 frames per seed")
    print("| model | " + " | ".join(f"seed {s}" for s in seeds) + " |")
    print("|---|" + "---|" * len(seeds))
    variants = [("denserradar", None)] + [("flowmatch", loss) for loss in ("hybrid", "velocity_mse")]
    for name, loss in variants:
        scores: dict[str, list[float]] = {}
        for seed in seeds:
            train, test = planted_frames(16, seed), planted_frames(8, 100 + seed)
            torch.manual_seed(seed)
            model = ModelConfig(name=name, widths=[8, 8, 16, 16],
                                **({"flowmatch": FlowMatchConfig(loss=loss)} if loss else {}))
            task = build_task(name, model, TrainConfig(amp="off", lr=5e-3, warmup_steps=0), doppler_bins=4)
            task.configure()
            task.setup()
            for step in range(steps):
                i = (2 * step) % 16
                task.train_mode()
                task.training_step({k: v[i:i + 2] for k, v in train.items()}, step)
            task.eval_mode()
            if loss is None:
                scores.setdefault("denserradar", []).append(top_k_precision(task.predict(test), test["target"]))
                continue
            for k in k_values:
                scores.setdefault(f"flowmatch ({loss}) K = {k}", []).append(
                    top_k_precision(task.sample(test, steps=k), test["target"]))
        for row, values in scores.items():
            print(f"| {row} | " + " | ".join(f"{v:.3f}" for v in values) + " |", flush=True)
    print(f"chance: {float(planted_frames(8, 100)['target'].mean()):.3f}")


def quality_vs_steps(run_dir: Path, data: Path, gt: Path, out: Path, steps: list[int], preds: list[str],
                     cache: Path | None = None, eval_config: Path | None = None) -> None:
    """Detect with a trained flowmatch checkpoint at each K (a copy of the checkpoint whose config says K) and
    score every cloud together with ``evaluate``; prints evaluate's table."""
    import torch

    from denserradar.cli import main
    from denserradar.train.checkpoint import load_checkpoint

    ckpt_path = run_dir / "checkpoint.pt"
    ckpt = load_checkpoint(ckpt_path)
    if ckpt["task"] != "flowmatch":
        raise SystemExit(f"error: {ckpt_path}: a {ckpt['task']!r} checkpoint, not flowmatch")
    out.mkdir(parents=True, exist_ok=True)
    pred_args = list(preds)
    for k in steps:
        copy = json.loads(json.dumps(ckpt["config"]))
        copy["model"].setdefault("flowmatch", {})["sampling_steps"] = k
        kdir = out / f"K{k}"
        kdir.mkdir(exist_ok=True)
        kckpt = kdir / "checkpoint.pt"
        if not kckpt.is_file():
            torch.save({**ckpt, "config": copy, "config_hash": f"{ckpt['config_hash']}-K{k}"}, kckpt)
        t0 = time.perf_counter()
        _cli(main, ["detect", str(data), str(kdir / "det"), "--checkpoint", str(kckpt), "--cache",
                    str(cache or run_dir / "cache"), "--device", "cpu", "--no-progress"])
        print(f"K={k}: detect {time.perf_counter() - t0:.1f} s", flush=True)
        pred_args += ["--pred", f"flowmatch_K{k}={kdir / 'det'}"]
    conf = ["--config", str(eval_config)] if eval_config is not None else []
    _cli(main, ["evaluate", "--gt", str(gt), *pred_args, *conf, "--overwrite", str(out / "evaluate")])
    print_quality(json.loads((out / "evaluate" / "summary.json").read_text()))


def print_quality(summary: dict) -> None:
    """RPCD / RPCA (mean of per-frame values), F-score and whether each budget was met, 3 decimals, from
    ``evaluate``'s ``summary.json``."""
    methods = summary["methods"]
    budgets = list(next(iter(methods.values()))["budgets"])
    print(f"{summary['n_frames']} frames; RPCD/RPCA (F-score) per budget (points/frame on this grid); † = budget missed")
    print("| method | " + " | ".join(f"∼{b}" for b in budgets) + " |")
    print("|---|" + "---|" * len(budgets))
    for name, m in methods.items():
        cells = []
        for b in budgets:
            c = m["budgets"][b]
            mark = "" if c.get("within_tolerance", True) else " †"
            fscore = "–" if c.get("fscore") is None else f"{c['fscore']:.3f}"
            cells.append(f"{c['rpcd']:.3f}/{c['rpca']:.3f} ({fscore}){mark}")
        print(f"| {name} | " + " | ".join(cells) + " |")


def _cli(main, argv: list[str]) -> None:
    try:
        main(["-q", *argv])
    except SystemExit as exc:
        if exc.code:
            raise SystemExit(f"error: denserradar {' '.join(argv)} exited with {exc.code}") from None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--reps", type=int, default=5, help="timed repetitions (median; one warm-up first)")
    ap.add_argument("--batch", type=int, default=2, help="training batch (configs/generative.yaml: 2)")
    ap.add_argument("--steps", default="1,2,4", help="sampling steps K to time / to score")
    ap.add_argument("--json", type=Path, help="also write the rows here")
    ap.add_argument("--quality", type=Path, metavar="RUN", help="a trained flowmatch run folder (checkpoint.pt)")
    ap.add_argument("--data", type=Path)
    ap.add_argument("--gt", type=Path)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--cache", type=Path, help="radar cache root (default RUN/cache; an experiment's: OUT/cache)")
    ap.add_argument("--pred", action="append", default=[], metavar="NAME=DIR", help="other clouds to score beside")
    ap.add_argument("--eval-config", type=Path, help="YAML for evaluate (e.g. the experiment's eval.region: "
                    "`eval: {region: {elevation_deg: [LO, HI]}}`, as the protocol scores inside the model's rows)")
    ap.add_argument("--toy", action="store_true", help="the planted-cell toy comparison (seeds 0, 1; ~1 min idle)")
    ap.add_argument("--toy-steps", type=int, default=80, help="training steps of the toy comparison")
    ap.add_argument("--grid", choices=sorted(GRIDS), default="mini",
                    help="cost on the mini grid (the experiment's) or at paper scale (configs/paper.yaml's grid, widths)")
    ap.add_argument("--infer-only", action="store_true", help="time inference only (no training step)")
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(json.loads(args.worker))))
        return
    steps = [int(s) for s in args.steps.split(",")]
    if args.toy:
        toy_comparison([0, 1], args.toy_steps, steps)
        return
    if args.quality:
        if not (args.data and args.gt and args.out):
            raise SystemExit("error: --quality needs --data, --gt and --out")
        quality_vs_steps(args.quality, args.data, args.gt, args.out, steps, [a for p in args.pred for a in ("--pred", p)],
                         cache=args.cache, eval_config=args.eval_config)
        return
    rows = cost_table(args.reps, args.batch, steps, grid=args.grid, infer_only=args.infer_only)
    print_cost(rows, args.batch)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
