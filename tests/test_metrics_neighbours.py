"""The RPCD/RPCA neighbour kernel: hash-grid (dense and sparse layouts) and kd-tree engines against
a naive reference."""

import numpy as np
import pytest

from denserradar.metrics.neighbours import GTIndex, match_scores, numba_available, query_order, resolve_engine

ENGINES = ["kdtree"] + (["grid"] if numba_available() else [])


def naive(gt, pred, score, dd, da):
    d = np.sqrt(((gt[:, None, :] - pred[None, :, :]) ** 2).sum(-1))  # (M, N)
    best = np.where(d <= dd, score[None, :], -np.inf).max(1) if len(pred) else np.full(len(gt), -np.inf)
    accurate = (d <= da).any(0) if len(gt) else np.zeros(len(pred), bool)
    return best, accurate


def clusters(rng, centres, n_per, spread):
    return np.concatenate([c + rng.uniform(-spread, spread, (n_per, 3)) for c in centres])


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("layout", ["dense", "sparse"])
def test_engines_match_naive(engine, layout):
    rng = np.random.default_rng(0)
    if layout == "dense":
        centres = [np.zeros(3)]
    else:  # clusters 1-2 km apart: the bounding box has far more cells than 8·M
        centres = [np.zeros(3), np.array([1500.0, -800.0, 30.0]), np.array([-600.0, 2000.0, -50.0])]
    gt = clusters(rng, centres, 400, 1.5)
    pred = clusters(rng, centres, 150, 2.5)
    score = rng.normal(size=len(pred))
    index = GTIndex(gt)
    best, acc = match_scores(index, pred, score, delta_density_m=0.3, delta_accuracy_m=0.5, engine=engine)
    ref_best, ref_acc = naive(gt, pred, score, 0.3, 0.5)
    assert np.array_equal(best, ref_best) and np.array_equal(acc, ref_acc)
    assert ref_acc.any() and np.isfinite(ref_best).any() and not ref_acc.all()  # the case is not trivial
    if engine == "grid":
        assert index.grid(0.5)[-1] is (layout == "dense")


@pytest.mark.parametrize("engine", ENGINES)
def test_single_gt_point_and_far_predictions(engine):
    gt = np.array([[1.0, 2.0, 3.0]])
    pred = np.array([[1.0, 2.0, 3.3], [1e6, 0, 0], [-1e6, -1e6, 5.0], [1.0, 2.5, 3.0]])
    best, acc = match_scores(GTIndex(gt), pred, np.array([1.0, 2.0, 3.0, 4.0]), delta_density_m=0.3,
                             delta_accuracy_m=0.5, engine=engine)
    assert best.tolist() == [1.0] and acc.tolist() == [True, False, False, True]


@pytest.mark.parametrize("engine", ENGINES)
def test_empty_sets(engine):
    best, acc = match_scores(GTIndex(np.zeros((0, 3))), np.ones((4, 3)), np.ones(4), delta_density_m=0.3,
                             delta_accuracy_m=0.5, engine=engine)
    assert best.shape == (0,) and not acc.any()
    best, acc = match_scores(GTIndex(np.ones((4, 3))), np.zeros((0, 3)), np.zeros(0), delta_density_m=0.3,
                             delta_accuracy_m=0.5, engine=engine)
    assert np.all(best == -np.inf) and acc.shape == (0,)


def test_query_order_is_a_permutation():
    xyz = np.random.default_rng(1).uniform(0, 100, (10_000, 3))
    order = query_order(xyz)
    assert np.array_equal(np.sort(order), np.arange(len(xyz)))
    assert np.array_equal(query_order(xyz[:10]), np.arange(10))


def test_resolve_engine():
    assert resolve_engine("kdtree") == "kdtree"
    assert resolve_engine("auto") in ("grid", "kdtree")
    with pytest.raises(ValueError):
        resolve_engine("gpu")
