"""Polar CFAR on the 4D tensor, and the point-budget solver."""

import numpy as np
import pytest

from denserradar.cfar.detectors import ca_alpha, ca_pfa
from denserradar.cfar.polar import PolarCFARParams, cell_doppler, doppler_reduce, polar_cfar_points
from denserradar.cfar.sweep import (
    equivalent_ca_pfa,
    scale_for_ca_pfa,
    solve_score_threshold,
    sweep_budgets,
    sweep_scales,
    top_scores,
)
from denserradar.geometry.grid import RadarGrid

GRID = RadarGrid.uniform(n_range=48, range_step_m=0.5, n_elevation=9, elevation_step_deg=2.0, n_azimuth=21,
                         azimuth_step_deg=2.0, n_doppler=8, doppler_step_mps=0.25)


def noise_tensor(seed=0):
    rng = np.random.default_rng(seed)
    return (rng.exponential(size=GRID.shape) * 1e13).astype(np.float32)


@pytest.mark.parametrize("method", ["ca", "os"])
def test_point_target_detected_at_the_right_xyz(method):
    power = noise_tensor(1)
    cell = (30, 2, 15)  # range, elevation, azimuth indices
    power[5, cell[0], cell[1], cell[2]] = 1e17  # strong return in Doppler bin 5
    pts, cells = polar_cfar_points(power, GRID, method=method, return_cells=True)
    k = int(np.argmax(pts[:, 3]))
    assert tuple(cells[k]) == cell
    expected = GRID.index_to_cartesian(np.array([cell]))[0]
    np.testing.assert_allclose(pts[k, :3], expected, atol=1e-4)
    # physical check of the sign conventions: elevation index 2 is above boresight, azimuth 15 right
    assert pts[k, 2] > 0 and pts[k, 1] < 0
    assert pts[k, 4] == pytest.approx(GRID.doppler_mps[5], abs=1e-3)  # almost all power in bin 5
    assert pts[k, 5] > 1


def test_doppler_estimates():
    power = np.zeros(GRID.shape, dtype=np.float32)
    power[2, 3, 4, 5] = 1.0
    power[6, 3, 4, 5] = 3.0
    cells = np.array([[3, 4, 5], [0, 0, 0]])
    v = GRID.doppler_mps
    w = cell_doppler(power, GRID, cells, how="weighted")
    assert w[0] == pytest.approx((v[2] + 3 * v[6]) / 4) and w[1] == 0.0
    assert cell_doppler(power, GRID, cells, how="argmax")[0] == pytest.approx(v[6])
    np.testing.assert_allclose(doppler_reduce(power)[3, 4, 5], 4.0 / 8)


def test_polar_false_alarm_rate_on_exponential_cells():
    # one Doppler bin: the reduced power is exponential, so CA's Pfa holds away from the borders
    grid = RadarGrid.uniform(n_range=200, range_step_m=0.5, n_elevation=20, elevation_step_deg=1.0,
                             n_azimuth=60, azimuth_step_deg=1.0, n_doppler=1, doppler_step_mps=0.1)
    rng = np.random.default_rng(2)
    power = rng.exponential(size=grid.shape).astype(np.float32)
    params = PolarCFARParams(pfa=0.01, mode="wrap", guard_cells=(2, 1, 1), train_cells=(4, 2, 2))
    pts = polar_cfar_points(power, grid, method="ca", params=params)
    rate = len(pts) / grid.num_cells
    assert abs(rate - 0.01) < 0.1 * 0.01


def test_polar_bad_arguments():
    with pytest.raises(ValueError, match="does not match"):
        polar_cfar_points(np.ones((2, 3, 4, 5)), GRID, method="ca")
    with pytest.raises(ValueError, match="doppler"):
        PolarCFARParams(doppler="mean")
    with pytest.raises(ValueError, match="method"):
        polar_cfar_points(noise_tensor(), GRID, method="xx")


# ------------------------------------------------------------------ budgets
def test_solver_hits_the_budget_exactly_without_ties():
    rng = np.random.default_rng(3)
    scores = [rng.random(1000) * 3 for _ in range(5)]
    s = solve_score_threshold(scores, 100)
    assert s.mean_points == 100
    assert np.mean([np.count_nonzero(x > s.score_threshold) for x in scores]) == 100
    big = solve_score_threshold(scores, 10_000)
    assert big.score_threshold == -np.inf and big.mean_points == 1000
    rows = sweep_budgets(scores, [50, 200], ca_design_pfa=0.001, n_train=100)
    assert [r.mean_points for r in rows] == [50, 200]
    assert rows[0].pfa < rows[1].pfa
    curve = sweep_scales(scores, [0.5, 1.0, 2.0])
    assert curve[0][1] > curve[1][1] > curve[2][1]


def test_scale_pfa_equivalence():
    n, pfa = 4000, 0.0005
    # scaling the threshold by s == designing alpha' = s * alpha
    s = 1.3
    assert equivalent_ca_pfa(s, pfa=pfa, n_train=n) == pytest.approx(ca_pfa(s * ca_alpha(pfa, n), n))
    assert scale_for_ca_pfa(pfa, pfa=pfa, n_train=n) == pytest.approx(1.0)
    assert equivalent_ca_pfa(scale_for_ca_pfa(1e-5, pfa=pfa, n_train=n), pfa=pfa, n_train=n) == pytest.approx(1e-5)
    with pytest.raises(ValueError):
        equivalent_ca_pfa(-1.0, pfa=pfa, n_train=n)


def test_top_scores_keep_what_the_solver_needs():
    rng = np.random.default_rng(4)
    frames = [rng.random(5000) for _ in range(4)]
    budget = 300
    full = solve_score_threshold(frames, budget).score_threshold
    kept = solve_score_threshold([top_scores(f, budget * 4) for f in frames], budget).score_threshold
    assert np.float32(full) == pytest.approx(kept)
