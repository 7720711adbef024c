"""Radar grid conventions: hand cases, inverses, the 2× grid, axis files."""

from pathlib import Path

import numpy as np
import pytest

from denserradar.geometry import RadarGrid, cartesian_to_polar, polar_to_cartesian
from denserradar.geometry.se3 import Calibration, box_pose, invert, make_pose, rot_z, transform_points
from denserradar.io.axes import find_grid, read_grid, write_grid

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "kradar"


def test_kradar_defaults_hand_values():
    g = RadarGrid.kradar()
    assert g.shape == (64, 256, 37, 107)
    assert g.range_step_m == pytest.approx(0.462890625)
    assert g.range_m[-1] == pytest.approx(118.037109375)
    # stored index 0 is +18 deg elevation and +53 deg azimuth (signs reversed in storage)
    assert g.elevation_deg[0] == 18 and g.azimuth_deg[0] == 53
    assert g.elevation_step_deg == -1 and g.azimuth_step_deg == -1
    assert g.doppler_mps[32] == pytest.approx(0.0, abs=1e-6)
    assert g.upsampled(2).spatial_shape == (512, 74, 214)


@pytest.mark.skipif(not (SHARED / "info_arr.mat").is_file(), reason="shared axis files not present")
def test_axis_files_match_builtin_grid():
    g = read_grid(SHARED / "info_arr.mat", SHARED / "arr_doppler.mat")
    assert g == RadarGrid.kradar()


def test_axis_file_round_trip(tmp_path):
    g = RadarGrid.mini()
    write_grid(g, tmp_path)
    assert find_grid(tmp_path / "seq" / "radar_tesseract") == g


def test_equal_grids_hash_equal():
    g = RadarGrid.mini()
    # the same axes with float32 noise (an axis file written in single precision): equal, so same hash
    noisy = RadarGrid(g.range_m.astype(np.float32), g.arr_elevation_deg.astype(np.float32),
                      g.arr_azimuth_deg.astype(np.float32), g.doppler_mps.astype(np.float32))
    assert noisy.digest() != g.digest()  # the content digest is exact
    assert noisy == g and hash(noisy) == hash(g)
    assert len({g, noisy, RadarGrid.mini()}) == 1
    assert RadarGrid.kradar() != g and {g: 1}.get(noisy) == 1


def test_bright_cell_to_cartesian_hand_case():
    g = RadarGrid.kradar()
    # stored (r=100, e=18, a=53) is boresight (0 deg, 0 deg) -> straight ahead on +x
    xyz = g.index_to_cartesian(np.array([[100, 18, 53]]))
    np.testing.assert_allclose(xyz, [[100 * 0.462890625, 0, 0]], atol=1e-9)
    # stored azimuth index 0 (+53 deg) is to the LEFT (+y); elevation index 0 (+18) is UP (+z)
    xyz = g.index_to_cartesian(np.array([[100, 0, 0]]))
    r = 100 * 0.462890625
    np.testing.assert_allclose(xyz[0], [r * np.cos(np.deg2rad(18)) * np.cos(np.deg2rad(53)),
                                        r * np.cos(np.deg2rad(18)) * np.sin(np.deg2rad(53)),
                                        r * np.sin(np.deg2rad(18))], atol=1e-9)
    assert xyz[0, 1] > 0 and xyz[0, 2] > 0


@pytest.mark.parametrize("grid", [RadarGrid.kradar(), RadarGrid.mini(), RadarGrid.kradar().upsampled(2)])
def test_index_cartesian_inverse(grid):
    rng = np.random.default_rng(0)
    R, E, A = grid.spatial_shape
    idx = np.stack([rng.uniform(1, R - 1, 500), rng.uniform(0, E - 1, 500), rng.uniform(0, A - 1, 500)], 1)
    back = grid.cartesian_to_index(grid.index_to_cartesian(idx))
    np.testing.assert_allclose(back, idx, atol=1e-9)
    cells, inside = grid.cartesian_to_cell(grid.index_to_cartesian(np.rint(idx)))
    assert inside.all()
    np.testing.assert_array_equal(cells, np.rint(idx).astype(int))


def test_polar_round_trip_and_fov():
    pts = np.random.default_rng(1).normal(size=(200, 3)) * 20
    r, el, az = cartesian_to_polar(pts)
    np.testing.assert_allclose(polar_to_cartesian(r, el, az), pts, atol=1e-9)
    g = RadarGrid.kradar()
    assert g.fov_mask(np.array([[10.0, 0, 0], [-10.0, 0, 0], [10, 0, 10]])).tolist() == [True, False, False]


def test_upsampled_cells_nest_in_native_cells():
    g = RadarGrid.kradar()
    f = g.upsampled(2)
    # fine cells 2i and 2i+1 both fall into native cell i
    fine_idx = np.array([[2 * 37 + 1, 2 * 5, 2 * 60 + 1], [2 * 37, 2 * 5 + 1, 2 * 60]])
    native = np.rint(g.cartesian_to_index(f.index_to_cartesian(fine_idx))).astype(int)
    np.testing.assert_array_equal(native, [[37, 5, 60], [37, 5, 60]])


def test_crop_elevation_and_wrap_doppler():
    g = RadarGrid.kradar()
    c = g.crop_elevation(8, 28)
    assert c.spatial_shape == (256, 20, 107) and c.elevation_deg[0] == 10
    v = g.doppler_max_mps
    np.testing.assert_allclose(g.wrap_doppler([0.0, v + 0.1, -v - 0.1, 10.0]),
                               [0.0, -v + 0.1, v - 0.1, 10.0 - 2 * v * np.round(10.0 / (2 * v))], atol=1e-9)
    # unknown velocities (NaN, as in the GT's empty voxels) and infinities stay NaN, the rest wrap as np.mod does
    mixed = np.array([[np.nan, v + 0.1, np.inf], [-np.inf, 10.0, np.nan]])
    with np.errstate(invalid="ignore"):  # np.mod warns on inf
        naive = np.mod(mixed + v, 2 * v) - v
    np.testing.assert_array_equal(g.wrap_doppler(mixed), naive)
    assert np.isnan(g.wrap_doppler(np.nan)) and g.wrap_doppler(v + 0.1) == np.mod(2 * v + 0.1, 2 * v) - v


def test_elevation_rows_within_a_lidar_field_of_view():
    # K-Radar: rows 8:28 are physical +10 ... -9 deg (the official code's 20 rows); an OS2-64 (+-11.25)
    # covers stored rows 7:30 (+11 ... -11)
    g = RadarGrid.kradar()
    assert g.elevation_rows_within(-9.0, 10.0) == (8, 28)
    start, stop = g.elevation_rows_within(-11.25, 11.25)
    assert (start, stop) == (7, 30)
    assert np.all(np.abs(g.crop_elevation(start, stop).elevation_deg) <= 11.25)
    assert abs(g.elevation_deg[start - 1]) > 11.25 and abs(g.elevation_deg[stop]) > 11.25
    # mini: 2-degree rows +-15 ... -> +-11 within the OS2's view: 12 rows
    assert RadarGrid.mini().elevation_rows_within(-11.25, 11.25) == (2, 14)
    with pytest.raises(ValueError, match="no elevation row"):
        g.elevation_rows_within(30.0, 40.0)
    with pytest.raises(ValueError, match="low < high"):
        g.elevation_rows_within(5.0, -5.0)


def test_se3_inverse_and_calibration():
    T = make_pose(rot_z(0.3), [1.0, 2.0, 3.0])
    np.testing.assert_allclose(invert(T) @ T, np.eye(4), atol=1e-12)
    pts = np.array([[1.0, 0.0, 0.0]])
    np.testing.assert_allclose(transform_points(box_pose([0, 0, 0], np.pi / 2), pts), [[0, 1, 0]], atol=1e-12)
    cal = Calibration(frame_diff=6, dx=-2.64, dy=0.5, z_offset=0.7)
    np.testing.assert_allclose(transform_points(cal.lidar_to_radar, np.zeros((1, 3))), [[-2.64, 0.5, 0.7]])
    assert cal.radar_index(10) == 16 and cal.lidar_index(16) == 10


def test_non_uniform_axis_rejected():
    with pytest.raises(ValueError, match="uniformly"):
        RadarGrid([0, 1, 3], [0], [0], [0])


def test_errors_pickle_round_trip():
    import pickle

    from denserradar.errors import DataFormatError, MissingDataError

    e = pickle.loads(pickle.dumps(DataFormatError("/x/a.mat", "truncated")))
    assert str(e) == "/x/a.mat: truncated" and e.problem == "truncated"
    m = pickle.loads(pickle.dumps(MissingDataError("/x/b.pcd")))
    assert str(m) == "/x/b.pcd: not found"


def test_cli_usage_error_is_one_clean_message():
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "denserradar", "config", "show", "--bogus"], capture_output=True,
                       text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "bogus" in r.stderr


def test_nearest_rigid_hand_case_reference_and_property():
    from scipy.linalg import polar

    from denserradar.geometry.se3 import nearest_rigid

    # hand case: a rotation scaled by 1.5 (and a wrong last row) → the rotation, the translation kept
    T = make_pose(rot_z(0.3), (1.0, 2.0, 3.0))
    M = T.copy()
    M[:3, :3] *= 1.5
    M[3, :3] = 0.2
    np.testing.assert_allclose(nearest_rigid(M), T, atol=1e-12)
    # diag(2, 3, 4) → identity; a singular matrix still gives a rotation
    np.testing.assert_allclose(nearest_rigid(np.diag([2.0, 3.0, 4.0, 1.0]))[:3, :3], np.eye(3), atol=1e-12)
    assert np.linalg.det(nearest_rigid(np.diag([1.0, 1.0, 0.0, 1.0]))[:3, :3]) == pytest.approx(1.0)
    # naive reference: the orthogonal factor of the polar decomposition (for det > 0 it is the nearest rotation)
    rng = np.random.default_rng(3)
    from scipy.spatial.transform import Rotation

    rots = Rotation.random(50, random_state=4).as_matrix()
    noisy = rots + 0.05 * rng.standard_normal(rots.shape)
    batch = np.tile(np.eye(4), (50, 1, 1))
    batch[:, :3, :3] = noisy
    out = nearest_rigid(batch)
    for k in range(50):
        np.testing.assert_allclose(out[k, :3, :3], polar(noisy[k])[0], atol=1e-10)
    # property: orthonormal, det +1, idempotent, and no random rotation near it is closer to the input
    np.testing.assert_allclose(np.linalg.det(out[:, :3, :3]), 1.0, atol=1e-12)
    np.testing.assert_allclose(nearest_rigid(out), out, atol=1e-12)
    near = Rotation.from_rotvec(0.05 * rng.standard_normal((200, 3)))
    for k in range(5):
        best = np.linalg.norm(out[k, :3, :3] - noisy[k])
        others = (Rotation.from_matrix(out[k, :3, :3]) * near).as_matrix()
        assert np.all(np.linalg.norm(others - noisy[k], axis=(1, 2)) >= best - 1e-12)


def test_grid_axes_are_frozen_float64_copies():
    from denserradar.geometry.cube import CubeGrid
    from denserradar.geometry.grid import frozen_axis

    values = [[0, 1], [2, 3]]
    axis = frozen_axis(values)
    assert axis.dtype == np.float64 and axis.tolist() == [0.0, 1.0, 2.0, 3.0] and not axis.flags.writeable
    source = np.arange(3.0)
    assert not np.shares_memory(frozen_axis(source), source)  # a copy: the caller's array stays writable
    for grid in (RadarGrid.mini(), CubeGrid.kradar()):  # both grids freeze their axes the same way
        for name in ("range_m", "doppler_mps") if isinstance(grid, RadarGrid) else ("z_m", "x_m", "z_data_m"):
            with pytest.raises(ValueError, match="read-only"):
                getattr(grid, name)[0] = 1.0
    with pytest.raises(ValueError, match="y_m must be non-empty"):
        CubeGrid([0.0], [], [0.0], [0.0])


def test_kd_tree_finds_the_brute_force_neighbours():
    from denserradar.geometry.kdtree import kd_tree

    rng = np.random.default_rng(0)
    pts = rng.uniform(-20, 20, (3000, 3))
    q = rng.uniform(-20, 20, (200, 3))
    dist, idx = kd_tree(pts).query(q, k=3)
    d_all = np.linalg.norm(q[:, None, :] - pts[None, :, :], axis=2)
    np.testing.assert_allclose(dist, np.sort(d_all, axis=1)[:, :3], rtol=1e-12)
    np.testing.assert_array_equal(idx[:, 0], d_all.argmin(axis=1))
    assert kd_tree(np.array([[0.0, 0, 0], [1.0, 0, 0]])).query([0.9, 0, 0])[1] == 1  # hand case


def test_wrap_to_span_is_the_one_wrap():
    from denserradar.geometry.grid import wrap_to_span
    from denserradar.odometry.doppler import wrap
    from denserradar.odometry.point_velocity import wrapped_difference

    # span 4: [-2, 2); 2 wraps to -2, 5 to 1, -2.5 to 1.5
    np.testing.assert_array_equal(wrap_to_span([0.0, 2.0, 5.0, -2.5, -2.0], 4.0), [0.0, -2.0, 1.0, 1.5, -2.0])
    g = RadarGrid.mini()
    v = np.random.default_rng(0).uniform(-20, 20, 500)
    np.testing.assert_array_equal(g.wrap_doppler(v), wrap_to_span(v, g.doppler_span_mps))
    np.testing.assert_array_equal(wrap(v, 3.0), wrap_to_span(v, 3.0))
    np.testing.assert_array_equal(wrapped_difference(v, 1.0, 3.0), wrap_to_span(v - 1.0, 3.0))
    # a wrapped value differs from the input by whole spans
    k = (v - wrap_to_span(v, 3.0)) / 3.0
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)
    with pytest.raises(ValueError, match="span_mps"):
        wrap_to_span(v, 0.0)
