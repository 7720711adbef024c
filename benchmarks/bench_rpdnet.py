"""RPD-Net step costs on the mini grid, side by side in one process.

Baseline: one generator step on the focal loss only (``--no-gan``). Compared: one adversarial step
(``critic_steps`` critic updates + one generator update) with each adversarial objective, and one
inference forward pass. Ratios are against the baseline measured in the same run.

    python benchmarks/bench_rpdnet.py                       # mini grid 128×16×48, batch 2, 1 thread
    python benchmarks/bench_rpdnet.py --threads 2 --batch 4 --shape 128 16 48 --repeats 5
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--shape", type=int, nargs=3, default=(128, 16, 48), metavar=("R", "E", "A"))
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--base-width", type=int, default=8)
    ap.add_argument("--critic-steps", type=int, default=5)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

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
        with torch.no_grad():
            torch.sigmoid(gen(net_input))
        gen.train()

    fns = {"focal step (--no-gan, baseline)": lambda: focal_step(gen, adam, net_input, target)}
    for kind, critic in critics.items():
        fns[f"GAN step {kind}, {args.critic_steps} critic steps"] = (
            lambda k=kind, c=critic: gan_step(gen, c, rms, c_opts[k], net_input, radar_map, target,
                                              critic_steps=args.critic_steps, adversarial_loss=k))
    fns["predict (eval forward)"] = infer
    rows = list(timed_interleaved(fns, args.repeats).items())

    base = rows[0][1]
    print(f"grid {tuple(args.shape)}  batch {args.batch}  threads {args.threads}  base_width {args.base_width}  "
          f"generator {sum(p.numel() for p in gen.parameters()):,} params  torch {torch.__version__}")
    print(f"{'what':44s} {'median s':>9s} {'x baseline':>10s} {'frames/s':>9s}")
    for name, t in rows:
        print(f"{name:44s} {t:9.3f} {t / base:10.2f} {args.batch / t:9.2f}")


if __name__ == "__main__":
    main()
