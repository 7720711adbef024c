"""The 4D radar tensor (``arrDREA``) and the Cartesian cube (``arr_zyx``) as MATLAB ``.mat`` files.

Formats handled:

* **v5** (uncompressed Level-5 MAT file, what ``scipy.io.savemat`` writes by default) — read by a
  small built-in parser that memory-maps the numeric payload, so a float64 file converts to float32
  in cache-sized chunks and an elevation crop reads only the rows it needs.
* **v7** (Level-5 with zlib-compressed elements) — read with ``scipy.io.loadmat``.
* **v7.3** (HDF5 behind a 512-byte MATLAB header) — read with ``h5py``. MATLAB stores arrays in
  column-major order, so HDF5 sees the axes reversed: ``(A, E, R, D)`` on disk for a ``(D, R, E, A)``
  tensor. The reader undoes that (and checks the result against the grid).

Arrays come back as float32 with MATLAB's axis order. Like ``scipy.io.loadmat``, the returned
array may be Fortran-ordered (a transposed view of the on-disk layout); use
``np.ascontiguousarray`` if a C-ordered buffer is needed.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np

from denserradar.errors import DataFormatError, MissingDataError
from denserradar.geometry.grid import RadarGrid
from denserradar.io.atomic import atomic_path

TENSOR_KEY = "arrDREA"
CUBE_KEY = "arr_zyx"
MAT_VERSIONS = ("v5", "v7", "v7.3")

_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
_MAT_HEADER_BYTES = 128
# Level-5 data types (MAT-file format reference, table 1-1).
_MI_MATRIX = 14
_MI_COMPRESSED = 15
_MI_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 9: "f8", 12: "i8", 13: "u8"}
# Array classes that hold plain numeric data (double, single, int8 … uint64).
_NUMERIC_CLASSES = set(range(6, 16))
_COMPLEX_FLAG = 0x0800
_CHUNK_BYTES = 2 << 20  # conversion chunk of the v5 fast path (float64 in, float32 out stay in L2/L3)


# ---------------------------------------------------------------------------------------------
# format detection
# ---------------------------------------------------------------------------------------------
def tensor_mat_version(path: str | Path) -> str:
    """The MAT-file version of ``path``: ``"v5"``, ``"v7"`` (compressed Level-5) or ``"v7.3"`` (HDF5).

    Raises:
        MissingDataError: the file does not exist.
        DataFormatError: the file is not a Level-5 or HDF5 MAT file (or is shorter than a header).
    """
    path = Path(path)
    if not path.is_file():
        raise MissingDataError(path)
    with open(path, "rb") as fh:
        head = fh.read(_MAT_HEADER_BYTES + 8)
        if head[:8] == _HDF5_SIGNATURE:
            return "v7.3"
        if len(head) < _MAT_HEADER_BYTES:
            raise DataFormatError(
                path, f"truncated MAT file: {len(head)} bytes, shorter than the 128-byte header"
            )
        if head[:10] == b"MATLAB 7.3":
            return "v7.3"
        endian = head[126:128]
        if endian not in (b"IM", b"MI"):
            raise DataFormatError(path, "not a MATLAB Level-5 or v7.3 MAT file (bad header)")
        version = struct.unpack("<H" if endian == b"IM" else ">H", head[124:126])[0]
        if version == 0x0200:
            fh.seek(512)
            if fh.read(8) == _HDF5_SIGNATURE:
                return "v7.3"
            raise DataFormatError(path, "MAT v7.3 header without an HDF5 body (truncated?)")
        if len(head) < _MAT_HEADER_BYTES + 8:
            raise DataFormatError(path, "truncated MAT file: header only, no variables")
        first_type = struct.unpack("<I" if endian == b"IM" else ">I", head[128:132])[0] & 0xFFFF
        return "v7" if first_type == _MI_COMPRESSED else "v5"


# ---------------------------------------------------------------------------------------------
# reading
# ---------------------------------------------------------------------------------------------
def read_tensor(
    path: str | Path,
    *,
    grid: RadarGrid | None = None,
    elevation_rows: tuple[int, int] | None = None,
    key: str = TENSOR_KEY,
    check_values: bool = True,
) -> np.ndarray:
    """Read a 4D radar tensor.

    Args:
        path: ``tesseract_RRRRR.mat`` (v5, v7 or v7.3).
        grid: when given, the stored shape must equal ``grid.shape`` (``(D, R, E, A)``).
        elevation_rows: ``(e0, e1)`` keeps stored elevation rows ``e0:e1`` only; v5 and v7.3 files
            then read only those rows from disk.
        key: MATLAB variable name.
        check_values: validate that all values are finite and ``>= 0`` (linear power).

    Returns:
        ``(D, R, E, A)`` float32 linear power (``(D, R, e1 - e0, A)`` with ``elevation_rows``),
        usually Fortran-ordered like ``scipy.io.loadmat``'s result (``np.ascontiguousarray`` if needed).

    Raises:
        MissingDataError: no such file.
        DataFormatError: unreadable / truncated file, key missing, not 4-D, shape differs from the
            grid, NaN/Inf (with counts) or negative power.
    """
    path = Path(path)
    version = tensor_mat_version(path)
    expected = grid.shape if grid is not None else None
    if elevation_rows is not None:
        e0, e1 = (int(v) for v in elevation_rows)
        n_elev = expected[2] if expected is not None else None
        if e0 < 0 or e1 <= e0 or (n_elev is not None and e1 > n_elev):
            raise ValueError(
                f"elevation_rows {elevation_rows} must satisfy 0 <= e0 < e1 <= E"
                + (f" (E = {n_elev})" if n_elev is not None else "")
            )
        rows: tuple[int, int] | None = (e0, e1)
    else:
        rows = None
    arr, extrema = _read_array(
        path,
        version,
        key=key,
        ndim=4,
        expected_shape=expected,
        slice_axis=2,
        rows=rows,
        want_extrema=check_values,
    )
    if check_values:
        _check_values(path, arr, key=key, nonnegative=True, extrema=extrema)
    return arr


def read_cube(path: str | Path, *, key: str = CUBE_KEY) -> np.ndarray:
    """Read K-Radar's Cartesian power cube ``radar_zyx_cube/cube_RRRRR.mat``.

    The files store z descending; like every reader of the devkit, the z axis is flipped on load, so
    index 0 is the lowest z. Cells outside the radar's field of view hold −1.

    Returns:
        ``(Z, Y, X)`` float32 (K-Radar: 150 × 400 × 250, 0.4 m cells).
    """
    path = Path(path)
    arr, extrema = _read_array(
        path,
        tensor_mat_version(path),
        key=key,
        ndim=3,
        expected_shape=None,
        slice_axis=None,
        rows=None,
        want_extrema=True,
    )
    _check_values(path, arr, key=key, nonnegative=False, extrema=extrema)
    return np.ascontiguousarray(arr[::-1])


def _read_array(
    path: Path,
    version: str,
    *,
    key: str,
    ndim: int,
    expected_shape,
    slice_axis,
    rows,
    want_extrema: bool = False,
):
    """``(float32 array, (min, max) or None)``; the v5 fast path computes the extrema chunk by chunk
    while the data is in cache (NaN propagates into them), other paths leave it to :func:`_check_values`."""
    # float64 beyond float32's range becomes inf on the cast; _check_values reports it.
    with np.errstate(over="ignore", invalid="ignore"):
        if version == "v7.3":
            return _read_hdf5(
                path, key=key, ndim=ndim, expected_shape=expected_shape, slice_axis=slice_axis, rows=rows
            ), None
        if version == "v5":
            located = _locate_v5_variable(path, key)
            if located is not None:
                return _read_v5_located(
                    path,
                    located,
                    key=key,
                    ndim=ndim,
                    expected_shape=expected_shape,
                    slice_axis=slice_axis,
                    rows=rows,
                    want_extrema=want_extrema,
                )
            # Not a plain numeric variable in an uncompressed element: let scipy decide.
        return _read_scipy(
            path, key=key, ndim=ndim, expected_shape=expected_shape, slice_axis=slice_axis, rows=rows
        ), None


def _check_shape(path: Path, shape: tuple[int, ...], *, key: str, ndim: int, expected_shape) -> None:
    if len(shape) != ndim:
        raise DataFormatError(path, f"'{key}' has {len(shape)} dimensions {tuple(shape)}, expected {ndim}")
    if expected_shape is not None and tuple(shape) != tuple(expected_shape):
        raise DataFormatError(
            path, f"'{key}' shape {tuple(shape)} does not match the grid {tuple(expected_shape)}"
        )


def _slice_rows(arr: np.ndarray, slice_axis, rows) -> np.ndarray:
    if rows is None:
        return arr
    index = [slice(None)] * arr.ndim
    index[slice_axis] = slice(rows[0], rows[1])
    return arr[tuple(index)]


def _check_values(path: Path, arr: np.ndarray, *, key: str, nonnegative: bool, extrema=None) -> None:
    """Finite (and optionally >= 0); the common case costs two reductions (or none with ``extrema``)."""
    if arr.size == 0:
        raise DataFormatError(path, f"'{key}' is empty")
    if extrema is None:
        extrema = (arr.min(), arr.max())  # min is NaN if any NaN; max is inf if any +inf
    lo, hi = float(extrema[0]), float(extrema[1])
    if np.isfinite(lo) and np.isfinite(hi) and (lo >= 0 or not nonnegative):
        return
    finite = np.isfinite(arr)
    n_bad = int(arr.size - np.count_nonzero(finite))
    if n_bad:
        n_nan = int(np.count_nonzero(np.isnan(arr)))
        raise DataFormatError(
            path,
            f"'{key}' holds {n_bad} non-finite values ({n_nan} NaN, {n_bad - n_nan} Inf) "
            f"of {arr.size} (Inf may come from float64 values beyond float32 range)",
        )
    n_neg = int(np.count_nonzero(arr < 0))
    raise DataFormatError(
        path, f"'{key}' holds {n_neg} negative values (min {lo:g}); linear power must be >= 0"
    )


# ----------------------------------------------------------------------------- scipy (v5/v7)
def _read_scipy(path: Path, *, key: str, ndim: int, expected_shape, slice_axis, rows) -> np.ndarray:
    import scipy.io

    try:
        data = scipy.io.loadmat(path, variable_names=[key])
    except Exception as exc:  # scipy raises ValueError/TypeError/zlib.error/OSError on damage
        raise DataFormatError(
            path, f"cannot read MAT file ({type(exc).__name__}: {exc}); truncated or corrupt?"
        ) from exc
    if key not in data:
        raise DataFormatError(path, f"variable '{key}' not found")
    arr = data[key]
    if not isinstance(arr, np.ndarray) or arr.dtype.kind not in "fiu":
        raise DataFormatError(
            path, f"'{key}' is not a real numeric array (dtype {getattr(arr, 'dtype', type(arr))})"
        )
    _check_shape(path, arr.shape, key=key, ndim=ndim, expected_shape=expected_shape)
    return _slice_rows(arr, slice_axis, rows).astype(np.float32, copy=False)


# ----------------------------------------------------------------------------- v5 fast path
def _locate_v5_variable(path: Path, key: str):
    """Find ``key`` among the top-level uncompressed elements of a Level-5 file.

    Returns ``(dims, dtype, data_offset, data_nbytes)`` or ``None`` when the variable is not a plain
    real numeric array in an uncompressed element (the scipy path then handles it or reports it).
    """
    size = path.stat().st_size
    with open(path, "rb") as fh:
        header = fh.read(_MAT_HEADER_BYTES)
        end = "<" if header[126:128] == b"IM" else ">"
        pos = _MAT_HEADER_BYTES
        while pos + 8 <= size:
            fh.seek(pos)
            dtype_code, nbytes = struct.unpack(end + "II", fh.read(8))
            if dtype_code == _MI_COMPRESSED:
                return None
            next_pos = pos + 8 + nbytes + (-nbytes % 8)
            if dtype_code == _MI_MATRIX and nbytes >= 40:
                sub = fh.read(min(nbytes, 256 + 64))
                parsed = _parse_matrix_header(sub, end)
                if parsed is not None and parsed[0] == key:
                    _, dims, klass, flags, rel_data, data_type, data_nbytes = parsed
                    if klass not in _NUMERIC_CLASSES or flags & _COMPLEX_FLAG or data_type not in _MI_DTYPES:
                        return None
                    dtype = np.dtype(end + _MI_DTYPES[data_type])
                    data_offset = pos + 8 + rel_data
                    count = int(np.prod(dims, dtype=np.int64))
                    if data_nbytes != count * dtype.itemsize:
                        raise DataFormatError(
                            path,
                            f"'{key}' payload is {data_nbytes} bytes, dims {tuple(dims)} "
                            f"need {count * dtype.itemsize}",
                        )
                    if data_offset + data_nbytes > size:
                        raise DataFormatError(
                            path,
                            f"truncated MAT file: '{key}' needs {data_offset + data_nbytes} "
                            f"bytes, the file has {size}",
                        )
                    return tuple(dims), dtype, data_offset, data_nbytes
            pos = next_pos
    return None


def _parse_matrix_header(buf: bytes, end: str):
    """Parse flags, dims, name and the real-part tag of a miMATRIX element body."""

    def tag(offset):
        if offset + 8 > len(buf):
            raise IndexError
        first, second = struct.unpack(end + "II", buf[offset : offset + 8])
        if first >> 16:  # small data element: size in the upper half, data in the next 4 bytes
            return first & 0xFFFF, first >> 16, offset + 4, offset + 8
        return first, second, offset + 8, offset + 8 + second + (-second % 8)

    try:
        _, _, flags_at, pos = tag(0)
        flags = struct.unpack(end + "I", buf[flags_at : flags_at + 4])[0]
        klass = flags & 0xFF
        _, dims_nbytes, dims_at, pos = tag(pos)
        dims = struct.unpack(end + f"{dims_nbytes // 4}i", buf[dims_at : dims_at + dims_nbytes])
        _, name_nbytes, name_at, pos = tag(pos)
        name = buf[name_at : name_at + name_nbytes].decode("ascii", "replace")
        if klass not in _NUMERIC_CLASSES:
            return name, dims, klass, flags, 0, 0, 0
        data_type, data_nbytes, data_at, _ = tag(pos)
    except (IndexError, struct.error):
        return None
    return name, dims, klass, flags, data_at, data_type, data_nbytes


def _read_v5_located(
    path: Path, located, *, key: str, ndim: int, expected_shape, slice_axis, rows, want_extrema: bool = False
):
    dims, dtype, offset, _ = located
    _check_shape(path, dims, key=key, ndim=ndim, expected_shape=expected_shape)
    # Column-major payload == a C-ordered array with the axes reversed.
    rev_shape = tuple(reversed(dims))
    out_rev_shape = list(rev_shape)
    if rows is not None:
        out_rev_shape[ndim - 1 - slice_axis] = rows[1] - rows[0]
    out = np.empty(out_rev_shape, dtype=np.float32)
    extrema = None
    if rows is None:
        mins, maxs = [], []
        flat = out.reshape(-1)
        chunk = max(1, _CHUNK_BYTES // dtype.itemsize)
        buf = np.empty(chunk, dtype=dtype)
        with open(path, "rb", buffering=0) as fh:
            fh.seek(offset)
            done = 0
            while done < flat.size:
                n = min(chunk, flat.size - done)
                view = buf[:n]
                got = fh.readinto(memoryview(view).cast("B"))
                if got != n * dtype.itemsize:
                    raise DataFormatError(path, f"truncated MAT file while reading '{key}'")
                part = flat[done : done + n]
                part[...] = view  # cast to float32 chunk by chunk
                if want_extrema:  # while the chunk is in cache
                    mins.append(part.min())
                    maxs.append(part.max())
                done += n
        if want_extrema and mins:
            extrema = (np.min(mins), np.max(maxs))  # np.min/np.max propagate NaN
    else:
        mm = np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=rev_shape)
        try:
            np.copyto(out, _slice_rows(mm, ndim - 1 - slice_axis, rows), casting="unsafe")
        finally:
            del mm
    return out.transpose(tuple(range(ndim - 1, -1, -1))), extrema


# ----------------------------------------------------------------------------- v7.3 (HDF5)
def _read_hdf5(path: Path, *, key: str, ndim: int, expected_shape, slice_axis, rows) -> np.ndarray:
    import h5py

    try:
        fh = h5py.File(path, "r")
    except OSError as exc:
        raise DataFormatError(
            path, f"cannot open MAT v7.3 (HDF5) file ({exc}); truncated or corrupt?"
        ) from exc
    with fh:
        if key not in fh:
            raise DataFormatError(path, f"variable '{key}' not found (v7.3 file holds {sorted(fh.keys())})")
        ds = fh[key]
        if not isinstance(ds, h5py.Dataset) or ds.dtype.kind not in "fiu":
            raise DataFormatError(path, f"'{key}' is not a real numeric array")
        stored = tuple(ds.shape)
        # MATLAB writes column-major: HDF5 shows the MATLAB shape reversed. An array written by a
        # non-MATLAB tool in C order shows the shape as is; the grid disambiguates.
        transposed = True
        if (
            expected_shape is not None
            and stored[::-1] != tuple(expected_shape)
            and stored == tuple(expected_shape)
        ):
            transposed = False
        shape = stored[::-1] if transposed else stored
        _check_shape(path, shape, key=key, ndim=ndim, expected_shape=expected_shape)
        index = [slice(None)] * ndim
        if rows is not None:
            axis = ndim - 1 - slice_axis if transposed else slice_axis
            index[axis] = slice(rows[0], rows[1])
        try:
            arr = ds.astype(np.float32)[tuple(index)]
        except OSError as exc:
            raise DataFormatError(path, f"cannot read '{key}' ({exc}); truncated file?") from exc
    return arr.transpose(tuple(range(ndim - 1, -1, -1))) if transposed else arr


def tensor_info(path: str | Path, *, key: str = TENSOR_KEY) -> dict:
    """Shape, stored dtype and MAT version of a tensor file without reading its values.

    Returns:
        ``{"mat_version": str, "shape": tuple (MATLAB axis order), "dtype": str}``.

    Raises:
        MissingDataError / DataFormatError as :func:`read_tensor`.
    """
    path = Path(path)
    version = tensor_mat_version(path)
    if version == "v7.3":
        import h5py

        try:
            with h5py.File(path, "r") as fh:
                if key not in fh:
                    raise DataFormatError(path, f"variable '{key}' not found")
                ds = fh[key]
                return {"mat_version": version, "shape": tuple(ds.shape[::-1]), "dtype": str(ds.dtype)}
        except OSError as exc:
            raise DataFormatError(path, f"cannot open MAT v7.3 (HDF5) file ({exc})") from exc
    if version == "v5":
        located = _locate_v5_variable(path, key)
        if located is not None:
            return {
                "mat_version": version,
                "shape": tuple(located[0]),
                "dtype": str(located[1].newbyteorder("=")),
            }
    import scipy.io

    try:
        entries = scipy.io.whosmat(path)
    except Exception as exc:
        raise DataFormatError(path, f"cannot read MAT file ({type(exc).__name__}: {exc})") from exc
    for name, shape, klass in entries:
        if name == key:
            dtype = {"double": "float64", "single": "float32"}.get(klass, klass)
            return {"mat_version": version, "shape": tuple(shape), "dtype": dtype}
    raise DataFormatError(path, f"variable '{key}' not found")


# ---------------------------------------------------------------------------------------------
# writing
# ---------------------------------------------------------------------------------------------
def write_tensor(
    path: str | Path, power: np.ndarray, *, mat_version: str = "v5", dtype=np.float32, key: str = TENSOR_KEY
) -> None:
    """Write a 4D tensor ``(D, R, E, A)`` as a MAT file (atomically).

    Args:
        power: ``(D, R, E, A)`` linear power.
        mat_version: ``"v5"`` (uncompressed), ``"v7"`` (zlib-compressed) or ``"v7.3"`` (HDF5 with the
            512-byte MATLAB header, column-major layout as MATLAB writes it).
        dtype: stored dtype (K-Radar stores float64; float32 halves the size).
    """
    power = np.asarray(power)
    if power.ndim != 4:
        raise ValueError(f"power must be 4-D (D, R, E, A), got shape {power.shape}")
    _write_array(path, power, key=key, mat_version=mat_version, dtype=dtype)


def write_cube(
    path: str | Path, cube_zyx: np.ndarray, *, mat_version: str = "v5", dtype=np.float32, key: str = CUBE_KEY
) -> None:
    """Write a ``(Z, Y, X)`` cube (z ascending, as :func:`read_cube` returns it); stored z-flipped like
    K-Radar's files."""
    cube_zyx = np.asarray(cube_zyx)
    if cube_zyx.ndim != 3:
        raise ValueError(f"cube must be 3-D (Z, Y, X), got shape {cube_zyx.shape}")
    _write_array(path, cube_zyx[::-1], key=key, mat_version=mat_version, dtype=dtype)


def _write_array(path, arr: np.ndarray, *, key: str, mat_version: str, dtype) -> None:
    if mat_version not in MAT_VERSIONS:
        raise ValueError(f"mat_version must be one of {MAT_VERSIONS}, got {mat_version!r}")
    dtype = np.dtype(dtype)
    if dtype.kind != "f":
        raise ValueError(f"dtype must be a float type, got {dtype}")
    arr = arr.astype(dtype, copy=False)
    path = Path(path)
    with atomic_path(path) as tmp:
        if mat_version == "v7.3":
            _write_hdf5_mat(tmp, arr, key=key)
        else:
            savemat_deterministic(tmp, {key: arr}, do_compression=(mat_version == "v7"))


# scipy writes the creation time into the 116-byte text header of a Level-5 MAT file; a fixed text
# makes the same data give the same bytes (the simulator's "same seed -> identical files").
_FIXED_MAT5_TEXT = b"MATLAB 5.0 MAT-file, Platform: denserradar, Created on: (fixed for reproducible files)"


def savemat_deterministic(path, mdict: dict, *, do_compression: bool = False) -> None:
    """``scipy.io.savemat`` (row vectors for 1-D) with a fixed header text instead of the time of writing."""
    import scipy.io

    scipy.io.savemat(path, mdict, do_compression=do_compression, oned_as="row")
    with open(path, "r+b") as fh:
        fh.write(_FIXED_MAT5_TEXT.ljust(116, b" ")[:116])


def _write_hdf5_mat(path: Path, arr: np.ndarray, *, key: str) -> None:
    import h5py

    matlab_class = {
        np.dtype(np.float64): "double",
        np.dtype(np.float32): "single",
        np.dtype(np.float16): "single",
    }[arr.dtype]
    if arr.dtype == np.float16:
        arr = arr.astype(np.float32)
    with h5py.File(path, "w", userblock_size=512, libver="earliest") as fh:
        ds = fh.create_dataset(key, data=np.ascontiguousarray(arr.T))  # column-major, as MATLAB stores it
        ds.attrs["MATLAB_class"] = np.bytes_(matlab_class)
    text = b"MATLAB 7.3 MAT-file, Platform: denserradar, Created on: (fixed) HDF5 schema 1.00 ."
    header = text.ljust(116, b" ") + b"\x00" * 8 + struct.pack("<H", 0x0200) + b"IM"
    with open(path, "r+b") as fh:
        fh.write(header.ljust(512, b"\x00"))
        fh.flush()
        os.fsync(fh.fileno())


__all__ = [
    "CUBE_KEY",
    "MAT_VERSIONS",
    "TENSOR_KEY",
    "read_cube",
    "read_tensor",
    "tensor_info",
    "tensor_mat_version",
    "write_cube",
    "write_tensor",
]
