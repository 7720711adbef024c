"""CFAR detectors: hand-computed cases, naive references for every boundary mode, Pfa statistics."""

import numpy as np
import pytest

from denserradar.cfar.detectors import (
    BOUNDARY_MODES,
    ca_alpha,
    ca_cfar,
    ca_pfa,
    cfar_score,
    go_cfar,
    num_training_cells,
    numba_available,
    os_cfar,
    os_pfa,
    quantile_positions,
    so_cfar,
    window_mask,
)

ENGINES = ["numpy"] + (["numba"] if numba_available() else [])


# ------------------------------------------------------------------ naive references (kept here)
def ext_index(i: int, n: int, mode: str):
    """Index of the extended array (scipy.ndimage's definitions); None = outside (constant)."""
    if 0 <= i < n:
        return i
    if mode == "nearest":
        return min(max(i, 0), n - 1)
    if mode == "wrap":
        return i % n
    if mode == "reflect":  # d c b a | a b c d | d c b a
        i %= 2 * n
        return i if i < n else 2 * n - 1 - i
    if mode == "mirror":  # d c b | a b c d | c b a
        if n == 1:
            return 0
        i %= 2 * n - 2
        return i if i < n else 2 * n - 2 - i
    if mode == "constant":
        return None
    raise AssertionError(mode)


def naive_training_values(x, centre, guard, train, mode, cval=0.0):
    vals = []
    outer = [g + t for g, t in zip(guard, train)]
    for off in np.ndindex(*[2 * o + 1 for o in outer]):
        d = [o - oo for o, oo in zip(off, outer)]
        if all(abs(di) <= g for di, g in zip(d, guard)):
            continue
        idx = [ext_index(c + di, n, mode) for c, di, n in zip(centre, d, x.shape)]
        vals.append(cval if any(i is None for i in idx) else x[tuple(idx)])
    return np.array(vals)


def naive_cfar(x, guard, train, mode, stat, cval=0.0):
    outer = [g + t for g, t in zip(guard, train)]
    out = np.full(x.shape, np.inf)
    for c in np.ndindex(*x.shape):
        if mode == "skip":
            if any(ci < o or ci >= n - o for ci, o, n in zip(c, outer, x.shape)):
                continue
            vals = naive_training_values(x, c, guard, train, "nearest")
        else:
            vals = naive_training_values(x, c, guard, train, mode, cval)
        out[c] = stat(vals)
    return out


# ------------------------------------------------------------------ hand-computed
def test_ca_hand_computed_1d():
    x = np.array([1.0, 2.0, 3.0, 4.0, 100.0, 4.0, 3.0, 2.0, 1.0])
    # guard 1, train 2: training cells of index 4 are 2, 3 | 7, 8 -> 3 + 4 + 2 + 1 = 10, mean 2.5
    thr = ca_cfar(x, guard_cells=1, train_cells=2, alpha=2.0, mode="constant")
    assert thr[4] == pytest.approx(2.0 * 2.5)
    # index 0 with zeros outside: cells -3, -2 (0) and 2, 3 -> (3 + 4) / 4
    assert thr[0] == pytest.approx(2.0 * 7.0 / 4.0)
    assert (x > thr)[4] and not (x > thr)[3]


def test_ca_hand_computed_2d():
    x = np.arange(25, dtype=float).reshape(5, 5)
    # guard 0 on rows, 1 on columns; train 1 / 1: window 3 x 5 minus 1 x 3 at the centre (2, 2)
    thr = ca_cfar(x, guard_cells=(0, 1), train_cells=(1, 1), alpha=1.0, mode="reflect")
    window = x[1:4, 0:5].sum() - x[2, 1:4].sum()
    assert thr[2, 2] == pytest.approx(window / 12)
    assert num_training_cells((0, 1), (1, 1)) == 12


def test_ca_hand_computed_3d():
    x = np.zeros((3, 3, 3))
    x[0, 1, 1] = 6.0  # a training cell of the centre (guard 0 in z, 1 in y/x ... guard block is 1x3x3)
    x[1, 0, 0] = 100.0  # inside the guard block of the centre
    thr = ca_cfar(x, guard_cells=(0, 1, 1), train_cells=(1, 0, 0), alpha=1.0, mode="constant")
    # N = 3*3*3 - 1*3*3 = 18 training cells: planes z = 0 and z = 2 -> sum 6
    assert thr[1, 1, 1] == pytest.approx(6.0 / 18)


def test_os_hand_computed():
    x = np.array([5.0, 1.0, 9.0, 7.0, 0.0, 3.0, 8.0])
    # centre 3, guard 1, train 2: cells 0, 1 | 5, 6 -> [5, 1, 3, 8]; median (linear) = 4
    thr = os_cfar(x, guard_cells=1, train_cells=2, quantile=0.5, mode="skip", engine="numpy")
    assert thr[3] == pytest.approx(4.0)
    assert np.isinf(thr[[0, 1, 2, 4, 5, 6]]).all()
    thr2 = os_cfar(x[None, :], guard_cells=(0, 1), train_cells=(0, 2), quantile=0.5, mode="skip")
    assert thr2[0, 3] == pytest.approx(4.0)


def test_alpha_devkit_value():
    # the devkit's cube window: N = 9,336, Pfa 0.001 -> alpha = 6.91031
    n = num_training_cells((1, 2, 4), (4, 8, 16))
    assert n == 9336
    assert ca_alpha(0.001, n) == pytest.approx(6.91031, abs=1e-5)
    assert ca_pfa(ca_alpha(0.001, n), n) == pytest.approx(0.001)
    assert num_training_cells((4, 2, 2), (8, 4, 4)) == 4000


def test_window_mask():
    m = window_mask((1, 0), (1, 2))
    assert m.shape == (5, 5) and m.sum() == 25 - 3
    assert not m[1:4, 2].any()


def test_quantile_positions_match_numpy():
    rng = np.random.default_rng(3)
    for n in (1, 2, 7, 9336, 4000):
        v = np.sort(rng.random(n))
        for q in (0.0, 0.02, 0.3, 0.5, 0.98, 1.0, 1 - 0.02):
            lo, hi, g = quantile_positions(n, q)
            from denserradar.cfar.detectors import numpy_lerp

            assert numpy_lerp(v[lo], v[hi], g) == np.quantile(v, q)


# ------------------------------------------------------------------ naive equality, every mode
@pytest.mark.parametrize("mode", BOUNDARY_MODES)
def test_ca_matches_naive_all_modes(mode):
    rng = np.random.default_rng(0)
    for shape, guard, train in (((7, 9), (1, 0), (1, 2)), ((4, 5, 6), (0, 1, 1), (1, 1, 2)), ((11,), (1,), (3,))):
        x = rng.exponential(size=shape)
        cval = 0.7 if mode == "constant" else 0.0
        thr = ca_cfar(x, guard_cells=guard, train_cells=train, alpha=1.0, mode=mode, cval=cval)
        ref = naive_cfar(x, guard, train, mode, np.mean, cval)
        np.testing.assert_allclose(thr, ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("mode", BOUNDARY_MODES)
@pytest.mark.parametrize("engine", ENGINES)
def test_os_matches_naive_all_modes(mode, engine):
    rng = np.random.default_rng(1)
    for shape, guard, train, q in (((6, 8), (1, 0), (1, 2), 0.8), ((5, 6, 9), (0, 1, 1), (1, 1, 2), 0.98),
                                   ((13,), (1,), (3,), 0.25), ((9, 5, 4), (1, 0, 0), (2, 1, 1), 0.7)):
        # (the last case's window is longest along axis 0: the kernel slides along it)
        x = rng.exponential(size=shape)
        x[0] = x[-1]  # ties
        cval = 0.5 if mode == "constant" else 0.0
        thr = os_cfar(x, guard_cells=guard, train_cells=train, quantile=q, mode=mode, cval=cval, engine=engine)
        ref = naive_cfar(x, guard, train, mode, lambda v, q=q: np.quantile(v, q), cval)
        np.testing.assert_array_equal(thr, ref)  # exact: same numbers as np.quantile


@pytest.mark.parametrize("engine", ENGINES)
def test_os_exact_on_integer_data_with_many_ties(engine):
    rng = np.random.default_rng(5)
    x = rng.integers(0, 4, size=(6, 7, 12)).astype(float)
    thr = os_cfar(x, guard_cells=(1, 1, 1), train_cells=(1, 1, 2), quantile=0.6, mode="mirror", engine=engine)
    ref = naive_cfar(x, (1, 1, 1), (1, 1, 2), "mirror", lambda v: np.quantile(v, 0.6))
    np.testing.assert_array_equal(thr, ref)


def test_os_scale_and_footprint():
    rng = np.random.default_rng(2)
    x = rng.exponential(size=(9, 11))
    fp = np.zeros((3, 5), dtype=bool)
    fp[0, :] = fp[2, :] = True  # rows above and below only
    thr = os_cfar(x, footprint=fp, quantile=0.5, scale=2.0, mode="nearest")
    c = (4, 5)
    vals = np.concatenate([x[3, 3:8], x[5, 3:8]])
    assert thr[c] == pytest.approx(2.0 * np.median(vals))
    ca = ca_cfar(x, footprint=fp, alpha=1.0, mode="nearest")
    assert ca[c] == pytest.approx(vals.mean())


@pytest.mark.parametrize("kind", ["go", "so"])
def test_go_so_match_naive(kind):
    rng = np.random.default_rng(4)
    x = rng.exponential(size=(7, 10))
    f = go_cfar if kind == "go" else so_cfar
    thr = f(x, axis=1, guard_cells=(1, 1), train_cells=(1, 2), alpha=1.0, mode="reflect")
    pick = max if kind == "go" else min
    for c in [(0, 0), (3, 5), (6, 9)]:
        lead, lag = [], []
        for dy in range(-2, 3):
            for dx in range(-3, 4):
                if abs(dy) <= 1 and abs(dx) <= 1:
                    continue
                v = x[ext_index(c[0] + dy, 7, "reflect"), ext_index(c[1] + dx, 10, "reflect")]
                if dx < 0:
                    lead.append(v)
                elif dx > 0:
                    lag.append(v)
        assert thr[c] == pytest.approx(pick(np.mean(lead), np.mean(lag)))


# ------------------------------------------------------------------ statistics on exponential noise
def test_ca_false_alarm_rate():
    rng = np.random.default_rng(10)
    x = rng.exponential(size=(400, 500))
    pfa = 0.01
    thr = ca_cfar(x, guard_cells=(1, 1), train_cells=(2, 2), pfa=pfa, mode="wrap")
    rate = np.mean(x > thr)
    assert abs(rate - pfa) < 0.1 * pfa  # 2,000 expected false alarms: ±10 % is > 4 sigma


def test_os_false_alarm_rate():
    rng = np.random.default_rng(11)
    x = rng.exponential(size=300_000)
    lo, _, gamma = quantile_positions(16, 0.8)
    assert (lo, gamma) == (12, 0.0)  # threshold = scale * X_(13) exactly
    thr = os_cfar(x, guard_cells=2, train_cells=8, quantile=0.8, scale=2.0, mode="wrap")
    expected = os_pfa(16, 13, 2.0)
    assert abs(np.mean(x > thr) - expected) < 0.05 * expected


@pytest.mark.parametrize("kind", ["go", "so"])
def test_go_so_false_alarm_rate(kind):
    rng = np.random.default_rng(12)
    x = rng.exponential(size=300_000)
    f = go_cfar if kind == "go" else so_cfar
    thr = f(x, guard_cells=2, train_cells=8, pfa=0.01, mode="wrap")
    assert abs(np.mean(x > thr) - 0.01) < 0.08 * 0.01


def test_score_is_power_over_threshold():
    p = np.array([0.0, 1.0, 4.0, 2.0])
    t = np.array([1.0, 0.0, 2.0, np.inf])
    s = cfar_score(p, t)
    assert s[0] == 0 and np.isinf(s[1]) and s[2] == 2 and s[3] == 0


# ------------------------------------------------------------------ bad arguments
@pytest.mark.parametrize("kwargs, match", [
    (dict(guard_cells=(1,), train_cells=(1, 1), pfa=0.1), "one entry per axis"),
    (dict(guard_cells=(1, -1), train_cells=(1, 1), pfa=0.1), "non-negative"),
    (dict(guard_cells=(0, 0), train_cells=(0, 0), pfa=0.1), "no training cells"),
    (dict(guard_cells=1, train_cells=1, pfa=1.5), "pfa"),
    (dict(guard_cells=1, train_cells=1), "exactly one of pfa or alpha"),
    (dict(guard_cells=1, train_cells=1, pfa=0.1, mode="bogus"), "boundary mode"),
    (dict(guard_cells=1.5, train_cells=1, pfa=0.1), "non-negative integers"),
])
def test_ca_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ca_cfar(np.ones((5, 5)), **kwargs)


def test_bad_inputs():
    with pytest.raises(ValueError, match="NaN"):
        ca_cfar(np.array([1.0, np.nan, 2.0]), guard_cells=0, train_cells=1, pfa=0.1)
    with pytest.raises(ValueError, match="non-empty"):
        os_cfar(np.array([]), guard_cells=0, train_cells=1)
    with pytest.raises(ValueError, match="quantile"):
        os_cfar(np.ones(9), guard_cells=0, train_cells=1, quantile=1.5)
    with pytest.raises(ValueError, match="engine"):
        os_cfar(np.ones(9), guard_cells=0, train_cells=1, engine="gpu")
    with pytest.raises(ValueError, match="odd size"):
        os_cfar(np.ones((5, 5)), footprint=np.ones((2, 3), bool))
    with pytest.raises(ValueError, match="axis"):
        go_cfar(np.ones(9), axis=2, guard_cells=0, train_cells=1, pfa=0.1)
    with pytest.raises(ValueError, match="real numeric"):
        ca_cfar(np.array(["a", "b"]), guard_cells=0, train_cells=1, pfa=0.1)


@pytest.mark.parametrize("mode", ["mirror", "constant", "wrap"])
def test_threaded_box_sums_are_bit_identical(monkeypatch, mode):
    import denserradar.cfar.detectors as det

    rng = np.random.default_rng(7)
    x = rng.exponential(size=(6, 9, 13))
    single = det.ca_cfar(x, guard_cells=(1, 1, 2), train_cells=(1, 2, 3), alpha=1.0, mode=mode, cval=0.3)
    monkeypatch.setattr(det, "_THREADED_MIN_CELLS", 0)
    threaded = det.ca_cfar(x, guard_cells=(1, 1, 2), train_cells=(1, 2, 3), alpha=1.0, mode=mode, cval=0.3)
    np.testing.assert_array_equal(single, threaded)  # single-thread path: checked against naive above
