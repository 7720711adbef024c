"""PNG figures of an evaluation: RPCD–RPCA curves, qualitative BEV panels (the paper's Fig. 4),
range-band bar charts and odometry trajectories (BEV).

matplotlib is imported lazily, and figures are drawn on ``matplotlib.figure.Figure`` with the Agg
canvas (no pyplot global state, no display needed). Every function writes atomically and returns
the path it wrote.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np


def _new_figure(width_in: float, height_in: float):
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - matplotlib is a core dependency
        raise ImportError("figures need matplotlib: pip install matplotlib") from exc
    fig = Figure(figsize=(width_in, height_in), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path: str | Path) -> Path:
    from denserradar.io.atomic import atomic_path

    path = Path(path)
    if path.suffix.lower() != ".png":
        raise ValueError(f"figures are PNG files, got {path}")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


def curve_figure(curves: Mapping[str, tuple[Sequence[float], Sequence[float]]], path: str | Path, *,
                 markers: Mapping[str, Mapping[str, tuple[float, float]]] | None = None,
                 title: str = "RPCD–RPCA trade-off (score threshold sweep)") -> Path:
    """RPCD (x) against RPCA (y), one line per method.

    Args:
        curves: ``{method: (rpcd values, rpca values)}`` along the method's threshold sweep, in
            threshold order (the line follows that order; ``nan`` points are dropped).
        path: PNG path.
        markers: ``{method: {label: (rpcd, rpca)}}`` operating points to mark and label
            (e.g. the point budgets ``"5k"``).
    """
    fig = _new_figure(6.4, 4.8)
    ax = fig.add_subplot()
    for (name, (rpcd, rpca)), (color, dash) in zip(curves.items(), line_styles(list(curves))):
        x, y = np.asarray(rpcd, float), np.asarray(rpca, float)
        ok = ~(np.isnan(x) | np.isnan(y))  # points stay in the given (threshold) order
        ax.plot(x[ok], y[ok], dash, color=color, lw=1.8, label=name)
        # operating points that coincide (budgets beyond the candidates: all points kept) share one label
        grouped: dict[tuple[float, float], list[str]] = {}
        for label, (px, py) in (markers or {}).get(name, {}).items():
            if not (math.isnan(px) or math.isnan(py)):
                grouped.setdefault((round(px, 6), round(py, 6)), []).append(label)
        for (px, py), labels in grouped.items():
            ax.plot(px, py, "o", color=color, ms=6, mec="black", mew=0.6)
            ax.annotate("/".join(labels), (px, py), textcoords="offset points", xytext=(4, 4), fontsize=8,
                        color=color)
    ax.set_xlabel("RPCD (density, δd)")
    ax.set_ylabel("RPCA (accuracy, δa)")
    ax.set_xlim(left=0)
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=11)
    if curves:
        ax.legend(fontsize=9)
    return _save(fig, path)


def bev_figure(panels: Mapping[str, np.ndarray], path: str | Path, *, arrow_m: float = 10.0,
               point_size: float = 1.0, x_range_m: tuple[float, float] | None = None,
               y_half_width_m: float | None = None, z_range_m: tuple[float, float] | None = None,
               suptitle: str | None = None) -> Path:
    """Bird's-eye view panels side by side with shared axes and ``arrow_m`` scale arrows.

    Forward (radar x) points up and left (radar y) points left, so the view is the driver's.
    Points are coloured by height z with one colour scale for all panels.

    Args:
        panels: ``{title: (N, 3) x, y, z points (m, radar frame)}``, e.g. dense GT | DenserRadar | CA-CFAR.
        path: PNG path.
        arrow_m: length of the two scale arrows (forward and left) drawn in every panel (m).
        x_range_m, y_half_width_m: view window (default: fitted to the first panel).
        z_range_m: colour range of z (default: 2–98 % of the first panel's heights).
    """
    if not panels:
        raise ValueError("panels must not be empty")
    if not arrow_m > 0:
        raise ValueError(f"arrow_m must be > 0, got {arrow_m}")
    clouds = {}
    for title, xyz in panels.items():
        arr = np.asarray(xyz, dtype=np.float64).reshape(-1, 3) if np.size(xyz) == 0 else np.asarray(xyz, float)
        if arr.ndim != 2 or arr.shape[1] < 3:
            raise ValueError(f"panel {title!r} must be (N, 3) points, got {arr.shape}")
        clouds[title] = arr[:, :3]
    ref = next(iter(clouds.values()))
    if len(ref) == 0:
        ref = np.concatenate(list(clouds.values())) if any(len(c) for c in clouds.values()) else np.zeros((0, 3))
    if x_range_m is None:
        x_hi = float(np.percentile(ref[:, 0], 99.5)) if len(ref) else 50.0
        x_range_m = (min(0.0, float(ref[:, 0].min()) if len(ref) else 0.0), max(x_hi, arrow_m * 2) + 2.0)
    if y_half_width_m is None:
        y_half_width_m = (float(np.percentile(np.abs(ref[:, 1]), 99.5)) if len(ref) else 25.0) + 2.0
        y_half_width_m = max(y_half_width_m, arrow_m * 1.5)
    if z_range_m is None:
        z_range_m = tuple(np.percentile(ref[:, 2], [2, 98])) if len(ref) else (-2.0, 3.0)
        if z_range_m[1] <= z_range_m[0]:
            z_range_m = (z_range_m[0] - 1, z_range_m[0] + 1)

    n = len(clouds)
    height = 5.2
    width_per = max(2.2, height * 2 * y_half_width_m / (x_range_m[1] - x_range_m[0]))
    fig = _new_figure(width_per * n + 0.8, height)
    axes = fig.subplots(1, n, sharex=True, sharey=True, squeeze=False)[0]
    sc = None
    for ax, (title, xyz) in zip(axes, clouds.items()):
        # horizontal axis = −y (left is left), vertical = x (forward is up)
        # sparse clouds get bigger dots so that both a 1k and a 100k cloud read
        size = point_size * float(np.clip(3000.0 / max(len(xyz), 1), 1.0, 6.0))
        sc = ax.scatter(-xyz[:, 1], xyz[:, 0], c=xyz[:, 2], s=size, cmap="viridis",
                        vmin=z_range_m[0], vmax=z_range_m[1], linewidths=0, rasterized=True)
        ax.set_title(f"{title}\n{len(xyz)} points", fontsize=10)
        ax.set_aspect("equal")
        ax.set_facecolor("#f4f4f4")
        ax.set_xlim(-y_half_width_m, y_half_width_m)
        ax.set_ylim(*x_range_m)
        ax.set_xlabel("← left   y (m)   right →", fontsize=8)
        _scale_arrows(ax, arrow_m, origin=(-y_half_width_m + 1.0 + arrow_m * 0.05, x_range_m[0] + 1.5))
        ax.tick_params(labelsize=7)
        ax.xaxis.set_major_formatter(_neg_formatter())
    axes[0].set_ylabel("forward x (m)", fontsize=9)
    if sc is not None:
        fig.colorbar(sc, ax=list(axes), shrink=0.8, label="z (m)", pad=0.01)
    if suptitle:
        fig.suptitle(suptitle + f"   (arrows: {arrow_m:g} m)", fontsize=11)
    return _save(fig, path)


def _neg_formatter():
    from matplotlib.ticker import FuncFormatter

    # the horizontal data coordinate is −y; label ticks with y itself
    return FuncFormatter(lambda v, _: f"{-v:g}" if v else "0")


def _scale_arrows(ax, length_m: float, *, origin: tuple[float, float]) -> None:
    """Two arrows of ``length_m``: forward (up) and left (on screen to the left, so drawn from the right)."""
    h0, v0 = origin
    style = dict(arrowstyle="-|>", color="crimson", lw=1.6, mutation_scale=10)
    ax.annotate("", xy=(h0, v0 + length_m), xytext=(h0, v0), arrowprops=style)
    ax.annotate("", xy=(h0, v0), xytext=(h0 + length_m, v0), arrowprops=style)
    ax.text(h0 + 0.5, v0 + length_m * 0.55, f"{length_m:g} m", color="crimson", fontsize=7)
    ax.text(h0 + length_m * 0.3, v0 + 0.6, f"{length_m:g} m", color="crimson", fontsize=7)


def range_band_figure(bands: Mapping[str, Sequence[Mapping]], path: str | Path, *,
                      title: str = "RPCD / RPCA per range band") -> Path:
    """Grouped bars: RPCD (left) and RPCA (right) per range band, one bar per method.

    Args:
        bands: ``{method: [{"band": label, "rpcd": v, "rpca": v}, ...]}`` (same bands for every method;
            ``nan`` draws no bar).
    """
    if not bands:
        raise ValueError("bands must not be empty")
    labels = [r["band"] for r in next(iter(bands.values()))]
    fig = _new_figure(9.0, 3.8)
    axes = fig.subplots(1, 2, sharey=True)
    width = 0.8 / len(bands)
    x = np.arange(len(labels))
    for ax, key, name in zip(axes, ("rpcd", "rpca"), ("RPCD", "RPCA")):
        for i, ((method, rows), color) in enumerate(zip(bands.items(), _colors(len(bands)))):
            if [r["band"] for r in rows] != labels:
                raise ValueError(f"method {method!r} has different bands {[r['band'] for r in rows]} vs {labels}")
            vals = np.array([r[key] for r in rows], dtype=float)
            pos = x + (i - (len(bands) - 1) / 2) * width
            ax.bar(pos, np.nan_to_num(vals, nan=0.0), width, label=method, color=color)
            for p_, v in zip(pos, vals):
                if np.isnan(v):  # empty band: say so instead of a misleading zero
                    ax.text(p_, 0.02, "n/a", ha="center", fontsize=7, rotation=90, color="gray")
        ax.set_xticks(x, labels, fontsize=8)
        ax.set_title(name, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
        ax.set_ylim(0, 1)
    axes[0].set_ylabel("share")
    axes[1].legend(fontsize=8)
    fig.suptitle(title, fontsize=11)
    return _save(fig, path)


def trajectory_figure(tracks: Mapping[str, np.ndarray], path: str | Path, *, reference: np.ndarray | None = None,
                      title: str | None = None) -> Path:
    """Bird's-eye view of trajectories (x, y of the positions), the reference in black.

    Args:
        tracks: ``{method: (N, 3) positions (m)}`` in the reference's frame (e.g. SE(3)-aligned onto it).
        path: PNG path.
        reference: ``(N, 3)`` reference positions (m), drawn as the truth.
    """
    if not tracks and reference is None:
        raise ValueError("nothing to draw: no tracks and no reference")
    fig = _new_figure(6.4, 5.2)
    ax = fig.add_subplot()
    if reference is not None:
        ref = np.asarray(reference, dtype=np.float64).reshape(-1, 3)
        ax.plot(ref[:, 0], ref[:, 1], "-", color="black", lw=2.6, alpha=0.6, label="reference")
        ax.plot(ref[:1, 0], ref[:1, 1], "o", color="black")
    for (name, xyz), (color, dash) in zip(tracks.items(), line_styles(list(tracks))):
        p = np.asarray(xyz, dtype=np.float64).reshape(-1, 3)
        ax.plot(p[:, 0], p[:, 1], dash, color=color, lw=1.4, label=name)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    return _save(fig, path)


PALETTE = ["#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
           "#17becf"]
DASHES = ["-", "--", ":", "-."]


def _colors(n: int) -> list:
    return [PALETTE[i % len(PALETTE)] for i in range(n)]


def line_styles(names: Sequence[str]) -> list[tuple[str, str]]:
    """``(colour, line style)`` per line name: one colour per method (the name before `` [seed …]``), the
    seeds of a method told apart by the line style; past the palette, methods repeat colours dashed."""
    family = [n.split(" [", 1)[0] for n in names]
    index = {f: i for i, f in enumerate(dict.fromkeys(family))}
    seen: dict[str, int] = {}
    out = []
    for f in family:
        i, k = index[f], seen.get(f, 0)
        seen[f] = k + 1
        out.append((PALETTE[i % len(PALETTE)], DASHES[(k + i // len(PALETTE)) % len(DASHES)]))
    return out
