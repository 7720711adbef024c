"""RPCD / RPCA, Chamfer, F-score, range bands, coverage levels and occupancy IoU."""

import math

import numpy as np
import pytest

from denserradar.metrics.neighbours import numba_available
from denserradar.metrics.occupancy import CartesianGrid, occupancy_iou
from denserradar.metrics.pointcloud import (
    band_index,
    chamfer_distance,
    coverage_levels,
    f_score,
    match_points,
    max_score_within,
    range_band_scores,
    rpcd_rpca,
)

# the kd-tree engine always; the numba hash grid where numba is installed
ENGINES = ["kdtree"] + (["grid"] if numba_available() else [])


# ---------------------------------------------------------------- naive references (O(N·M))
def naive_rpcd_rpca(pred, gt, dd, da):
    pred, gt = np.asarray(pred, float), np.asarray(gt, float)
    if len(pred) and len(gt):
        d = np.sqrt(((pred[:, None, :] - gt[None, :, :]) ** 2).sum(-1))  # (N, M)
    else:
        d = np.full((len(pred), len(gt)), np.inf)
    rpcd = (d <= dd).any(0).mean() if len(gt) else math.nan
    rpca = (d <= da).any(1).mean() if len(pred) else math.nan
    return float(rpcd), float(rpca)


def naive_chamfer(pred, gt):
    d = np.sqrt(((pred[:, None, :] - gt[None, :, :]) ** 2).sum(-1))
    return d.min(1).mean() + d.min(0).mean()


# ---------------------------------------------------------------- hand-computed cases
def test_identical_sets_score_one():
    pts = np.random.default_rng(0).uniform(-10, 10, (200, 3))
    assert rpcd_rpca(pts, pts) == (1.0, 1.0)


def test_disjoint_far_sets_score_zero():
    a = np.random.default_rng(1).uniform(0, 1, (50, 3))
    assert rpcd_rpca(a, a + 100.0) == (0.0, 0.0)


def test_hand_case():
    gt = np.array([[0, 0, 0], [10, 0, 0], [20, 0, 0], [30, 0, 0]], float)
    # covers GT 0 (0.2 m) ; 0.4 m from GT 1 (not within δd=0.3 but within δa=0.5); one far clutter point
    pred = np.array([[0.2, 0, 0], [10.4, 0, 0], [50, 0, 0]], float)
    rpcd, rpca = rpcd_rpca(pred, gt)
    assert rpcd == pytest.approx(1 / 4)
    assert rpca == pytest.approx(2 / 3)


@pytest.mark.parametrize("engine", ENGINES)
def test_point_at_exactly_delta_is_inclusive(engine):
    gt = np.array([[0.0, 0.0, 0.0]])
    at_dd = np.array([[0.0, 0.3, 0.0]])  # exactly δd (exact in binary? 0.3 distance computed as 0.3)
    assert np.linalg.norm(at_dd[0]) == 0.3
    assert rpcd_rpca(at_dd, gt, engine=engine) == (1.0, 1.0)
    beyond = np.array([[0.0, np.nextafter(0.3, 1.0), 0.0]])
    assert rpcd_rpca(beyond, gt, engine=engine)[0] == 0.0
    at_da = np.array([[0.5, 0.0, 0.0]])
    assert rpcd_rpca(at_da, gt, engine=engine) == (0.0, 1.0)
    assert rpcd_rpca(np.array([[np.nextafter(0.5, 1.0), 0, 0]]), gt, engine=engine) == (0.0, 0.0)


def test_empty_set_convention():
    pts = np.ones((3, 3))
    empty = np.zeros((0, 3))
    rpcd, rpca = rpcd_rpca(empty, pts)  # nothing predicted: density 0, accuracy undefined
    assert rpcd == 0.0 and math.isnan(rpca)
    rpcd, rpca = rpcd_rpca(pts, empty)  # empty GT: density undefined, accuracy 0
    assert math.isnan(rpcd) and rpca == 0.0
    assert all(math.isnan(v) for v in rpcd_rpca(empty, empty))
    assert math.isnan(chamfer_distance(empty, pts)) and math.isnan(f_score(pts, empty))


def test_bad_input_raises():
    with pytest.raises(ValueError, match="shape"):
        rpcd_rpca(np.zeros((3, 2)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="NaN"):
        rpcd_rpca(np.full((1, 3), np.nan), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="delta_density_m"):
        rpcd_rpca(np.zeros((1, 3)), np.zeros((1, 3)), delta_density_m=0)


# ---------------------------------------------------------------- naive reference on random sets
@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("seed", range(5))
def test_matches_naive_reference(seed, engine):
    rng = np.random.default_rng(seed)
    gt = rng.uniform(0, 4, (rng.integers(50, 300), 3))
    pred = rng.uniform(0, 4, (rng.integers(50, 300), 3))
    dd, da = rng.uniform(0.1, 0.6, 2)
    got = rpcd_rpca(pred, gt, delta_density_m=dd, delta_accuracy_m=da, engine=engine)
    assert got == pytest.approx(naive_rpcd_rpca(pred, gt, dd, da), abs=0)
    assert chamfer_distance(pred, gt) == pytest.approx(naive_chamfer(pred, gt), rel=1e-12)


@pytest.mark.parametrize("engine", ENGINES)
def test_dense_balls_match_naive(engine):
    """Balls holding far more GT points than the k neighbours the kd-tree engine fetches at first."""
    rng = np.random.default_rng(9)
    gt = rng.uniform(0, 1, (3000, 3))  # ~340 GT points per 0.3 m ball
    pred = rng.uniform(-0.5, 1.5, (80, 3))
    assert rpcd_rpca(pred, gt, engine=engine) == pytest.approx(naive_rpcd_rpca(pred, gt, 0.3, 0.5), abs=0)


@pytest.mark.parametrize("engine", ENGINES)
def test_max_score_within_matches_naive(engine):
    rng = np.random.default_rng(4)
    gt = rng.uniform(0, 2, (1500, 3))
    pred = rng.uniform(-0.5, 2.5, (300, 3))
    score = rng.normal(size=300)
    got = max_score_within(gt, pred, score, 0.3, engine=engine)
    d = np.sqrt(((gt[:, None, :] - pred[None, :, :]) ** 2).sum(-1))  # (M, N)
    ref = np.where(d <= 0.3, score[None, :], -np.inf).max(1)
    assert np.array_equal(got, ref)
    assert max_score_within(np.zeros((0, 3)), pred, score, 0.3, engine=engine).shape == (0,)


def test_spatially_sorted_queries_same_answer():
    # sorted inputs are shuffled internally; the result must be independent of input order
    rng = np.random.default_rng(3)
    gt = rng.uniform(0, 5, (2000, 3))
    pred = rng.uniform(0, 5, (500, 3))
    a = match_points(pred[np.argsort(pred[:, 0])], gt[np.argsort(gt[:, 0])])
    b = match_points(pred, gt)
    assert a.rpcd == b.rpcd and a.rpca == b.rpca


# ---------------------------------------------------------------- analytic / statistical properties
def test_rpca_of_uniform_clutter_matches_volume_fraction():
    """Random predictions in a box against a GT point at the centre of a small sphere: the share
    within δa equals the sphere's volume share (Poisson statistics)."""
    rng = np.random.default_rng(7)
    pred = rng.uniform(-1, 1, (200_000, 3))
    gt = np.zeros((1, 3))
    _, rpca = rpcd_rpca(pred, gt, delta_accuracy_m=0.5)
    expected = (4 / 3 * np.pi * 0.5 ** 3) / 8.0
    sigma = math.sqrt(expected * (1 - expected) / len(pred))
    assert abs(rpca - expected) < 5 * sigma


def test_rpcd_grows_with_prediction_subsets():
    rng = np.random.default_rng(11)
    gt = rng.uniform(0, 10, (3000, 3))
    pred = rng.uniform(0, 10, (4000, 3))
    values = [rpcd_rpca(pred[:n], gt)[0] for n in (100, 1000, 4000)]
    assert values == sorted(values) and values[0] < values[-1]


def test_f_score_hand_case():
    gt = np.array([[0, 0, 0], [10, 0, 0]], float)
    pred = np.array([[0.1, 0, 0], [50, 0, 0], [60, 0, 0]], float)
    p, r = 1 / 3, 1 / 2
    assert f_score(pred, gt, threshold_m=0.5) == pytest.approx(2 * p * r / (p + r))


# ---------------------------------------------------------------- range bands
def test_range_bands_hand_case():
    gt = np.array([[5, 0, 0], [25, 0, 0], [45, 0, 0], [90, 0, 0]], float)
    pred = np.array([[5.1, 0, 0], [60, 0, 0]], float)
    rows = range_band_scores(pred, gt)
    assert [r["band"] for r in rows] == ["0-20 m", "20-40 m", "40-80 m", "80+ m"]
    assert [r["n_gt"] for r in rows] == [1, 1, 1, 1]
    assert rows[0]["rpcd"] == 1.0 and rows[0]["rpca"] == 1.0
    assert rows[1]["rpcd"] == 0.0 and math.isnan(rows[1]["rpca"])
    assert rows[2]["rpca"] == 0.0 and rows[2]["n_pred"] == 1
    # the per-band counts add up to the whole-cloud counts
    m = match_points(pred, gt)
    assert sum(r["n_gt_covered"] for r in rows) == m.gt_covered.sum()


def test_band_index_edges_half_open():
    pts = np.array([[20.0, 0, 0], [19.999, 0, 0], [1000, 0, 0]])
    assert band_index(pts, [(0, 20), (20, 40)]).tolist() == [1, 0, -1]
    with pytest.raises(ValueError):
        band_index(pts, [(0, 20), (10, 40)])


# ---------------------------------------------------------------- coverage over a threshold sweep
def test_coverage_levels_match_per_threshold_rpcd():
    rng = np.random.default_rng(5)
    gt = rng.uniform(0, 6, (800, 3))
    pred = rng.uniform(0, 6, (900, 3))
    score = rng.uniform(0, 1, 900)
    thresholds = [-np.inf, 0.2, 0.5, 0.9, 0.999]
    levels = coverage_levels(gt, pred, score, thresholds)
    for t, s in enumerate(thresholds):
        expected, _ = naive_rpcd_rpca(pred[score > s], gt, 0.3, 0.5)
        assert np.mean(levels > t) == pytest.approx(expected, abs=0)
    with pytest.raises(ValueError, match="increasing"):
        coverage_levels(gt, pred, score, [0.5, 0.2])


# ---------------------------------------------------------------- occupancy IoU
def test_occupancy_iou_hand_case():
    grid = CartesianGrid()
    assert grid.shape == (128, 128, 14)
    gt = np.array([[1.0, 0.1, 0.1], [2.1, 0.1, 0.1], [100.0, 0, 0]])  # last is outside the grid
    pred = np.array([[1.1, 0.2, 0.15], [5.0, 5.0, 0.0]])  # first shares gt's first voxel
    assert occupancy_iou(pred, gt) == pytest.approx(1 / 3)
    assert occupancy_iou(gt, gt) == 1.0
    assert math.isnan(occupancy_iou(np.zeros((0, 3)), np.array([[100.0, 0, 0]])))


def test_occupancy_matches_dense_reference():
    rng = np.random.default_rng(2)
    grid = CartesianGrid(voxel_size_m=1.0, x_min_m=0, x_max_m=4, y_min_m=-2, y_max_m=2, z_min_m=-1, z_max_m=1)
    a, b = rng.uniform(-1, 5, (60, 3)), rng.uniform(-1, 5, (60, 3))
    oa, ob = grid.occupancy(a), grid.occupancy(b)
    # naive: loop over points and mark cells
    ref = np.zeros(grid.shape, bool)
    for p in a:
        i = np.floor((p - [0, -2, -1]) / 1.0).astype(int)
        if np.all(i >= 0) and np.all(i < grid.shape):
            ref[tuple(i)] = True
    assert np.array_equal(oa, ref)
    assert occupancy_iou(a, b, grid=grid) == pytest.approx((oa & ob).sum() / (oa | ob).sum())
