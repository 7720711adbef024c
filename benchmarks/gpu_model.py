"""Paper-scale DenserRadar on one CUDA GPU: training step time + peak memory at batch 1, inference frames/s.

    python benchmarks/gpu_model.py            # ~2-4 min unattended; prints a table, writes $OUT/gpu_model.json
    python benchmarks/gpu_model.py --no-compile
    python benchmarks/gpu_model.py --dry-run  # the same code paths on the CPU with a tiny model (a check)

Model: widths 64-128-256-512, (5,3,3) kernels, attention gates, GroupNorm, deep supervision, on K-Radar's
64 x 256 x 20 x 107 input (the official code's 20 of 37 elevation rows) -> 512 x 40 x 214 output.
Goals of issue #7: inference >= 10 frames/s (sensor rate), training at batch 1 within 40 GB.
Everything bf16 autocast + channels_last_3d; eager first, then torch.compile (kept only if faster).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

SHAPE = (64, 256, 20, 107)
WIDTHS = (64, 128, 256, 512)


class _FakeCuda:
    """Stand-in for torch.cuda in --dry-run (no device)."""

    def synchronize(self):
        pass

    def reset_peak_memory_stats(self):
        pass

    def max_memory_allocated(self):
        return 0

    def empty_cache(self):
        pass


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-compile", action="store_true")
    ap.add_argument("--elevation", type=int, default=20, help="elevation rows (37 = the full K-Radar tensor)")
    ap.add_argument("--dry-run", action="store_true", help="tiny model on the CPU, to check the script")
    args = ap.parse_args()
    import torch

    dry = args.dry_run
    if not dry and not torch.cuda.is_available():
        print("no CUDA device: nothing to measure")
        return
    from denserradar.models.denserradar import DenserRadarNet
    from denserradar.models.losses import hybrid_loss

    torch.backends.cudnn.benchmark = True
    torch.backends.cuda.matmul.allow_tf32 = True
    torch.backends.cudnn.allow_tf32 = True
    dev = torch.device("cpu" if dry else "cuda")
    widths = (2, 2, 4, 4) if dry else WIDTHS
    shape = (4, 16, 4, 8) if dry else (SHAPE[0], SHAPE[1], args.elevation, SHAPE[3])
    cuda = torch.cuda if not dry else _FakeCuda()
    results: dict = {"device": "cpu (dry run)" if dry else torch.cuda.get_device_name(0), "torch": torch.__version__,
                     "input": shape, "widths": widths}
    print(f"device {results['device']}, torch {torch.__version__}, input (D, R, E, A) = {shape}")

    def sync_time(fn, reps: int, warm: int) -> float:
        for _ in range(warm):
            fn()
        cuda.synchronize()
        t0 = time.perf_counter()
        for _ in range(reps):
            fn()
        cuda.synchronize()
        return (time.perf_counter() - t0) / reps

    def build(checkpointing=False):
        torch.manual_seed(0)
        m = DenserRadarNet(shape[0], widths=widths, grad_checkpointing=checkpointing).to(dev)
        return m.to(memory_format=torch.channels_last_3d)

    def batch(b):
        x = torch.randn(b, *shape, device=dev).contiguous(memory_format=torch.channels_last_3d)
        t = (torch.rand(b, *(2 * n for n in shape[1:]), device=dev) < 0.01).float()
        return x, t

    # ---- training at batch 1 (with and without gradient checkpointing)
    for ckpt in (False, True):
        model = build(ckpt)
        results["params"] = sum(p.numel() for p in model.parameters())
        opt = torch.optim.AdamW(model.parameters(), lr=1e-4, fused=not dry)
        x, t = batch(1)

        def step(model=model, opt=opt, x=x, t=t):
            with torch.autocast(dev.type, dtype=torch.bfloat16):
                logits = model(x)
            loss, _ = hybrid_loss(logits, t)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

        cuda.reset_peak_memory_stats()
        try:
            dt = sync_time(step, reps=5, warm=2)
            peak = cuda.max_memory_allocated() / 2 ** 30
            key = "train_ckpt" if ckpt else "train"
            results[key] = {"s_per_step": dt, "peak_gib": peak}
            print(f"train batch 1{' + grad checkpointing' if ckpt else ''}: {dt * 1e3:.1f} ms/step, "
                  f"peak {peak:.2f} GiB (goal <= 40 GB)")
        except torch.cuda.OutOfMemoryError:
            print(f"train batch 1{' + ckpt' if ckpt else ''}: out of memory")
        del model, opt
        cuda.empty_cache()

    # ---- inference (eager, then compiled)
    model = build().eval()
    for b in (1, 4):
        x, _ = batch(b)

        def fwd(x=x):
            with torch.no_grad(), torch.autocast(dev.type, dtype=torch.bfloat16):
                torch.sigmoid(model(x)[0].float())

        cuda.reset_peak_memory_stats()
        dt = sync_time(fwd, reps=10, warm=3)
        results[f"infer_b{b}"] = {"frames_per_s": b / dt, "peak_gib": cuda.max_memory_allocated() / 2 ** 30}
        print(f"inference eager batch {b}: {b / dt:.1f} frames/s (goal >= 10), "
              f"peak {results[f'infer_b{b}']['peak_gib']:.2f} GiB")
    if not args.no_compile:
        try:
            t0 = time.perf_counter()
            compiled = torch.compile(model)
            x, _ = batch(1)

            def cfwd():
                with torch.no_grad(), torch.autocast(dev.type, dtype=torch.bfloat16):
                    torch.sigmoid(compiled(x)[0].float())

            cfwd()
            cuda.synchronize()
            compile_s = time.perf_counter() - t0
            dt = sync_time(cfwd, reps=10, warm=2)
            eager = results["infer_b1"]["frames_per_s"]
            results["infer_b1_compiled"] = {"frames_per_s": 1 / dt, "compile_s": compile_s}
            print(f"inference compiled batch 1: {1 / dt:.1f} frames/s ({(1 / dt) / eager:.2f}x eager), "
                  f"compile {compile_s:.0f} s")
        except Exception as exc:  # compile support varies by install
            print(f"torch.compile failed: {type(exc).__name__}: {exc}")
    out = os.environ.get("OUT")
    if out:
        Path(out).mkdir(parents=True, exist_ok=True)
        (Path(out) / "gpu_model.json").write_text(json.dumps(results, indent=2, default=str))
    print(json.dumps(results, default=str))


if __name__ == "__main__":
    main()
