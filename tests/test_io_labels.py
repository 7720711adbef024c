"""Label files of every version, header forms, CRLF / glued headers / '#' lines, track chains, and
malformed files."""

from __future__ import annotations

import numpy as np
import pytest

from denserradar.errors import DataFormatError, MissingDataError
from denserradar.io.labels import (
    chain_track_ids,
    format_labels,
    parse_label_header,
    read_labels,
    resolve_track_chains,
    write_labels,
)
from denserradar.io.types import Box3D, Labels

NEW_HEADER = (
    "* idx(tesseract_os2-64_cam-front_os1-128_cam-lrr)=00857_00834_02499_00830_02501, timestamp=1630000123.25"
)
OLD_HEADER = (
    "* radar idx: 00857, lidar idx: 00834, camera idx: 02499, time: 1630000123.25, prev lidar idx: -1, "
    "sequence: 9"
)


def write(tmp_path, text, name="00857_00834.txt", newline="\n"):
    path = tmp_path / name
    path.write_bytes(text.replace("\n", newline).encode())
    return path


def check_sedan(box, track_id):
    """The box of ``*, ..., Sedan, 3.8, 5.535, -1.0, -93.1155, 2.112, 1.0347, 0.95``."""
    assert box.track_id == track_id and box.class_name == "Sedan"
    np.testing.assert_allclose(box.center, [3.8, 5.535, -1.0])
    np.testing.assert_allclose(box.heading_rad, np.deg2rad(-93.1155))
    np.testing.assert_allclose(box.size, [4.224, 2.0694, 1.9])  # half sizes doubled


# ------------------------------------------------------------------------------ hand-written files
def test_v20_new_header(tmp_path):
    path = write(
        tmp_path,
        NEW_HEADER + "\n*, 4, Sedan, 3.8, 5.535, -1.0, -93.1155, 2.112, 1.0347, 0.95\n"
        "*, 9, Bus or Truck, 20.0, -3.5, 0.2, 180.4, 6.0, 1.25, 1.5\n",
    )
    labels = read_labels(path, sequence="9")
    assert (labels.sequence, labels.radar_index, labels.lidar_index) == ("9", 857, 834)
    assert labels.version == "v2.0" and not labels.provisional_ids
    assert labels.timestamp == pytest.approx(1630000123.25)
    check_sedan(labels.boxes[0], 4)
    assert labels.boxes[1].class_name == "Bus or Truck"
    assert labels.boxes[1].heading_rad == pytest.approx(np.deg2rad(180.4))  # not wrapped
    np.testing.assert_array_equal(labels.track_ids, [4, 9])


def test_v10_eleven_fields_old_header_crlf_no_final_newline(tmp_path):
    text = (
        OLD_HEADER + "\n*, 0, -1, Sedan, 3.8, 5.535, -1.0, -93.1155, 2.112, 1.0347, 0.95\n"
        "# 2D box, skipped: 10, 20, 30, 40\n*, 1, 3, Pedestrian, 1, 2, 0, 0, 0.3, 0.3, 0.9"
    )
    labels = read_labels(write(tmp_path, text, newline="\r\n"))
    assert labels.version == "v1.0" and labels.provisional_ids
    assert (labels.radar_index, labels.lidar_index) == (857, 834)
    check_sedan(labels.boxes[0], 0)
    assert [b.prev_index for b in labels.boxes] == [-1, 3]
    assert labels.boxes[1].class_name == "Pedestrian"


def test_v10_ten_fields_and_v11_need_the_version(tmp_path):
    path = write(tmp_path, NEW_HEADER + "\n*, 2, Sedan, 3.8, 5.535, -1.0, -93.1155, 2.112, 1.0347, 0.95\n")
    for version in ("v1.0", "v1.1"):
        labels = read_labels(path, version=version)
        assert labels.version == version and labels.provisional_ids
        assert labels.boxes[0].prev_index is None
        check_sedan(labels.boxes[0], 2)
    assert read_labels(path).version == "v2.0"  # auto-detection cannot tell them apart


def test_v21_visibility(tmp_path):
    path = write(
        tmp_path,
        NEW_HEADER + "\n*, R, 4, Sedan, 3.8, 5.535, -1.0, -93.1155, 2.112, 1.0347, 0.95\n"
        "*, L1, 5, Bicycle, 1, 1, 0, 0, 0.5, 0.2, 0.6\n",
    )
    labels = read_labels(path)
    assert labels.version == "v2.1"
    check_sedan(labels.boxes[0], 4)
    assert [b.visibility for b in labels.boxes] == ["R", "L1"]


def test_glued_header_and_hash_lines(tmp_path):
    glued = NEW_HEADER + "*, 4, Sedan, 3.8, 5.535, -1.0, -93.1155, 2.112, 1.0347, 0.95\n# 1, 2, 3\n"
    labels = read_labels(write(tmp_path, glued))
    assert len(labels) == 1 and labels.timestamp == pytest.approx(1630000123.25)
    check_sedan(labels.boxes[0], 4)


def test_header_only_and_indices_from_header(tmp_path):
    labels = read_labels(write(tmp_path, NEW_HEADER, name="frame.txt"))
    assert (labels.radar_index, labels.lidar_index, len(labels)) == (857, 834, 0)
    assert parse_label_header(OLD_HEADER) == {
        "radar_index": 857,
        "lidar_index": 834,
        "prev_lidar_index": -1,
        "sequence": 9,
        "timestamp": pytest.approx(1630000123.25),
    }


# ------------------------------------------------------------------------------ round trips
def sample_labels(**kw) -> Labels:
    boxes = [
        Box3D(3, "Sedan", [10.5, -2.25, 0.1], 0.3, [4.5, 1.9, 1.6], visibility="R"),
        Box3D(8, "Bus or Truck", [30, 4, 1], -2.9, [12, 2.5, 3.4], visibility="L"),
        Box3D(11, "Pedestrian Group", [5, 5, 0], 3.2, [1.2, 1.1, 1.8], visibility="L1"),
    ]
    return Labels("1", 120, 118, boxes, timestamp=17.125, **kw)


@pytest.mark.parametrize("version", ["v1.0", "v1.1", "v2.0", "v2.1"])
@pytest.mark.parametrize("header_form", ["new", "old"])
@pytest.mark.parametrize("newline", ["\n", "\r\n"])
def test_round_trip_every_version(tmp_path, version, header_form, newline):
    labels = sample_labels()
    path = tmp_path / "00120_00118.txt"
    path.write_bytes(
        format_labels(labels, version=version, header_form=header_form, newline=newline).encode()
    )
    back = read_labels(path, sequence="1", version=version if version == "v1.1" else None)
    assert back.version == version
    assert (back.radar_index, back.lidar_index, back.timestamp) == (120, 118, 17.125)
    for a, b in zip(labels.boxes, back.boxes):
        assert (a.track_id, a.class_name) == (b.track_id, b.class_name)
        np.testing.assert_allclose(b.center, a.center, rtol=0, atol=0)
        np.testing.assert_allclose(b.size, a.size, rtol=1e-15)
        assert b.heading_rad == pytest.approx(a.heading_rad, abs=1e-12)
        if version == "v2.1":
            assert b.visibility == a.visibility


def test_write_labels_v20_refuses_provisional_ids(tmp_path):
    write_labels(tmp_path / "00120_00118.txt", sample_labels())
    assert read_labels(tmp_path / "00120_00118.txt").version == "v2.0"
    with pytest.raises(ValueError, match="provisional"):
        write_labels(tmp_path / "x.txt", sample_labels(provisional_ids=True))


# ------------------------------------------------------------------------------ track chains
def frame(idx, boxes):
    """boxes: (idx_obj, idx_prev) pairs."""
    return Labels(
        "1",
        idx,
        idx,
        [Box3D(o, "Sedan", [0, 0, 0], 0.0, [1, 1, 1], prev_index=p) for o, p in boxes],
        version="v1.0",
        provisional_ids=True,
    )


def test_resolve_chains_hand_case():
    frames = [
        frame(1, [(0, -1), (1, -1)]),
        frame(2, [(0, 1), (1, -1), (2, 0)]),  # obj 1 of frame 1 is now 0; a newcomer; obj 0 is now 2
        frame(3, [(0, 2), (1, 7)]),
    ]  # idx_prev 7 dangles -> new track
    out = resolve_track_chains(frames)
    assert [list(f.track_ids) for f in out] == [[0, 1], [1, 2, 0], [0, 3]]
    assert not any(f.provisional_ids for f in out)
    assert frames[1].boxes[0].track_id == 0  # inputs untouched


def naive_resolve(frames):
    """Reference: union-find over (frame, idx_obj) nodes linked by idx_prev, ids by first appearance."""
    parent = {}

    def find(n):
        while parent[n] != n:
            n = parent[n]
        return n

    for fi, f in enumerate(frames):
        for b in f.boxes:
            parent[(fi, b.track_id)] = (fi, b.track_id)
    for fi, f in enumerate(frames):
        for b in f.boxes:
            if fi > 0 and b.prev_index is not None and b.prev_index >= 0 and (fi - 1, b.prev_index) in parent:
                parent[find((fi, b.track_id))] = find((fi - 1, b.prev_index))
    ids, out = {}, []
    for fi, f in enumerate(frames):
        row = []
        for b in f.boxes:
            root = find((fi, b.track_id))
            ids.setdefault(root, len(ids))
            row.append(ids[root])
        out.append(row)
    return out


def random_tracks(rng, n_frames=30):
    """Frames of Labels with stable ids: tracks that start and end at random."""
    alive, next_id, frames = [], 0, []
    for i in range(n_frames):
        alive = [t for t in alive if rng.random() > 0.15]
        for _ in range(rng.poisson(1.0)):
            alive.append(next_id)
            next_id += 1
        order = list(rng.permutation(alive)) if alive else []
        frames.append(
            Labels("1", i + 1, i + 1, [Box3D(int(t), "Sedan", [t, 0, 0], 0.0, [1, 1, 1]) for t in order])
        )
    return frames


def test_resolve_matches_naive_reference_and_inverts_chaining():
    rng = np.random.default_rng(8)
    for _ in range(20):
        truth = random_tracks(rng)
        chained = chain_track_ids(truth)
        resolved = resolve_track_chains(chained)
        assert [list(f.track_ids) for f in resolved] == naive_resolve(chained)
        # Property: the same partition of boxes into tracks as the truth (ids may be renumbered).
        mapping = {}
        for t, r in zip(truth, resolved):
            for a, b in zip(t.track_ids, r.track_ids):
                assert mapping.setdefault(int(a), int(b)) == int(b)
        assert len(set(mapping.values())) == len(mapping)


def test_resolve_ten_field_variant_and_mixed_versions():
    f1 = Labels("1", 1, 1, [Box3D(5, "Sedan", [0, 0, 0], 0, [1, 1, 1])], version="v1.0", provisional_ids=True)
    f2 = Labels("1", 2, 2, [Box3D(5, "Sedan", [0, 0, 0], 0, [1, 1, 1])], version="v1.0", provisional_ids=True)
    v2 = Labels("1", 3, 3, [Box3D(42, "Sedan", [0, 0, 0], 0, [1, 1, 1])])
    out = resolve_track_chains([f1, f2, v2])
    assert [list(f.track_ids) for f in out] == [[0], [0], [42]]
    assert out[2] is v2


# ------------------------------------------------------------------------------ malformed
@pytest.mark.parametrize(
    "line, problem",
    [
        ("*, 4, Sedan, 3.8, 5.535, -1.0, -93.1", "7 comma-separated fields, expected 10 or 11"),
        ("*, 4, Sedan, 3.8, abc, -1.0, -93.1155, 2.112, 1.0347, 0.95", "non-numeric"),
        ("*, X, 4, Sedan, 3.8, 5.5, -1.0, -93.1155, 2.112, 1.0347, 0.95", "visibility flag 'X'"),
        ("*, 4.5, Sedan, 3.8, 5.5, -1.0, -93.1155, 2.112, 1.0347, 0.95", "object id '4.5'"),
        ("*, 4, 7, 3.8, 5.5, -1.0, -93.1155, 2.112, 1.0347, 0.95", "class name missing"),
        ("*, 4, Sedan, 3.8, 5.5, -1.0, -93.1155, -2.112, 1.0347, 0.95", "negative box size"),
        ("*, 4, Sedan, 3.8, 5.5, nan, -93.1155, 2.112, 1.0347, 0.95", "non-finite"),
        ("4, Sedan, 3.8, 5.5, -1.0, -93.1155, 2.112, 1.0347, 0.95", "expected '\\*' or '#'"),
    ],
)
def test_malformed_lines(tmp_path, line, problem):
    path = write(tmp_path, NEW_HEADER + "\n" + line + "\n")
    with pytest.raises(DataFormatError, match=f"00857_00834.txt: line 2: .*{problem}"):
        read_labels(path)


def test_malformed_files(tmp_path):
    with pytest.raises(MissingDataError, match="00001_00001.txt"):
        read_labels(tmp_path / "00001_00001.txt")
    with pytest.raises(DataFormatError, match="contradict the file name"):
        read_labels(write(tmp_path, NEW_HEADER + "\n", name="00858_00834.txt"))
    with pytest.raises(DataFormatError, match="no radar/LiDAR indices"):
        read_labels(write(tmp_path, "* idx(x)=5, timestamp=1\n*, 4, Sedan, 3.8, 5.5, -1.0, -93.1, 2.1, 1.0, 0.9\n",
                          name="x.txt"))
    mixed = (
        NEW_HEADER + "\n*, 4, Sedan, 3.8, 5.5, -1.0, -93.1, 2.1, 1.0, 0.9\n"
        "*, R, 4, Sedan, 3.8, 5.5, -1.0, -93.1, 2.1, 1.0, 0.9\n"
    )
    with pytest.raises(DataFormatError, match="mix label versions"):
        read_labels(write(tmp_path, mixed))
    with pytest.raises(DataFormatError, match="unrecognised header"):
        read_labels(write(tmp_path, "* idx(tesseract)=, foo\n"))
    with pytest.raises(ValueError, match="version"):
        read_labels(write(tmp_path, NEW_HEADER), version="v3")


@pytest.mark.parametrize("text, problem", [
    ("", "empty label file"),
    ("\r\n  \n", "empty label file"),
    ("*, 4, Sedan, 3.8, 5.5, -1.0, -93.1, 2.1, 1.0, 0.9\n", "no header line"),
    ("# a 2D box only\n", "empty label file"),
])
def test_empty_or_headerless_files_are_errors_naming_the_file(tmp_path, text, problem):
    # read as "no objects", such a file would make GT stitch every mover as static
    path = write(tmp_path, text, name="00857_00834.txt")
    with pytest.raises(DataFormatError, match=problem) as exc:
        read_labels(path)
    assert str(path) in str(exc.value) and "\n" not in str(exc.value)
    # a header and no objects is a frame with nobody in view
    assert len(read_labels(write(tmp_path, NEW_HEADER + "\n", name="00857_00834.txt"))) == 0
