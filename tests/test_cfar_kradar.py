"""K-Radar-faithful cube CFAR: identical detections to the devkit's algorithm (naive reference written
from its description) — both as its dataset loader feeds it (−1 clipped to 0, the default) and on a raw
cube (its own mean-fill branch) — offsets, column order, cube geometry and the cube builder."""

import math

import numpy as np
import pytest
from scipy import ndimage

from denserradar.cfar.kradar import (
    POINT_COLUMNS,
    CubeCFARParams,
    CubeResampler,
    build_cube,
    cube_cfar_points,
    devkit_normalize,
)
from denserradar.geometry.cube import KRADAR_CUBE_ROI, CubeGrid
from denserradar.geometry.grid import RadarGrid


# ------------------------------------------------------------------ the devkit's algorithm, naively
def devkit_normalise_ref(cube):
    invalid = np.where(cube == -1.0)
    norm = cube.astype(np.float64).copy()
    norm[invalid] = 0
    norm = norm / 1e13
    norm[invalid] = np.mean(norm)
    return norm


def devkit_loader_ref(cube):
    """The devkit's dataset loader (``get_cube``, linear power): ``np.maximum(arr_cube, 0.)``."""
    return np.maximum(cube, 0.0)


def devkit_points(idx, cube, min_values, offset):
    z_min, y_min, x_min = min_values
    z, y, x = idx
    pts = np.stack([x_min + x * 0.4 + offset, y_min + y * 0.4 + offset, z_min + z * 0.4 + offset, cube[idx]], 1)
    return pts[pts[:, 3] != -1.0]


def devkit_ca_ref(cube, guard, train, pfa, min_values):
    norm = devkit_normalise_ref(cube)
    (gz, gy, gx), (tz, ty, tx) = guard, train
    mask = np.ones((2 * (gz + tz) + 1, 2 * (gy + ty) + 1, 2 * (gx + tx) + 1))
    mask[tz:tz + 2 * gz + 1, ty:ty + 2 * gy + 1, tx:tx + 2 * gx + 1] = 0
    n = np.count_nonzero(mask)
    alpha = n * (pfa ** (-1 / n) - 1)
    conv = alpha * ndimage.convolve(norm, mask / n, mode="mirror")  # the devkit's direct convolution
    return devkit_points(np.where(norm > conv), cube, min_values, -0.2)


def devkit_os_ref(cube, guard, train, rate, min_values):
    norm = devkit_normalise_ref(cube)
    (gz, gy, gx), (tz, ty, tx) = guard, train
    mz, my, mx = gz + tz, gy + ty, gx + tx
    out = np.zeros(cube.shape)
    nz, ny, nx = cube.shape
    for iz in range(mz, nz - mz):
        for iy in range(my, ny - my):
            for ix in range(mx, nx - mx):
                win = norm[iz - mz:iz + mz + 1, iy - my:iy + my + 1, ix - mx:ix + mx + 1].copy()
                win[tz:tz + 2 * gz + 1, ty:ty + 2 * gy + 1, tx:tx + 2 * gx + 1] = -1
                thr = np.quantile(win[np.where(win != -1.0)], 1 - rate)
                out[iz, iy, ix] = 1 if norm[iz, iy, ix] > thr else 0
    return devkit_points(np.where(out == 1), cube, min_values, +0.2)


def small_grid(shape, z0=-2.0, y0=-4.0, x0=0.0):
    z = z0 + 0.4 * np.arange(shape[0])
    return CubeGrid(z, y0 + 0.4 * np.arange(shape[1]), x0 + 0.4 * np.arange(shape[2]), z + 0.4)


def random_cube(shape, seed, invalid_fraction=0.05):
    rng = np.random.default_rng(seed)
    cube = (rng.exponential(size=shape) * 1e13).astype(np.float32)
    cube[rng.random(shape) < invalid_fraction] = -1.0
    return cube


# ------------------------------------------------------------------ identical detections
LOADERS = {"zero": devkit_loader_ref, "mean_fill": lambda cube: cube}  # what the devkit's CFAR is given


@pytest.mark.parametrize("invalid", ["zero", "mean_fill"])
@pytest.mark.parametrize("guard, train, shape", [((1, 1, 2), (1, 2, 3), (8, 12, 20)),
                                                  ((1, 2, 4), (4, 8, 16), (12, 23, 44))])
def test_ca_identical_to_devkit(guard, train, shape, invalid):
    cube = random_cube(shape, 0)
    grid = small_grid(shape)
    params = CubeCFARParams(guard_cells=guard, train_cells=train, pfa=0.001, invalid=invalid)
    ours = cube_cfar_points(cube, grid, method="ca", params=params)
    ref = devkit_ca_ref(LOADERS[invalid](cube), guard, train, 0.001, grid.min_m)
    assert ours.shape == (len(ref), 6) and len(ref) > 0
    np.testing.assert_allclose(ours[:, :4], ref.astype(np.float32), rtol=1e-6, atol=1e-5)


@pytest.mark.parametrize("invalid", ["zero", "mean_fill"])
@pytest.mark.parametrize("guard, train, shape", [((1, 1, 2), (1, 2, 3), (7, 10, 16)),
                                                  ((1, 2, 4), (4, 8, 16), (12, 23, 44))])
def test_os_identical_to_devkit(guard, train, shape, invalid):
    cube = random_cube(shape, 1)
    cube[tuple(s // 2 for s in shape)] = 5e15  # a sure detection inside the tested region
    grid = small_grid(shape)
    params = CubeCFARParams(guard_cells=guard, train_cells=train, os_rate=0.02, invalid=invalid)
    ours = cube_cfar_points(cube, grid, method="os", params=params)
    ref = devkit_os_ref(LOADERS[invalid](cube), guard, train, 0.02, grid.min_m)
    assert ours.shape == (len(ref), 6) and len(ref) > 0
    np.testing.assert_allclose(ours[:, :4], ref.astype(np.float32), rtol=1e-6, atol=1e-5)


def test_normalisation_matches_devkit():
    cube = random_cube((4, 5, 6), 2, invalid_fraction=0.3)
    np.testing.assert_array_equal(devkit_normalize(cube, invalid="mean_fill"), devkit_normalise_ref(cube))
    # the loader's clip leaves the CFAR's own branch nothing to fill
    np.testing.assert_array_equal(devkit_normalize(cube), devkit_normalise_ref(devkit_loader_ref(cube)))
    np.testing.assert_array_equal(devkit_normalize(cube), np.maximum(cube, 0).astype(np.float64) / 1e13)
    with pytest.raises(ValueError, match="invalid"):
        devkit_normalize(cube, invalid="nan")


def test_out_of_view_cells_hand_computed():
    """A 1 × 1 × 6 cube, the last two cells −1 (out of view); CA with no guard and one training cell each
    side (N = 2), Pfa = 0.25 → α = 2 (2^1 − 1) = 2, mirror boundary.

    Loader (−1 → 0): norm = [1, 1, 1, 1.5, 0, 0]; cell 3 has noise (1 + 0) / 2 = 0.5, threshold 1 < 1.5:
    detected; every other valid cell has threshold 2 (noise 1) or more. Mean-fill: the cube mean is
    4.5 / 6 = 0.75, so cell 3's noise is (1 + 0.75) / 2, threshold 1.75 > 1.5: nothing detected.
    """
    cube = np.array([1.0, 1.0, 1.0, 1.5, -1.0, -1.0]).reshape(1, 1, 6) * 1e13
    cube[cube < 0] = -1.0
    grid = small_grid(cube.shape)
    kw = dict(guard_cells=(0, 0, 0), train_cells=(0, 0, 1), pfa=0.25)
    zero = cube_cfar_points(cube, grid, method="ca", params=CubeCFARParams(**kw))
    assert zero.shape[0] == 1 and zero[0, 0] == pytest.approx(3 * 0.4 - 0.2, abs=1e-6)
    assert zero[0, 5] == pytest.approx(1.5 / 1.0, rel=1e-6)  # score = power / threshold
    mean_fill = cube_cfar_points(cube, grid, method="ca", params=CubeCFARParams(**kw, invalid="mean_fill"))
    assert mean_fill.shape[0] == 0


@pytest.mark.parametrize("method", ["ca", "os"])
def test_zero_fill_detections_contain_mean_fill(method):
    """Zero-filled out-of-view cells can only lower a valid cell's threshold (CA: non-negative weights;
    OS: a quantile is monotone), so the devkit's pipeline detects a superset of mean-fill's cells. CA
    finds more near the border; OS agrees here (the fill value, the cube mean, lies below the 98th
    percentile of the training cells either way, so it does not move the quantile)."""
    shape = (12, 26, 84)
    cube = random_cube(shape, 5, invalid_fraction=0.0)
    cube[:, :, 45:] = -1.0  # a field-of-view border inside the cells OS-CFAR tests
    grid = small_grid(shape)
    zero = cube_cfar_points(cube, grid, method=method)
    mean_fill = cube_cfar_points(cube, grid, method=method, params=CubeCFARParams(invalid="mean_fill"))
    as_set = lambda pts: {tuple(np.round(p[:3], 4)) for p in pts}
    assert as_set(mean_fill) <= as_set(zero)
    if method == "ca":
        assert len(zero) > 2 * len(mean_fill)  # the border makes a difference (71 vs 21)
    else:
        assert len(zero) == len(mean_fill) > 0


# ------------------------------------------------------------------ a target, offsets, columns
@pytest.mark.parametrize("method, offset", [("ca", -0.2), ("os", +0.2)])
def test_point_target_position_and_columns(method, offset):
    shape = (12, 23, 44)
    rng = np.random.default_rng(3)
    cube = (rng.exponential(size=shape) * 1e13).astype(np.float32)
    target = (6, 11, 22)
    cube[target] = 1e16
    grid = small_grid(shape, z0=-2.0, y0=-40.0, x0=0.0)
    pts = cube_cfar_points(cube, grid, method=method)
    assert POINT_COLUMNS == ("x", "y", "z", "power", "doppler", "score")
    hit = pts[np.argmax(pts[:, 3])]
    assert hit[0] == pytest.approx(0.0 + 22 * 0.4 + offset, abs=1e-5)  # x
    assert hit[1] == pytest.approx(-40.0 + 11 * 0.4 + offset, abs=1e-5)  # y
    assert hit[2] == pytest.approx(-2.0 + 6 * 0.4 + offset, abs=1e-5)  # z
    assert hit[3] == pytest.approx(1e16, rel=1e-6)  # unnormalised power
    assert np.isnan(hit[4])  # no Doppler cube given
    assert hit[5] > 1 and np.all(pts[:, 5] > 1)  # score = power / threshold
    physical = cube_cfar_points(cube, grid, method=method, params=CubeCFARParams(offsets="physical"))
    hit = physical[np.argmax(physical[:, 3])]
    np.testing.assert_allclose(hit[:3], [22 * 0.4, -40 + 11 * 0.4, -2 + 6 * 0.4 + 0.4], atol=1e-5)


def test_min_score_candidates_are_a_superset():
    cube = random_cube((8, 12, 20), 4)
    grid = small_grid(cube.shape)
    params = CubeCFARParams(guard_cells=(1, 1, 2), train_cells=(1, 2, 3))
    det = cube_cfar_points(cube, grid, method="ca", params=params)
    cand = cube_cfar_points(cube, grid, method="ca", params=params, min_score=0.5)
    assert len(cand) > len(det)
    assert np.count_nonzero(cand[:, 5] > 1.0) == len(det)
    dop = np.full(cube.shape, 0.25)
    with_dop = cube_cfar_points(cube, grid, method="ca", params=params, doppler_cube=dop)
    assert np.all(with_dop[:, 4] == np.float32(0.25))


def test_bad_arguments():
    grid = small_grid((8, 12, 20))
    with pytest.raises(ValueError, match="does not match"):
        cube_cfar_points(np.ones((8, 12, 21)), grid, method="ca")
    with pytest.raises(ValueError, match="method"):
        cube_cfar_points(np.ones((8, 12, 20)), grid, method="go")
    with pytest.raises(ValueError, match="min_score"):
        cube_cfar_points(np.ones((8, 12, 20)), grid, method="ca", min_score=0)
    with pytest.raises(ValueError, match="offsets"):
        CubeCFARParams(offsets="centre")
    with pytest.raises(ValueError, match="invalid"):
        CubeCFARParams(invalid="mean")


# ------------------------------------------------------------------ cube geometry
def test_kradar_cube_geometry():
    full = CubeGrid.kradar()
    assert full.shape == (150, 400, 250)
    sl = full.roi_slices(**KRADAR_CUBE_ROI)
    assert sl == (slice(70, 90), slice(100, 300), slice(0, 248))
    roi = CubeGrid.kradar_roi()
    assert roi.shape == (20, 200, 248)
    assert roi.min_m == pytest.approx((-2.0, -40.0, 0.0))
    # loaded row i holds the file row 149 - i, generated at file height z[149 - i] with z pointing
    # down: physically at -z[149 - i] = z[i] + 0.4
    np.testing.assert_allclose(full.z_data_m, full.z_m + 0.4, atol=1e-9)
    np.testing.assert_allclose(roi.index_to_xyz([[0, 0, 0]], offset_m=-0.2), [[-0.2, -40.2, -2.2]])
    with pytest.raises(ValueError, match="min <= max"):
        full.roi(z=(5, -5))


# ------------------------------------------------------------------ the cube builder (MATLAB rules)
def matlab_cube_ref(rea, grid: RadarGrid, cube: CubeGrid):
    """The generation script's loop, in stored angles (radians), for the *file* orientation, then
    flipped like every reader. ``cube`` is the loaded orientation; file heights are ``-z_data``."""
    rng_ax = grid.range_m
    az = np.deg2rad(grid.arr_azimuth_deg)
    el = np.deg2rad(grid.arr_elevation_deg)

    def find(v, arr):
        for i in range(len(arr) - 1):
            if v > arr[i] and v <= arr[i + 1]:
                return i, i + 1
        return -1, -1

    z_file = -cube.z_data_m[::-1]
    out = -np.ones((len(z_file), cube.y_m.size, cube.x_m.size))
    for iz, z in enumerate(z_file):
        for iy, y in enumerate(cube.y_m):
            for ix, x in enumerate(cube.x_m):
                r = math.sqrt(x * x + y * y + z * z)
                a = math.atan(-y / x) if x != 0 else (math.nan if y == 0 else -math.copysign(math.pi / 2, y))
                e = math.atan(z / math.hypot(x, y)) if (x or y) else math.copysign(math.pi / 2, z)
                if r < rng_ax.min() or r > rng_ax.max() or a < az.min() or a > az.max() or e < el.min() or e > el.max():
                    continue
                (r0, r1), (a0, a1), (e0, e1) = find(r, rng_ax), find(a, az), find(e, el)
                if -1 in (r0, a0, e0):
                    continue
                dr, de, da = rng_ax[r1] - rng_ax[r0], el[e1] - el[e0], az[a1] - az[a0]
                v = 0.0
                for ri, wr in ((r0, rng_ax[r1] - r), (r1, r - rng_ax[r0])):
                    for ei, we in ((e0, el[e1] - e), (e1, e - el[e0])):
                        for ai, wa in ((a0, az[a1] - a), (a1, a - az[a0])):
                            v += rea[ri, ei, ai] * wr * we * wa
                out[iz, iy, ix] = v / (dr * de * da)
    return out[::-1]  # flipped on load


def test_cube_builder_matches_matlab_rules():
    grid = RadarGrid.uniform(n_range=12, range_step_m=1.0, n_elevation=5, elevation_step_deg=8.0,
                             n_azimuth=7, azimuth_step_deg=15.0, n_doppler=4, doppler_step_mps=0.5)
    z_file = -2.0 + 0.8 * np.arange(6)
    cube = CubeGrid.from_file_axes(z_file, -6.0 + 0.8 * np.arange(15), 0.8 * np.arange(14))
    rng = np.random.default_rng(5)
    power = rng.exponential(size=grid.shape)
    built = CubeResampler(grid, cube)(power.mean(axis=0))
    ref = matlab_cube_ref(power.mean(axis=0), grid, cube)
    np.testing.assert_array_equal(built == -1, ref == -1)
    assert (built != -1).sum() > 50
    np.testing.assert_allclose(built, ref, rtol=1e-9, atol=1e-12)
    # with Doppler: a cell with all its power in one Doppler bin gets that bin's velocity
    power2 = np.zeros(grid.shape)
    power2[3] = 1.0
    cube_p, cube_v = build_cube(power2, grid, cube, with_doppler=True)
    inside = cube_p != -1
    np.testing.assert_allclose(cube_v[inside], grid.doppler_mps[3])
    assert np.isnan(cube_v[~inside]).all()


# ------------------------------------------------------------------ the Doppler column: circular mean
def cell_doppler(power, grid):
    """(R, E, A) circular mean radial velocity of every cell, through the grid's phasors (what build_cube
    resamples)."""
    return grid.phasor_velocity(grid.doppler_phasor(power), power.sum(axis=0, dtype=np.float64))


def _small_grid(n_doppler=4, step=0.5):
    return RadarGrid.uniform(n_range=12, range_step_m=1.0, n_elevation=5, elevation_step_deg=8.0,
                             n_azimuth=7, azimuth_step_deg=15.0, n_doppler=n_doppler, doppler_step_mps=step)


def test_cell_doppler_two_bins_across_the_wrap_by_hand():
    # v = [-1, -0.5, 0, 0.5] m/s, span 2 m/s: the bins at +0.5 and -1.0 (≡ +1.0) are neighbours across
    # the wrap. Equal power: circular mean +0.75 (the linear mean would be -0.25). Power 1 at +0.5 and 3
    # at -1.0: phasor i - 3, angle π - atan(1/3), v = (π - atan(1/3)) / (2π) · 2 = 1 - atan(1/3)/π.
    grid = _small_grid()
    power = np.zeros(grid.shape)
    power[3, 0, 0, 0], power[0, 0, 0, 0] = 1.0, 1.0
    power[3, 1, 0, 0], power[0, 1, 0, 0] = 1.0, 3.0
    power[2, 2, 0, 0] = 5.0  # all power at 0 m/s
    v = cell_doppler(power, grid)
    assert v[0, 0, 0] == pytest.approx(0.75, abs=1e-12)
    assert v[1, 0, 0] == pytest.approx(1.0 - math.atan(1.0 / 3.0) / math.pi, abs=1e-12)
    assert v[2, 0, 0] == pytest.approx(0.0, abs=1e-12)
    assert v[3, 0, 0] == 0.0  # no power: 0
    assert (v >= -1.0).all() and (v < 1.0).all()


def test_cell_doppler_matches_radial_velocity_per_cell():
    grid = _small_grid(n_doppler=16, step=0.24)
    rng = np.random.default_rng(11)
    power = rng.exponential(size=grid.shape) * rng.exponential(size=(16, 1, 1, 1))
    power[:, 0] = 0.0  # empty cells too
    got = cell_doppler(power.astype(np.float32), grid)
    D, R, E, A = grid.shape
    ref = np.zeros((R, E, A))
    for r in range(R):  # naive: one cell at a time through the grid's own estimator
        for e in range(E):
            for a in range(A):
                ref[r, e, a] = grid.radial_velocity(power[:, r, e, a][:, None].astype(np.float32), "circular")[0]
    np.testing.assert_allclose(got, ref, atol=1e-9)
    assert np.all(got[0] == 0.0)


def _target_spectra(grid, velocity, n_cells, rng, snr_db=15.0):
    """``(D, n_cells)`` spectra of one target at ``velocity``: the Doppler FFT's sinc² response (wrapped over
    the periodic axis) at ``snr_db`` ± 3 dB over an exponential (thermal) noise floor in every bin."""
    D, step = grid.doppler_mps.size, grid.doppler_step_mps
    offset = grid.wrap_doppler(grid.doppler_mps - velocity) / step  # bins from the target, circularly
    kernel = np.sinc(offset) ** 2 + 1e-3  # -30 dB sidelobe floor of a window
    amp = 10 ** ((snr_db + rng.uniform(-3.0, 3.0, n_cells)) / 10)
    return kernel[:, None] * amp[None, :] + rng.exponential(size=(D, n_cells))


def test_cell_doppler_recovers_a_target_within_a_bin_across_the_whole_span():
    grid = RadarGrid.mini()  # 16 bins, ±1.93 m/s: the K-Radar span
    rng = np.random.default_rng(3)
    vmax, step = grid.doppler_max_mps, grid.doppler_step_mps
    velocities = np.concatenate([rng.uniform(-vmax, vmax, 40), [-vmax, vmax - 1e-3, -vmax + 0.05, vmax - 0.05]])
    small = _small_grid(n_doppler=16, step=step)
    errors, linear_errors = [], []
    for vel in velocities:
        spectra = _target_spectra(grid, vel, small.shape[1] * small.shape[2] * small.shape[3], rng)
        power = spectra.reshape(16, *small.spatial_shape)
        got = cell_doppler(power, small).ravel()
        err = np.abs(grid.wrap_doppler(got - vel))
        errors.append(err)
        lin = (small.doppler_mps @ spectra) / spectra.sum(0)  # the old linear mean, for contrast
        linear_errors.append(np.abs(grid.wrap_doppler(lin - vel)))
    errors, linear_errors = np.concatenate(errors), np.concatenate(linear_errors)
    assert np.quantile(errors, 0.95) < step, np.quantile(errors, 0.95)
    assert np.median(errors) < 0.25 * step
    # the linear mean fails near the wrap: this is what the test guards against
    near_wrap = np.repeat(np.abs(velocities) > vmax - step, small.shape[1] * small.shape[2] * small.shape[3])
    assert np.median(linear_errors[near_wrap]) > 2 * step


def test_build_cube_doppler_resamples_phasors_not_velocities():
    grid = _small_grid()
    z_file = -2.0 + 0.8 * np.arange(6)
    cube = CubeGrid.from_file_axes(z_file, -6.0 + 0.8 * np.arange(15), 0.8 * np.arange(14))
    # every native cell: equal power at +0.5 and -1.0 m/s -> every cube cell 0.75 m/s (linear: -0.25)
    power = np.zeros(grid.shape)
    power[[0, 3]] = 1.0
    cube_p, cube_v = build_cube(power, grid, cube, with_doppler=True)
    inside = cube_p != -1
    assert inside.sum() > 50
    np.testing.assert_allclose(cube_v[inside], 0.75, atol=1e-12)
    assert np.isnan(cube_v[~inside]).all()
    # native cells alternating in range between -1.0 m/s and +0.5 m/s: interpolated cells lie on the short
    # arc between them (through ±1), never near the linear midpoint -0.25 m/s
    power = np.zeros(grid.shape)
    power[0, 0::2] = 1.0
    power[3, 1::2] = 1.0
    cube_p, cube_v = build_cube(power, grid, cube, with_doppler=True)
    inside = cube_p != -1
    v = cube_v[inside]
    on_arc = (v >= 0.5 - 1e-9) | (v <= -1.0 + 1e-9)
    assert on_arc.all(), v[~on_arc]
    # naive reference: the circular mean of each cube cell's trilinearly resampled spectrum
    resample = CubeResampler(grid, cube)
    spectra = np.stack([resample(power[d]) for d in range(grid.shape[0])])  # (D, Z, Y, X)
    ref = grid.radial_velocity(spectra[:, inside], "circular")
    np.testing.assert_allclose(v, ref, atol=1e-9)
