"""RPD-Net on CPU, side by side in one process: step costs, and what the GAN does to learning.

Speed (default): baseline = one generator step on the focal loss only (``--no-gan``); compared: one
adversarial step (``critic_steps`` critic updates + one generator update) with each adversarial
objective, and one inference forward pass. Ratios are against the baseline measured in the same run.

Quality (``--quality``): the same generator trained for ``--steps`` steps through :class:`RPDNetTask`
without the GAN (baseline) and with several GAN settings, on the synthetic frames of the training tests
(exponential noise + planted 30 dB objects, 32×8×16 native grid, single-cell GT); scored on held-out
frames by precision@K (K = number of GT cells) and hits/false alarms at probability 0.5.

    python benchmarks/bench_rpdnet.py                       # mini grid 128×16×48, batch 2, 1 thread
    python benchmarks/bench_rpdnet.py --threads 2 --batch 4 --shape 128 16 48 --repeats 5
    python benchmarks/bench_rpdnet.py --bf16                # forward passes under bf16 autocast
    python benchmarks/bench_rpdnet.py --quality --steps 80
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from denserradar.models.rpdnet import (
    RPDNetCritic,
    RPDNetGenerator,
    clip_weights_,
    focal_step,
    gan_step,
    prepare_input,
)


def scene(shape, batch, seed=0):
    g = torch.Generator().manual_seed(seed)
    target = (torch.rand((batch, *shape), generator=g) < 0.01).float()
    log_power = torch.randn((batch, *shape), generator=g) + 6.0 * target
    return log_power, target


def timed_interleaved(fns: dict, repeats: int) -> dict[str, float]:
    """Median seconds of each function; rounds interleave the functions so load drift hits all alike."""
    for fn in fns.values():
        fn()  # warm-up
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(t) for name, t in times.items()}


def quality(steps: int) -> None:
    import sys
    from pathlib import Path
    from types import SimpleNamespace

    import numpy as np

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from conftest import gt_arrays, make_frame, tiny_grid

    from denserradar.models.registry import build_task
    from denserradar.train.config import TrainConfig

    grid = tiny_grid(n_range=32, n_elevation=8, n_azimuth=16, n_doppler=4)
    rng = np.random.default_rng(0)

    def frame():
        power, cells, _ = make_frame(grid, rng, objects=6)
        occ, _ = gt_arrays(grid, cells, 1)
        target = np.zeros(grid.spatial_shape, np.float32)
        target[occ[:, 0], occ[:, 1], occ[:, 2]] = 1
        return 10 * np.log10(power.max(0)), target

    def batch(frames):
        return {"log_power_max": torch.tensor(np.stack([f[0] for f in frames])),
                "target": torch.tensor(np.stack([f[1] for f in frames])), "mask": None}

    train, val = [frame() for _ in range(32)], [frame() for _ in range(16)]
    vb = batch(val)
    gt = vb["target"].bool()
    k = int(gt.sum())
    settings = {"no GAN (baseline)": {"use_gan": False},
                "GAN paired_abs w=0.1 (default)": {"use_gan": True},
                "GAN wgan w=0.1": {"use_gan": True, "adversarial_loss": "wgan"},
                "GAN paired_abs w=1 (RPD-Net's weight)": {"use_gan": True, "adversarial_weight": 1.0},
                "GAN wgan w=1": {"use_gan": True, "adversarial_loss": "wgan", "adversarial_weight": 1.0}}
    print(f"grid {grid.spatial_shape}, {len(train)} train / {len(val)} val frames, {k} GT cells in val, "
          f"{steps} steps of batch 4")
    print(f"{'setting':40s} {'prec@K':>7s} {'hits@0.5':>9s} {'false@0.5':>9s} {'val focal':>9s} {'s':>5s}")
    for name, cfg in settings.items():
        torch.manual_seed(0)
        task = build_task("rpdnet", SimpleNamespace(rpdnet=cfg), TrainConfig(), doppler_bins=4)
        task.configure()
        task.setup()
        t0 = time.perf_counter()
        for step in range(steps):
            idx = np.random.default_rng(step).choice(len(train), 4, replace=False)
            task.train_mode()
            task.training_step(batch([train[i] for i in idx]), step)
        task.eval_mode()
        prob = task.predict(vb)
        precision = gt.flatten()[prob.flatten().topk(k).indices].float().mean().item()
        hits, false = int(((prob > 0.5) & gt).sum()), int(((prob > 0.5) & ~gt).sum())
        focal = task.validation_step(vb)["focal"]
        print(f"{name:40s} {precision:7.3f} {hits:5d}/{k:<3d} {false:9d} {focal:9.5f} {time.perf_counter() - t0:5.0f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--shape", type=int, nargs=3, default=(128, 16, 48), metavar=("R", "E", "A"))
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--base-width", type=int, default=8)
    ap.add_argument("--critic-steps", type=int, default=5)
    ap.add_argument("--bf16", action="store_true", help="forward passes under bf16 autocast (as train.amp=auto "
                    "does on CPUs with native bf16)")
    ap.add_argument("--quality", action="store_true", help="train GAN on/off on synthetic frames and score them")
    ap.add_argument("--steps", type=int, default=80, help="training steps of --quality")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    if args.quality:
        quality(args.steps)
        return

    log_power, target = scene(tuple(args.shape), args.batch)
    net_input, radar_map = prepare_input(log_power)
    gen = RPDNetGenerator(base_width=args.base_width, levels=3)
    critics = {kind: RPDNetCritic(widths=(8, 16, 32), score_head=kind == "wgan") for kind in ("paired_abs", "wgan")}
    for c in critics.values():
        clip_weights_(c)
    adam = torch.optim.Adam(gen.parameters(), lr=5e-4, betas=(0.9, 0.99))
    rms = torch.optim.RMSprop(gen.parameters(), lr=5e-4)
    c_opts = {k: torch.optim.RMSprop(c.parameters(), lr=5e-4) for k, c in critics.items()}

    def infer():
        gen.eval()
        with torch.no_grad(), autocast():
            torch.sigmoid(gen(net_input))
        gen.train()

    def autocast():
        return torch.autocast("cpu", dtype=torch.bfloat16, enabled=args.bf16)

    fns = {"focal step (--no-gan, baseline)": lambda: focal_step(gen, adam, net_input, target, autocast=autocast)}
    for kind, critic in critics.items():
        fns[f"GAN step {kind}, {args.critic_steps} critic steps"] = (
            lambda k=kind, c=critic: gan_step(gen, c, rms, c_opts[k], net_input, radar_map, target,
                                              critic_steps=args.critic_steps, adversarial_loss=k,
                                              autocast=autocast))
    fns["predict (eval forward)"] = infer
    rows = list(timed_interleaved(fns, args.repeats).items())

    base = rows[0][1]
    print(f"grid {tuple(args.shape)}  batch {args.batch}  threads {args.threads}  base_width {args.base_width}  "
          f"generator {sum(p.numel() for p in gen.parameters()):,} params  bf16 {args.bf16}  torch {torch.__version__}")
    print(f"{'what':44s} {'median s':>9s} {'x baseline':>10s} {'frames/s':>9s}")
    for name, t in rows:
        print(f"{name:44s} {t:9.3f} {t / base:10.2f} {args.batch / t:9.2f}")


if __name__ == "__main__":
    main()
