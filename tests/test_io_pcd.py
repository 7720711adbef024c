"""PCD reading/writing: a hand-written file, round trips (ascii, binary), binary_compressed, pypcd4 as an
independent reference, origin dropping, and every bad-input case."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from denserradar.errors import DataFormatError, MissingDataError
from denserradar.io.pcd import read_pcd, write_pcd
from denserradar.io.types import LIDAR_FIELDS

KRADAR_LIKE_HEADER = """# .PCD v0.7 - Point Cloud Data file format
VERSION 0.7
FIELDS x y z intensity t reflectivity ring ambient range
SIZE 4 4 4 4 4 2 1 2 4
TYPE F F F F U U U U U
COUNT 1 1 1 1 1 1 1 1 1
WIDTH {n}
HEIGHT 1
VIEWPOINT 0 0 0 1 0 0 0
POINTS {n}
DATA ascii
"""


def random_points(n=50, seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pts = rng.normal(0, 20, size=(n, 9)).astype(np.float32)
    pts[:, 6] = rng.integers(0, 64, n)  # ring
    return pts


def test_hand_written_ascii_file_with_origin_points(tmp_path):
    body = (
        "1.5 -2.25 0.5 10 100 7 3 12 1500\n"
        "0 0 0 0 0 0 0 0 0\n"  # no return: dropped
        "0.005 -0.01 3.0 1 2 3 4 5 6\n"  # |x|,|y| <= 0.01: dropped (like the devkit)
        "0.02 0 1 1 2 3 4 5 6"
    )  # no final newline; |x| > 0.01: kept
    path = tmp_path / "os2-64_00001.pcd"
    path.write_text(KRADAR_LIKE_HEADER.format(n=4) + body)
    scan = read_pcd(path)
    assert scan.fields == LIDAR_FIELDS
    expected = np.array(
        [[1.5, -2.25, 0.5, 10, 100, 7, 3, 12, 1500], [0.02, 0, 1, 1, 2, 3, 4, 5, 6]], np.float32
    )
    np.testing.assert_array_equal(scan.points, expected)
    np.testing.assert_array_equal(scan.field("ring"), [3, 4])
    assert len(read_pcd(path, drop_origin=False)) == 4


@pytest.mark.parametrize("binary", [False, True])
def test_round_trip(tmp_path, binary):
    pts = random_points()
    path = tmp_path / "scan.pcd"
    write_pcd(path, pts, binary=binary)
    scan = read_pcd(path)
    assert scan.points.dtype == np.float32
    np.testing.assert_array_equal(scan.points, pts)  # 9 significant digits round-trip float32 exactly


def test_round_trip_custom_fields_and_empty(tmp_path):
    pts = random_points(10)[:, :4]
    write_pcd(tmp_path / "a.pcd", pts, ("x", "y", "z", "power"))
    scan = read_pcd(tmp_path / "a.pcd")
    assert scan.fields == ("x", "y", "z", "power")
    np.testing.assert_array_equal(scan.points, pts)
    for binary in (False, True):
        write_pcd(tmp_path / "e.pcd", np.zeros((0, 3)), ("x", "y", "z"), binary=binary)
        assert len(read_pcd(tmp_path / "e.pcd")) == 0


@pytest.mark.parametrize("binary", [False, True])
def test_pypcd4_reads_our_files_identically(tmp_path, binary):
    """pypcd4 is an independent implementation of the format: it must see the same numbers."""
    pypcd4 = pytest.importorskip("pypcd4")
    pts = random_points(30, seed=5)
    path = tmp_path / "ref.pcd"
    write_pcd(path, pts, binary=binary)
    ref = pypcd4.PointCloud.from_path(str(path))
    assert tuple(ref.fields) == LIDAR_FIELDS
    np.testing.assert_array_equal(ref.numpy().astype(np.float32), pts)


def write_binary_compressed(path, columns, types, sizes, names, *, truncate=0):
    """Hand-built binary_compressed PCD: size words, then LZF of the column-major field blocks."""
    lzf = pytest.importorskip("lzf")
    raw = b"".join(np.ascontiguousarray(c).tobytes() for c in columns)
    packed = lzf.compress(raw, len(raw) + 64)
    n = len(columns[0])
    header = (
        f"VERSION 0.7\nFIELDS {' '.join(names)}\nSIZE {' '.join(map(str, sizes))}\n"
        f"TYPE {' '.join(types)}\nCOUNT {' '.join(['1'] * len(names))}\nWIDTH {n}\nHEIGHT 1\n"
        f"POINTS {n}\nDATA binary_compressed\n"
    )
    blob = header.encode() + struct.pack("<II", len(packed), len(raw)) + packed
    path.write_bytes(blob[: len(blob) - truncate])


def test_binary_compressed_and_mixed_types(tmp_path):
    rng = np.random.default_rng(6)
    n = 40
    xyz = rng.normal(0, 10, (n, 3)).astype(np.float32)
    ring = rng.integers(0, 64, n).astype(np.uint16)
    write_binary_compressed(
        tmp_path / "bc.pcd",
        [xyz[:, 0], xyz[:, 1], xyz[:, 2], ring],
        "FFFU",
        (4, 4, 4, 2),
        ("x", "y", "z", "ring"),
    )
    scan = read_pcd(tmp_path / "bc.pcd")
    assert scan.fields == ("x", "y", "z", "ring")
    np.testing.assert_array_equal(scan.xyz, xyz)
    np.testing.assert_array_equal(scan.field("ring"), ring.astype(np.float32))


def test_we_read_pypcd4_files_with_mixed_types(tmp_path):
    pypcd4 = pytest.importorskip("pypcd4")
    rng = np.random.default_rng(7)
    n = 40
    xyz = rng.normal(0, 10, (n, 3)).astype(np.float32)
    ring = rng.integers(0, 64, n).astype(np.uint16)
    cloud = pypcd4.PointCloud.from_points(
        [xyz[:, 0], xyz[:, 1], xyz[:, 2], ring],
        ("x", "y", "z", "ring"),
        (np.float32, np.float32, np.float32, np.uint16),
    )
    for kind in (pypcd4.Encoding.BINARY, pypcd4.Encoding.ASCII):
        path = tmp_path / f"{kind.value}.pcd"
        cloud.save(str(path), encoding=kind)
        scan = read_pcd(path)
        assert scan.fields == ("x", "y", "z", "ring")
        np.testing.assert_array_equal(scan.xyz, xyz)
        np.testing.assert_array_equal(scan.field("ring"), ring.astype(np.float32))


def test_count_and_padding_fields_binary(tmp_path):
    header = (
        "VERSION 0.7\nFIELDS x y z normal _\nSIZE 4 4 4 4 1\nTYPE F F F F U\nCOUNT 1 1 1 2 1\n"
        "WIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA binary\n"
    )
    rows = [(1.0, 2.0, 3.0, 0.5, -0.5, 9), (4.0, 5.0, 6.0, 1.5, -1.5, 9)]
    body = b"".join(struct.pack("<5fB", *r) for r in rows)
    (tmp_path / "c.pcd").write_bytes(header.encode() + body)
    scan = read_pcd(tmp_path / "c.pcd")
    assert scan.fields == ("x", "y", "z", "normal_0", "normal_1")  # '_' padding dropped
    np.testing.assert_array_equal(scan.points, np.array(rows, np.float32)[:, :5])


def test_nonfinite_xyz_dropped(tmp_path):
    pts = random_points(5)
    pts[2, 0] = np.nan
    write_pcd(tmp_path / "n.pcd", pts, binary=True)
    assert len(read_pcd(tmp_path / "n.pcd")) == 4


# ------------------------------------------------------------------------------ bad input
def test_missing_and_empty(tmp_path):
    with pytest.raises(MissingDataError, match="none.pcd"):
        read_pcd(tmp_path / "none.pcd")
    (tmp_path / "empty.pcd").write_text("")
    with pytest.raises(DataFormatError, match="empty.pcd: empty PCD file"):
        read_pcd(tmp_path / "empty.pcd")


@pytest.mark.parametrize(
    "text, problem",
    [
        ("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 1\n", "no DATA line"),
        ("VERSION 0.7\nFIELDS x y z\nhello world\nDATA ascii\n1 2 3\n", "garbled PCD header"),
        (
            "VERSION 0.7\nFIELDS y x z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 1\nDATA ascii\n1 2 3\n",
            "must start with x y z",
        ),
        (
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 1\nDATA ascii\n1 2 3\n",
            "3 FIELDS but 2 SIZE",
        ),
        (
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 3\nDATA ascii\n"
            "1 2 3\n4 5 6\n",
            "holds 6 values, header says 3 points",
        ),
        (
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 2\nDATA ascii\n"
            "1 2 3\n4 oops 6\n",
            "non-numeric value",
        ),
        (
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 1\nDATA xml\n1 2 3\n",
            "DATA kind",
        ),
        (
            "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 3\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 1\nDATA ascii\n1 2 3\n",
            "SIZE 3",
        ),
        ("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nDATA ascii\n1 2 3\n", "POINTS"),
    ],
)
def test_garbled_ascii(tmp_path, text, problem):
    path = tmp_path / "bad.pcd"
    path.write_text(text)
    with pytest.raises(DataFormatError, match=f"bad.pcd: .*{problem}"):
        read_pcd(path)


def test_truncated_binary(tmp_path):
    path = tmp_path / "tb.pcd"
    write_pcd(path, random_points(20), binary=True)
    raw = path.read_bytes()
    path.write_bytes(raw[:-10])
    with pytest.raises(DataFormatError, match="tb.pcd: truncated binary PCD"):
        read_pcd(path)


def test_truncated_binary_compressed(tmp_path):
    xyz = np.random.default_rng(0).random((50, 3)).astype(np.float32)
    path = tmp_path / "bc.pcd"
    write_binary_compressed(path, list(xyz.T), "FFF", (4, 4, 4), ("x", "y", "z"), truncate=20)
    with pytest.raises(DataFormatError, match="bc.pcd: truncated binary_compressed"):
        read_pcd(path)


def test_write_validates(tmp_path):
    with pytest.raises(ValueError, match="fields"):
        write_pcd(tmp_path / "a.pcd", np.zeros((3, 4)))
    with pytest.raises(ValueError, match="x, y, z"):
        write_pcd(tmp_path / "a.pcd", np.zeros((3, 3)), ("a", "b", "c"))


def test_points_are_writeable(tmp_path):
    write_pcd(tmp_path / "w.pcd", random_points(5), binary=True)
    scan = read_pcd(tmp_path / "w.pcd")
    scan.points[0, 0] = 1.0  # must not raise (no read-only view of the file bytes)


def test_crlf_tabs_trailing_blanks_and_blank_lines(tmp_path):
    header = (
        "VERSION 0.7\r\nFIELDS x y z i\r\nSIZE 4 4 4 4\r\nTYPE F F F F\r\nCOUNT 1 1 1 1\r\nWIDTH 2\r\n"
        "HEIGHT 1\r\nPOINTS 2\r\nDATA ascii\r\n"
    )
    (tmp_path / "crlf.pcd").write_bytes((header + "1 2 3 4 \r\n5\t6 7 8\r\n\r\n").encode())
    np.testing.assert_array_equal(read_pcd(tmp_path / "crlf.pcd").points, [[1, 2, 3, 4], [5, 6, 7, 8]])


def test_ascii_rows_are_savetxt_byte_for_byte():
    """The block formatter writes exactly numpy's savetxt text (the naive reference), specials included."""
    import io

    from denserradar.io import pcd

    rng = np.random.default_rng(0)
    pts = (rng.normal(size=(2 * pcd.ASCII_BLOCK_ROWS + 5, 4)) * rng.choice([1e-3, 1.0, 1e6], (1, 4))).astype(np.float32)
    pts[3, 1], pts[4, 2], pts[5, 0] = np.nan, np.inf, -0.0
    ref = io.StringIO()
    np.savetxt(ref, pts.astype(np.float64), fmt="%.9g", delimiter=" ")
    assert pcd._ascii_rows(pts) == ref.getvalue()
    assert pcd._ascii_rows(np.array([[1.5, -2.0, 0.1]], np.float32)) == "1.5 -2 0.100000001\n"  # hand case
