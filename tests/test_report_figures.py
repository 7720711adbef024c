"""Figures are written as readable PNGs (size, content) and validate their input."""

import numpy as np
import pytest

from denserradar.report.figures import bev_figure, curve_figure, range_band_figure

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _is_png(path):
    return path.is_file() and path.read_bytes()[:8] == PNG_MAGIC and path.stat().st_size > 5000


def test_bev_figure(tmp_path):
    rng = np.random.default_rng(0)
    gt = rng.uniform([0, -20, -1], [50, 20, 2], (5000, 3))
    panels = {"Dense GT": gt, "DenserRadar": gt[:800], "CA-CFAR": rng.uniform([0, -20, -1], [50, 20, 2], (300, 3)),
              "empty": np.zeros((0, 3))}
    path = bev_figure(panels, tmp_path / "bev.png", suptitle="seq/00001")
    assert _is_png(path)
    with pytest.raises(ValueError):
        bev_figure({}, tmp_path / "x.png")
    with pytest.raises(ValueError):
        bev_figure({"a": gt}, tmp_path / "x.png", arrow_m=0)
    with pytest.raises(ValueError, match="PNG"):
        bev_figure({"a": gt}, tmp_path / "x.jpg")


def test_curve_and_band_figures(tmp_path):
    curves = {"A": ([0.1, 0.2, 0.4, np.nan], [0.5, 0.4, 0.2, 0.1]), "B": ([0.05, 0.1], [0.3, 0.2])}
    path = curve_figure(curves, tmp_path / "curve.png", markers={"A": {"5k": (0.2, 0.4)}})
    assert _is_png(path)
    bands = {m: [{"band": "0-20 m", "rpcd": 0.3, "rpca": 0.5}, {"band": "80+ m", "rpcd": np.nan, "rpca": np.nan}]
             for m in ("A", "B")}
    assert _is_png(range_band_figure(bands, tmp_path / "bands.png"))
    bad = {"A": bands["A"], "B": bands["B"][:1]}
    with pytest.raises(ValueError, match="different bands"):
        range_band_figure(bad, tmp_path / "bad.png")
    assert not (tmp_path / "bad.png").exists()


def test_line_styles_one_colour_per_method_and_distinct_lines():
    from denserradar.report.figures import PALETTE, line_styles

    names = ["DenserRadar [seed 0]", "DenserRadar [seed 1]", "RPD-Net", "DenserRadar (coverage) [seed 0]",
             "CA-CFAR", "OS-CFAR", "CA-CFAR (polar)", "OS-CFAR (polar)"]
    st = line_styles(names)
    assert st[0][0] == st[1][0] and st[0][1] != st[1][1]  # seeds: same colour, other dash
    colours = [c for c, _ in st]
    assert len(set(colours)) == 7  # 7 methods, 7 colours (the palette has 10)
    many = line_styles([f"m{i}" for i in range(len(PALETTE) + 2)])
    assert len(set(many)) == len(many)  # past the palette: the colour repeats, dashed
