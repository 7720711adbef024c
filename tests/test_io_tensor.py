"""4D tensor / cube MAT files: round trips for every version, the fast v5 parser against scipy, the
stored-index sign convention, elevation crops, and every bad-input case."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io

from denserradar.errors import DataFormatError, MissingDataError
from denserradar.geometry.grid import RadarGrid
from denserradar.io.tensor import (
    read_cube,
    read_tensor,
    tensor_info,
    tensor_mat_version,
    write_cube,
    write_tensor,
)

VERSIONS = ("v5", "v7", "v7.3")


def small_grid() -> RadarGrid:
    return RadarGrid.uniform(
        n_range=7,
        range_step_m=0.5,
        n_elevation=5,
        elevation_step_deg=2.0,
        n_azimuth=6,
        azimuth_step_deg=3.0,
        n_doppler=4,
        doppler_step_mps=0.1,
    )


def random_power(shape, seed=0) -> np.ndarray:
    return np.random.default_rng(seed).exponential(1e13, size=shape)


# ------------------------------------------------------------------------------ round trips
@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_round_trip_every_version(tmp_path, version, dtype):
    grid = small_grid()
    power = random_power(grid.shape)
    path = tmp_path / "tesseract_00001.mat"
    write_tensor(path, power, mat_version=version, dtype=dtype)
    assert tensor_mat_version(path) == version
    out = read_tensor(path, grid=grid)
    assert out.dtype == np.float32 and out.shape == grid.shape
    np.testing.assert_array_equal(out, power.astype(dtype).astype(np.float32))
    info = tensor_info(path)
    assert info == {"mat_version": version, "shape": grid.shape, "dtype": np.dtype(dtype).name}


@pytest.mark.parametrize("version", VERSIONS)
def test_elevation_rows_read_only_those_rows(tmp_path, version):
    grid = small_grid()
    power = random_power(grid.shape, seed=1)
    path = tmp_path / "t.mat"
    write_tensor(path, power, mat_version=version, dtype=np.float64)
    out = read_tensor(path, grid=grid, elevation_rows=(1, 4))
    assert out.shape == (4, 7, 3, 6)
    np.testing.assert_array_equal(out, power[:, :, 1:4].astype(np.float32))


def test_scipy_reads_what_we_write_and_matlab_header_of_v73(tmp_path):
    grid = small_grid()
    power = random_power(grid.shape, seed=2)
    for version in ("v5", "v7"):
        write_tensor(tmp_path / f"{version}.mat", power, mat_version=version, dtype=np.float64)
        np.testing.assert_array_equal(scipy.io.loadmat(tmp_path / f"{version}.mat")["arrDREA"], power)
    write_tensor(tmp_path / "v73.mat", power, mat_version="v7.3", dtype=np.float64)
    raw = (tmp_path / "v73.mat").read_bytes()
    assert raw.startswith(b"MATLAB 7.3 MAT-file") and raw[124:128] == b"\x00\x02IM"
    assert raw[512:520] == b"\x89HDF\r\n\x1a\n"
    # scipy recognises the header as a v7.3 file (major version 2) and refers to HDF5 readers.
    with open(tmp_path / "v73.mat", "rb") as fh:
        assert scipy.io.matlab.matfile_version(fh)[0] == 2
    import h5py

    with h5py.File(tmp_path / "v73.mat", "r") as fh:  # MATLAB layout: axes reversed
        assert fh["arrDREA"].shape == grid.shape[::-1]
        assert fh["arrDREA"].attrs["MATLAB_class"] == b"double"


def naive_loadmat_float32(path, key="arrDREA"):
    """Reference: what the devkit does (scipy.io.loadmat, then a cast)."""
    return scipy.io.loadmat(path)[key].astype(np.float32)


@pytest.mark.parametrize("extra_first", [False, True])
def test_fast_v5_parser_matches_scipy(tmp_path, extra_first):
    # Several variables, short names (small-element name tags), int data, the key not first.
    rng = np.random.default_rng(3)
    power = rng.random((3, 4, 5, 2)) * 100
    content = {"a": np.arange(5, dtype=np.int16), "arrDREA": power} if extra_first else {"arrDREA": power}
    path = tmp_path / "multi.mat"
    scipy.io.savemat(path, content)
    np.testing.assert_array_equal(read_tensor(path), naive_loadmat_float32(path))
    np.testing.assert_array_equal(
        read_tensor(path, elevation_rows=(2, 5)), naive_loadmat_float32(path)[:, :, 2:5]
    )
    # An integer-typed payload goes through the same path.
    scipy.io.savemat(path, {"x": np.arange(24, dtype=np.uint16).reshape(2, 3, 2, 2)})
    np.testing.assert_array_equal(read_tensor(path, key="x"), naive_loadmat_float32(path, "x"))


def test_float64_beyond_float32_is_reported(tmp_path):
    path = tmp_path / "big.mat"
    power = np.ones((2, 2, 2, 2))
    power[0, 0, 0, 0] = 1e300
    write_tensor(path, power, dtype=np.float64)
    with pytest.raises(DataFormatError, match="1 non-finite"):
        read_tensor(path)


# ------------------------------------------------------------------------------ sign convention
def test_bright_cell_lands_at_known_xyz(tmp_path):
    """Stored index 0 is +18° elevation (up) and +53° azimuth (left) on K-Radar's angle axes."""
    grid = RadarGrid(np.arange(8) * 0.5, np.arange(-18, 19), np.arange(-53, 54), [-0.1, 0.0])
    power = np.full(grid.shape, 1.0)
    d, r, e, a = 1, 6, 0, 0
    power[d, r, e, a] = 1e6
    path = tmp_path / "bright.mat"
    write_tensor(path, power, mat_version="v7.3")
    out = read_tensor(path, grid=grid)
    peak = np.unravel_index(np.argmax(out), out.shape)
    assert peak == (d, r, e, a)
    xyz = grid.index_to_cartesian(np.array([peak[1:]]))[0]
    rng_m, el, az = 3.0, np.deg2rad(18.0), np.deg2rad(53.0)
    expected = [rng_m * np.cos(el) * np.cos(az), rng_m * np.cos(el) * np.sin(az), rng_m * np.sin(el)]
    np.testing.assert_allclose(xyz, expected, atol=1e-12)
    assert xyz[1] > 0 and xyz[2] > 0  # left and up
    # The last stored indices point right and down.
    xyz_last = grid.index_to_cartesian(np.array([[r, 36, 106]]))[0]
    assert xyz_last[1] < 0 and xyz_last[2] < 0


# ------------------------------------------------------------------------------ cube
@pytest.mark.parametrize("version", VERSIONS)
def test_cube_round_trip_and_stored_flip(tmp_path, version):
    cube = np.random.default_rng(4).random((3, 4, 5)).astype(np.float32)
    cube[0, 0, 0] = -1.0  # outside-FOV marker is allowed
    path = tmp_path / "cube_00001.mat"
    write_cube(path, cube, mat_version=version)
    np.testing.assert_array_equal(read_cube(path), cube)
    if version != "v7.3":
        stored = scipy.io.loadmat(path)["arr_zyx"]
        np.testing.assert_array_equal(stored, cube[::-1])  # the files keep z descending


# ------------------------------------------------------------------------------ bad input
def test_missing_file(tmp_path):
    with pytest.raises(MissingDataError, match="nope.mat"):
        read_tensor(tmp_path / "nope.mat")


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("keep_fraction", [0.5, 0.95])
def test_truncated_files(tmp_path, version, keep_fraction):
    grid = small_grid()
    path = tmp_path / f"trunc_{version}.mat"
    write_tensor(path, random_power(grid.shape), mat_version=version, dtype=np.float64)
    raw = path.read_bytes()
    path.write_bytes(raw[: int(len(raw) * keep_fraction)])
    with pytest.raises(DataFormatError, match="trunc_"):
        read_tensor(path, grid=grid)


def test_header_only_and_garbage(tmp_path):
    path = tmp_path / "short.mat"
    path.write_bytes(b"MATLAB 5.0 MAT-file")
    with pytest.raises(DataFormatError, match="shorter than the 128-byte header"):
        read_tensor(path)
    path.write_bytes(b"x" * 300)
    with pytest.raises(DataFormatError, match="short.mat.*bad header"):
        read_tensor(path)


@pytest.mark.parametrize("version", VERSIONS)
def test_wrong_shape_and_dimensions(tmp_path, version):
    grid = small_grid()
    path = tmp_path / "shape.mat"
    write_tensor(path, np.ones((4, 7, 5, 5)), mat_version=version)
    with pytest.raises(
        DataFormatError, match=r"shape.mat.*\(4, 7, 5, 5\) does not match the grid \(4, 7, 5, 6\)"
    ):
        read_tensor(path, grid=grid)
    other = tmp_path / "three.mat"
    if version == "v7.3":
        write_cube(other, np.ones((2, 3, 4)), mat_version=version, key="arrDREA")
    else:
        scipy.io.savemat(other, {"arrDREA": np.ones((2, 3, 4))}, do_compression=version == "v7")
    with pytest.raises(DataFormatError, match="3 dimensions"):
        read_tensor(other)


@pytest.mark.parametrize("version", VERSIONS)
def test_missing_key(tmp_path, version):
    path = tmp_path / "key.mat"
    write_tensor(path, np.ones((2, 2, 2, 2)), mat_version=version, key="other")
    with pytest.raises(DataFormatError, match="key.mat: variable 'arrDREA' not found"):
        read_tensor(path)


@pytest.mark.parametrize("version", VERSIONS)
def test_nan_inf_counts_and_negative(tmp_path, version):
    power = np.ones((2, 3, 2, 2))
    power[0, 0, 0, 0] = np.nan
    power[1, 1, 1, 1] = np.nan
    power[1, 2, 0, 1] = np.inf
    path = tmp_path / "nan.mat"
    write_tensor(path, power, mat_version=version)
    with pytest.raises(
        DataFormatError, match=r"nan.mat: 'arrDREA' holds 3 non-finite values \(2 NaN, 1 Inf\)"
    ):
        read_tensor(path)
    assert np.isnan(read_tensor(path, check_values=False)).sum() == 2
    power = np.ones((2, 3, 2, 2))
    power[0, 1, 0, 0] = -5.0
    write_tensor(path, power, mat_version=version)
    with pytest.raises(DataFormatError, match="1 negative values"):
        read_tensor(path)


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="4-D"):
        write_tensor(tmp_path / "a.mat", np.ones((2, 2)))
    with pytest.raises(ValueError, match="mat_version"):
        write_tensor(tmp_path / "a.mat", np.ones((1, 1, 1, 1)), mat_version="v4")
    write_tensor(tmp_path / "a.mat", np.ones((1, 2, 3, 1)))
    with pytest.raises(ValueError, match="elevation_rows"):
        read_tensor(tmp_path / "a.mat", elevation_rows=(2, 1))
    grid = RadarGrid.uniform(
        n_range=2,
        range_step_m=1,
        n_elevation=3,
        elevation_step_deg=1,
        n_azimuth=1,
        azimuth_step_deg=1,
        n_doppler=1,
        doppler_step_mps=1,
    )
    with pytest.raises(ValueError, match="E = 3"):
        read_tensor(tmp_path / "a.mat", grid=grid, elevation_rows=(0, 4))
    assert not list(tmp_path.glob(".*tmp*"))  # failed writes leave no temporary files


def test_fast_path_chunked_conversion_and_extrema(tmp_path, monkeypatch):
    """Many small chunks: values, NaN in a late chunk and negatives are all still caught."""
    import denserradar.io.tensor as tensor_mod

    monkeypatch.setattr(tensor_mod, "_CHUNK_BYTES", 64)
    power = random_power((3, 5, 4, 7), seed=9)
    path = tmp_path / "chunks.mat"
    write_tensor(path, power, dtype=np.float64)
    np.testing.assert_array_equal(read_tensor(path), naive_loadmat_float32(path))
    power[2, 4, 3, 6] = np.nan  # the very last value: the last chunk
    write_tensor(path, power, dtype=np.float64)
    with pytest.raises(DataFormatError, match=r"1 non-finite values \(1 NaN"):
        read_tensor(path)
    power[2, 4, 3, 6] = -1.0
    write_tensor(path, power, dtype=np.float64)
    with pytest.raises(DataFormatError, match="1 negative"):
        read_tensor(path)


def hand_built_v5(values_f_order: np.ndarray, dims, *, name=b"arrDREA", big_endian=False) -> bytes:
    """A Level-5 MAT file assembled byte by byte: 128-byte header, one miMATRIX of class double."""
    e = ">" if big_endian else "<"
    import struct as st

    def element(dtype_code, payload):
        pad = -len(payload) % 8
        return st.pack(e + "II", dtype_code, len(payload)) + payload + b"\0" * pad

    flags = element(6, st.pack(e + "II", 6, 0))  # miUINT32: class 6 = double
    dim_el = element(5, st.pack(e + f"{len(dims)}i", *dims))  # miINT32 dims
    name_el = element(1, name)  # miINT8 name
    data_el = element(9, np.asarray(values_f_order, dtype=e + "f8").tobytes())  # miDOUBLE
    body = flags + dim_el + name_el + data_el
    header = b"MATLAB 5.0 MAT-file, hand built".ljust(116, b" ") + b"\0" * 8
    header += st.pack(e + "H", 0x0100) + (b"MI" if big_endian else b"IM")
    return header + st.pack(e + "II", 14, len(body)) + body


@pytest.mark.parametrize("big_endian", [False, True])
def test_hand_built_v5_file(tmp_path, big_endian):
    # MATLAB's A(d, r, e, a) with dims (2, 1, 1, 3): column-major means d varies fastest.
    dims = (2, 1, 1, 3)
    stored = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    expected = np.zeros(dims, np.float32)
    expected[:, 0, 0, 0] = [1, 2]
    expected[:, 0, 0, 1] = [3, 4]
    expected[:, 0, 0, 2] = [5, 6]
    path = tmp_path / "hand.mat"
    path.write_bytes(hand_built_v5(stored, dims, big_endian=big_endian))
    assert tensor_mat_version(path) == "v5"
    np.testing.assert_array_equal(read_tensor(path), expected)
    np.testing.assert_array_equal(naive_loadmat_float32(path), expected)  # scipy agrees on the bytes
    path.write_bytes(hand_built_v5(stored, dims, big_endian=big_endian)[:-8])  # payload cut short
    with pytest.raises(DataFormatError, match="truncated MAT file"):
        read_tensor(path)


def test_plain_hdf5_in_c_order_is_recognised_by_the_grid(tmp_path):
    import h5py

    grid = small_grid()
    power = random_power(grid.shape, seed=10).astype(np.float32)
    path = tmp_path / "plain.mat"
    with h5py.File(path, "w") as fh:  # no MATLAB header, not transposed (written by a non-MATLAB tool)
        fh["arrDREA"] = power
    assert tensor_mat_version(path) == "v7.3"
    np.testing.assert_array_equal(read_tensor(path, grid=grid), power)
    np.testing.assert_array_equal(read_tensor(path, grid=grid, elevation_rows=(2, 4)), power[:, :, 2:4])
