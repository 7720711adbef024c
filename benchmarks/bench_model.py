"""DenserRadar model and data-pipeline costs on CPU.

    python benchmarks/bench_model.py                 # mini: train step, inference, cache read (~2 min)
    python benchmarks/bench_model.py --paper         # + paper scale at full K-Radar size (batch 1, once)
    python benchmarks/bench_model.py --only cache    # one part: mini | infer | cache | paper

Each measurement runs in a fresh subprocess (so peak RSS is its own); the fp32 baseline runs side by
side with bf16 autocast + channels_last_3d and the ratio is printed. Threads: torch.set_num_threads(2).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time

MINI = (16, 128, 16, 48)  # D, R, E, A of RadarGrid.mini()
KRADAR = (64, 256, 20, 107)  # K-Radar with 20 of 37 elevation rows (the official crop)


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def count_macs(model, x) -> int:
    """Multiply-accumulates of the conv / transposed-conv layers of one forward pass."""
    import torch

    total = 0

    def hook(mod, inp, out):
        nonlocal total
        k = 1
        for s in mod.kernel_size:
            k *= s
        if isinstance(mod, torch.nn.ConvTranspose3d):
            total += inp[0].numel() * mod.out_channels * k // mod.groups
        else:
            total += out.numel() * (mod.in_channels // mod.groups) * k

    hs = [m.register_forward_hook(hook) for m in model.modules()
          if isinstance(m, (torch.nn.Conv3d, torch.nn.ConvTranspose3d))]
    with torch.no_grad():
        model(x)
    for h in hs:
        h.remove()
    return total


def _model(shape, widths, attention="gate", norm="group", checkpointing=False):
    import torch

    from denserradar.models.denserradar import DenserRadarNet

    torch.manual_seed(0)
    return DenserRadarNet(shape[0], widths=tuple(widths), attention=attention, norm=norm,
                          grad_checkpointing=checkpointing)


def worker(spec: dict) -> dict:
    """One measurement (runs in its own process)."""
    import torch

    torch.set_num_threads(spec.get("threads", 2))
    kind, shape, batch = spec["kind"], tuple(spec["shape"]), spec.get("batch", 1)
    fast = spec.get("fast", False)
    if kind == "cache":
        return cache_read(spec)
    from denserradar.models.losses import hybrid_loss

    model = _model(shape, spec["widths"], spec.get("attention", "gate"), spec.get("norm", "group"),
                   spec.get("checkpointing", False))
    x = torch.randn(batch, *shape)
    if fast:
        model = model.to(memory_format=torch.channels_last_3d)
        x = x.contiguous(memory_format=torch.channels_last_3d)
    ctx = (lambda: torch.autocast("cpu", dtype=torch.bfloat16)) if fast else (lambda: torch.autocast("cpu", enabled=False))
    out = {"params": sum(p.numel() for p in model.parameters())}
    if spec.get("macs"):
        out["gmacs"] = count_macs(model, x[:1]) / 1e9
    reps = spec.get("reps", 3)
    if kind == "infer":
        model.eval()
        with torch.no_grad():
            with ctx():
                model(x)  # warm-up
            t0 = time.perf_counter()
            for _ in range(reps):
                with ctx():
                    torch.sigmoid(model(x)[0].float())
        dt = (time.perf_counter() - t0) / reps
        out.update(s_per_batch=dt, frames_per_s=batch / dt)
    elif kind == "train":
        target = (torch.rand(batch, *(2 * n for n in shape[1:])) < 0.01).float()
        opt = torch.optim.AdamW(model.parameters(), lr=1e-3)
        times = []
        for i in range(reps + 1):
            t0 = time.perf_counter()
            with ctx():
                logits = model(x)
            loss, _ = hybrid_loss(logits, target)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            times.append(time.perf_counter() - t0)
        dt = min(times[1:])  # first step is warm-up
        out.update(s_per_step=dt, s_per_frame=dt / batch)
    elif kind == "paper":
        model.eval()
        with torch.no_grad(), ctx():
            t0 = time.perf_counter()
            model(x)
            out["fwd_s"] = time.perf_counter() - t0
        out["fwd_peak_rss_mb"] = peak_rss_mb()
        model.train()
        target = (torch.rand(batch, *(2 * n for n in shape[1:])) < 0.01).float()
        t0 = time.perf_counter()
        with ctx():
            logits = model(x)
        hybrid_loss(logits, target)[0].backward()
        out["fwd_bwd_s"] = time.perf_counter() - t0
    out["peak_rss_mb"] = peak_rss_mb()
    return out


def cache_read(spec: dict) -> dict:
    import numpy as np

    from denserradar.geometry.grid import RadarGrid
    from denserradar.io.types import FrameKey
    from denserradar.train.cache import RadarCache

    d, r, e, a = spec["shape"]
    grid = RadarGrid.uniform(n_range=r, range_step_m=0.46, n_elevation=e, elevation_step_deg=1, n_azimuth=a,
                             azimuth_step_deg=1, n_doppler=d, doppler_step_mps=0.06)
    n = spec.get("frames", 8)
    with tempfile.TemporaryDirectory() as tmp:
        cache = RadarCache.create(tmp, source="bench", full_grid=grid)
        rng = np.random.default_rng(0)
        arr = (rng.standard_normal(grid.shape, dtype=np.float32) * 5 + 120).astype(np.float16)
        keys = [FrameKey("1", i) for i in range(n)]
        for k in keys:
            cache.write(k, arr)
        from denserradar.train.data import RadarGTDataset

        ds = RadarGTDataset(cache, keys, {"mean_db": [120.0] * d, "std_db": [5.0] * d})
        t0 = time.perf_counter()
        for k in keys:
            cache.read(k)
        raw = n / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        for i in range(n):
            ds[i]  # read + float32 + normalise + Doppler max, as training does
        item = n / (time.perf_counter() - t0)
    return {"read_frames_per_s": raw, "item_frames_per_s": item, "mb_per_frame": arr.nbytes / 2 ** 20}


def run(spec: dict) -> dict:
    proc = subprocess.run([sys.executable, __file__, "--worker", json.dumps(spec)], capture_output=True, text=True)
    if proc.returncode != 0:
        return {"error": proc.stderr.strip().splitlines()[-1] if proc.stderr else "failed"}
    return json.loads(proc.stdout.strip().splitlines()[-1])


def fmt(d: dict) -> str:
    return ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in d.items())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--worker")
    ap.add_argument("--paper", action="store_true")
    ap.add_argument("--only", choices=["mini", "infer", "cache", "paper"])
    ap.add_argument("--batch", type=int, default=2)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(json.loads(args.worker))))
        return
    parts = [args.only] if args.only else ["mini", "infer", "cache"] + (["paper"] if args.paper else [])
    if "mini" in parts:
        print(f"== mini train step (fwd+bwd+AdamW), input {MINI}, batch {args.batch}, hybrid loss")
        for widths in ([16, 32, 64, 128], [8, 16, 32, 64]):
            for norm in ("group", "none"):
                base = run({"kind": "train", "shape": MINI, "batch": args.batch, "widths": widths, "norm": norm})
                fast = run({"kind": "train", "shape": MINI, "batch": args.batch, "widths": widths, "norm": norm,
                            "fast": True})
                ratio = base.get("s_per_step", float("nan")) / fast.get("s_per_step", float("nan"))
                print(f"widths {widths} norm {norm}\n  fp32:          {fmt(base)}\n  bf16+CL:       {fmt(fast)}"
                      f"\n  speed-up:      {ratio:.2f}x")
    if "infer" in parts:
        print(f"== mini inference, batch 4, input {MINI}")
        for widths in ([16, 32, 64, 128], [8, 16, 32, 64]):
            base = run({"kind": "infer", "shape": MINI, "batch": 4, "widths": widths})
            fast = run({"kind": "infer", "shape": MINI, "batch": 4, "widths": widths, "fast": True})
            print(f"widths {widths}\n  fp32:    {fmt(base)}\n  bf16+CL: {fmt(fast)}\n  speed-up: "
                  f"{base.get('s_per_batch', float('nan')) / fast.get('s_per_batch', float('nan')):.2f}x")
    if "cache" in parts:
        print("== radar cache read (float16 .npy -> float32), warm page cache")
        for shape, n in ((MINI, 32), (KRADAR, 6)):
            print(f"  {shape}: {fmt(run({'kind': 'cache', 'shape': shape, 'frames': n}))}")
    if "paper" in parts:
        print(f"== paper scale, widths 64-128-256-512, input {KRADAR}, batch 1, once, bf16+CL")
        print("  " + fmt(run({"kind": "paper", "shape": KRADAR, "widths": [64, 128, 256, 512], "fast": True,
                              "macs": True})))


if __name__ == "__main__":
    main()
