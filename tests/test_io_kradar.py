"""The K-Radar layout: writer → reader round trips, discovery and index mapping, calibration, split /
description / time files, missing data, and ``denserradar info`` on good and broken datasets."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from denserradar.errors import DataFormatError, MissingDataError
from denserradar.geometry.grid import RadarGrid
from denserradar.io.calib import read_calibration, write_calibration
from denserradar.io.kradar import (
    KRadarSequence,
    KRadarWriter,
    natural_key,
    open_dataset,
    read_description,
    read_split_file,
    read_time_info,
)
from denserradar.io.labels import chain_track_ids
from denserradar.io.types import Box3D, Calibration, Labels, LidarScan, RadarFrame


def tiny_grid() -> RadarGrid:
    return RadarGrid.uniform(
        n_range=6,
        range_step_m=0.5,
        n_elevation=4,
        elevation_step_deg=2.0,
        n_azimuth=5,
        azimuth_step_deg=3.0,
        n_doppler=3,
        doppler_step_mps=0.2,
    )


def make_sequence(
    root,
    name="1",
    *,
    frame_diff=2,
    radar_indices=(5, 6, 7),
    mat_version="v5",
    lidar_binary=False,
    label_version="v2.0",
    seed=0,
):
    """Write a small sequence; returns (writer, {radar_index: power}, {lidar_index: points}, [Labels])."""
    grid = tiny_grid()
    rng = np.random.default_rng(seed)
    calib = Calibration(frame_diff=frame_diff, dx=-2.54, dy=0.3, z_offset=0.7)
    writer = KRadarWriter(
        root,
        name,
        grid=grid,
        calibration=calib,
        description="urban,night,rain",
        mat_version=mat_version,
        lidar_binary=lidar_binary,
    )
    powers, scans, labels = {}, {}, []
    for i, r in enumerate(radar_indices):
        powers[r] = rng.exponential(1.0, grid.shape).astype(np.float32)
        writer.write_radar(RadarFrame(powers[r], grid, name, r))
        lidar_index = r - frame_diff
        scans[lidar_index] = (rng.normal(0, 5, (20, 9)) + 1).astype(np.float32)
        writer.write_lidar(LidarScan(scans[lidar_index], sequence=name, lidar_index=lidar_index))
        boxes = [Box3D(10, "Sedan", [5.0 + i, 1, 0], 0.1, [4, 2, 1.5])]
        if i != 1:
            boxes.append(Box3D(20, "Pedestrian", [3, -1, 0], 0.0, [0.6, 0.6, 1.7]))
        labels.append(Labels(name, r, lidar_index, boxes, timestamp=100.0 + i))
    to_write = chain_track_ids(labels) if label_version == "v1.0" else labels
    for lab in to_write:
        writer.write_labels(lab, version=label_version)
    return writer, powers, scans, labels


@pytest.mark.parametrize("mat_version, lidar_binary", [("v5", False), ("v7", True), ("v7.3", False)])
def test_writer_reader_round_trip(tmp_path, mat_version, lidar_binary):
    _, powers, scans, _ = make_sequence(tmp_path, mat_version=mat_version, lidar_binary=lidar_binary)
    (seq,) = open_dataset(tmp_path)
    assert seq.name == "1" and seq.grid == tiny_grid()
    assert seq.radar_indices() == [5, 6, 7] and seq.lidar_indices() == [3, 4, 5]
    assert seq.labelled_radar_indices() == [5, 6, 7]
    assert seq.description == {"road": "urban", "time": "night", "weather": "rain"}
    assert seq.calibration == Calibration(frame_diff=2, dx=-2.54, dy=0.3, z_offset=0.7)
    for r, power in powers.items():
        frame = seq.read_radar(r)
        assert frame.key.stem == f"{r:05d}" and frame.sequence == "1"
        np.testing.assert_array_equal(frame.power, power)
        crop = seq.read_radar(r, elevation_rows=(1, 3))
        assert crop.grid == tiny_grid().crop_elevation(1, 3) and crop.elevation_rows == (1, 3)
        np.testing.assert_array_equal(crop.power, power[:, :, 1:3])
        scan = seq.read_lidar_for_radar(r)
        assert scan.lidar_index == r - 2
        np.testing.assert_array_equal(scan.points, scans[r - 2])
        lab = seq.read_labels(r)
        assert lab.lidar_index == r - 2 and not lab.provisional_ids
    assert [list(seq.read_labels(r).track_ids) for r in (5, 6, 7)] == [[10, 20], [10], [10, 20]]


def test_v10_chains_resolved_across_the_sequence(tmp_path):
    make_sequence(tmp_path, label_version="v1.0")
    seq = open_dataset(tmp_path / "1")[0]
    ids = [list(seq.read_labels(r).track_ids) for r in (5, 6, 7)]
    # Sedan continues through all frames; the pedestrian disappears in frame 6, so frame 7 starts a new track.
    assert ids == [[0, 1], [0], [0, 2]]
    assert {lab.version for lab in seq.all_labels().values()} == {"v1.0"}


def test_cube_and_time_info(tmp_path):
    writer, *_ = make_sequence(tmp_path)
    cube = np.random.default_rng(1).random((3, 4, 5)).astype(np.float32)
    writer.write_cube(5, cube)
    writer.write_time_info("os2-64", [(3, 1.5), (4, 1.6)])
    seq = writer.reader()
    assert seq.cube_indices() == [5]
    np.testing.assert_array_equal(seq.read_cube(5), cube)
    assert seq.read_time_info("os2-64") == {3: 1.5, 4: 1.6}
    assert (tmp_path / "1" / "time_info" / "os2-64.txt").read_text().splitlines()[
        0
    ] == "os2-64_00003.pcd, 1.5"


def test_discovery_natural_order_and_filter(tmp_path):
    for name in ("10", "2", "1"):
        make_sequence(tmp_path, name, radar_indices=(5,))
    (tmp_path / "notes").mkdir()  # not a sequence: ignored
    assert [s.name for s in open_dataset(tmp_path)] == ["1", "2", "10"]
    assert [s.name for s in open_dataset(tmp_path, sequences=["10", "1"])] == ["10", "1"]
    with pytest.raises(MissingDataError, match="sequences \\['7'\\] not found"):
        open_dataset(tmp_path, sequences=["7"])
    with pytest.raises(MissingDataError, match="no K-Radar sequence folders"):
        open_dataset(tmp_path / "notes")
    assert sorted(["a10", "a2", "b1", "a1"], key=natural_key) == ["a1", "a2", "a10", "b1"]
    # The grid files written in the root are found from every sequence; z_offset reaches calibration.
    assert open_dataset(tmp_path, z_offset=1.25)[0].calibration.z_offset == 1.25


def test_lidar_index_falls_back_to_frame_diff(tmp_path):
    make_sequence(tmp_path, frame_diff=-1, radar_indices=(5,))
    seq = open_dataset(tmp_path)[0]
    assert seq.lidar_index_for(5) == 6  # from the label file name
    assert seq.lidar_index_for(9) == 10  # no label: radar - frame_diff
    assert seq.label_path(9).name == "00009_00010.txt"


def test_writer_refuses_a_different_grid_and_bad_frames(tmp_path):
    make_sequence(tmp_path, radar_indices=(5,))
    with pytest.raises(ValueError, match="different grid"):
        KRadarWriter(tmp_path, "2", grid=RadarGrid.mini(), calibration=Calibration())
    writer = KRadarWriter(tmp_path, "3", grid=tiny_grid(), calibration=Calibration())
    cropped = tiny_grid().crop_elevation(0, 2)
    with pytest.raises(ValueError, match="grid"):
        writer.write_radar(
            RadarFrame(np.ones(cropped.shape, np.float32), cropped, "3", 1, elevation_rows=(0, 2))
        )
    with pytest.raises(ValueError, match="description"):
        KRadarWriter(tmp_path, "4", grid=tiny_grid(), calibration=Calibration(), description="urban")


def test_missing_frames_and_files_name_the_path(tmp_path):
    make_sequence(tmp_path, radar_indices=(5,))
    seq = open_dataset(tmp_path)[0]
    with pytest.raises(MissingDataError, match="tesseract_00009.mat"):
        seq.read_radar(9)
    with pytest.raises(MissingDataError, match="os2-64_00042.pcd"):
        seq.read_lidar(42)
    with pytest.raises(MissingDataError, match="no label file for radar index 00009"):
        seq.read_labels(9)
    (tmp_path / "1" / "info_calib" / "calib_radar_lidar.txt").unlink()
    (tmp_path / "1" / "description.txt").unlink()
    seq = open_dataset(tmp_path)[0]
    with pytest.raises(MissingDataError, match="calib_radar_lidar.txt"):
        _ = seq.calibration
    with pytest.raises(MissingDataError, match="description.txt"):
        _ = seq.description
    with pytest.raises(MissingDataError, match="nowhere"):
        open_dataset(tmp_path / "nowhere")
    with pytest.raises(MissingDataError):
        KRadarSequence(tmp_path / "nowhere")


def test_bad_label_file_is_skipped_and_reported(tmp_path):
    make_sequence(tmp_path)
    (tmp_path / "1" / "info_label" / "00006_00004.txt").write_text("* idx(x)=00006_00004\n*, 1, 2\n")
    seq = open_dataset(tmp_path)[0]
    assert sorted(seq.all_labels()) == [5, 7]
    assert list(seq.label_problems) == [6]
    with pytest.raises(DataFormatError, match="00006_00004.txt: line 2"):
        seq.read_labels(6)
    with pytest.raises(DataFormatError, match="00006_00004.txt"):
        seq.all_labels(strict=True)


# ------------------------------------------------------------------------------ small files
def test_calibration_round_trip_and_errors(tmp_path):
    path = tmp_path / "calib_radar_lidar.txt"
    write_calibration(path, Calibration(frame_diff=-1, dx=-2.64, dy=0.5))
    assert path.read_text() == "frame difference,x,y\n-1,-2.64,0.5\n"
    assert read_calibration(path, z_offset=1.25) == Calibration(
        frame_diff=-1, dx=-2.64, dy=0.5, z_offset=1.25
    )
    path.write_text("frame difference,x,y\r\n32.0,-2.54,0.3")  # CRLF, float frame difference
    assert read_calibration(path).frame_diff == 32
    for text, problem in [
        ("frame difference,x,y\n", "found 1 lines"),
        ("h\n6,-2.6\n", "must be 'frame_diff,dx,dy'"),
        ("h\n6,a,0.5\n", "not numeric"),
        ("h\n6.5,1,0.5\n", "not an integer"),
    ]:
        path.write_text(text)
        with pytest.raises(DataFormatError, match=f"calib_radar_lidar.txt: .*{problem}"):
            read_calibration(path)
    with pytest.raises(MissingDataError, match="nope.txt"):
        read_calibration(tmp_path / "nope.txt")


def test_split_description_time_files(tmp_path):
    split = tmp_path / "train.txt"
    split.write_text("1,00033_00001.txt\n10,00100_00068.txt\r\n\n")
    assert read_split_file(split) == [("1", 33, 1), ("10", 100, 68)]
    split.write_text("1,00033_00001.txt\n1;00034\n")
    with pytest.raises(DataFormatError, match="train.txt: line 2"):
        read_split_file(split)
    desc = tmp_path / "description.txt"
    desc.write_text("urban,night,normal\n")
    assert read_description(desc) == {"road": "urban", "time": "night", "weather": "normal"}
    desc.write_text("urban,night")
    with pytest.raises(DataFormatError, match="description.txt"):
        read_description(desc)
    times = tmp_path / "os2-64.txt"
    times.write_text("os2-64_00001.pcd, 1630000000.5\nos2-64_00002.pcd, 1630000000.6\n")
    assert read_time_info(times) == {1: 1630000000.5, 2: 1630000000.6}
    times.write_text("garbage\n")
    with pytest.raises(DataFormatError, match="os2-64.txt: line 1"):
        read_time_info(times)


# ------------------------------------------------------------------------------ denserradar info
def run_info(*args):
    from denserradar.cli import app

    result = CliRunner().invoke(app, ["info", *map(str, args)])
    return result


def test_info_json_and_text(tmp_path):
    make_sequence(tmp_path, "1")
    make_sequence(tmp_path, "2", label_version="v1.0", mat_version="v7.3", radar_indices=(5, 6))
    result = run_info(tmp_path, "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    s1, s2 = summary["sequences"]
    for key in (
        "name",
        "radar_frames",
        "lidar_frames",
        "labelled_frames",
        "frame_diff",
        "tensor_shape",
        "num_tracks",
        "classes",
        "problems",
    ):
        assert key in s1
    assert (s1["name"], s1["radar_frames"], s1["lidar_frames"], s1["labelled_frames"], s1["frame_diff"]) == (
        "1",
        3,
        3,
        3,
        2,
    )
    assert (
        s1["tensor_shape"] == [3, 6, 4, 5] and s1["mat_version"] == "v5" and s1["tensor_dtype"] == "float32"
    )
    assert s1["num_tracks"] == 2 and s1["classes"] == {"Pedestrian": 2, "Sedan": 3}
    assert s1["lidar_points_first"] == 20 and s1["problems"] == []
    assert s2["mat_version"] == "v7.3" and s2["num_tracks"] == 2 and s2["label_versions"] == {"v1.0": 2}
    text = run_info(tmp_path / "1")
    assert text.exit_code == 0 and "no problems found" in text.output and "Sedan: 3" in text.output


def test_info_lists_problems_of_a_broken_dataset(tmp_path):
    make_sequence(tmp_path, "1")
    seq = tmp_path / "1"
    (seq / "info_calib" / "calib_radar_lidar.txt").unlink()
    (seq / "radar_tesseract" / "tesseract_00005.mat").write_bytes(
        b"MATLAB 5.0 MAT-file"
    )  # truncated first tensor
    (seq / "os2-64" / "os2-64_00003.pcd").write_text("")  # empty first scan
    (seq / "info_label" / "00006_00004.txt").write_text("* idx(x)=00006_00004\n*, 1, Sedan\n")
    (seq / "info_label" / "00009_00007.txt").write_text("* idx(x)=00009_00007\n")  # no tensor, no scan
    result = run_info(tmp_path, "--json")
    assert result.exit_code == 0, result.output
    problems = json.loads(result.output)["sequences"][0]["problems"]
    joined = "\n".join(problems)
    for fragment in (
        "calib_radar_lidar.txt",
        "tesseract_00005.mat: truncated",
        "os2-64_00003.pcd: empty",
        "00006_00004.txt: line 2",
        "1 labelled frames without a radar tensor (first 00009)",
        "1 labelled frames without their LiDAR scan (first 00009)",
    ):
        assert fragment in joined, (fragment, problems)
    text = run_info(tmp_path)
    assert text.exit_code == 0 and "problem(s)" in text.output and "calib_radar_lidar.txt" in text.output
    empty = tmp_path / "empty"
    empty.mkdir()
    result = run_info(empty, "--json")
    assert result.exit_code == 0 and "no K-Radar sequence folders" in json.loads(result.output)["problems"][0]


def test_labels_from_a_separate_root_with_forced_version(tmp_path):
    make_sequence(tmp_path / "data", radar_indices=(5, 6))
    revised = tmp_path / "revised" / "1"
    revised.mkdir(parents=True)
    (revised / "00005_00003.txt").write_text(
        "* idx(x)=00005_00003_0_0_0, timestamp=1.0\n*, 4, Bicycle, 1, 2, 0, 0, 0.5, 0.2, 0.6\n"
    )
    seq = open_dataset(tmp_path / "data", label_root=tmp_path / "revised", label_version="v1.1")[0]
    assert seq.labelled_radar_indices() == [5]
    lab = seq.read_labels(5)
    assert lab.version == "v1.1" and lab.boxes[0].class_name == "Bicycle" and list(lab.track_ids) == [0]
    with pytest.raises(ValueError, match="label_version"):
        open_dataset(tmp_path / "data", label_version="v9")


def test_info_bad_options_and_missing_path(tmp_path):
    from denserradar.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["info", str(tmp_path), "--label-version", "v9"])
    assert exc.value.code == 2

    with pytest.raises(SystemExit) as exc:
        main(["info", str(tmp_path / "absent")])
    assert exc.value.code == 2  # our MissingDataError -> one line, exit code 2


def test_ten_field_and_empty_files_in_a_v10_folder_are_v10(tmp_path):
    make_sequence(tmp_path, radar_indices=(5, 6, 7, 8))
    folder = tmp_path / "1" / "info_label"
    for p in folder.iterdir():
        p.unlink()
    head = "* idx(tesseract_os2-64_cam-front_os1-128_cam-lrr)={:05d}_{:05d}_0_0_0, timestamp=1.0\n"
    (folder / "00005_00003.txt").write_text(head.format(5, 3) + "*, 0, -1, Sedan, 1, 2, 0, 0, 2, 1, 0.8\n")
    (folder / "00006_00004.txt").write_text(head.format(6, 4) + "*, 0, 0, Sedan, 1, 2, 0, 0, 2, 1, 0.8\n")
    (folder / "00007_00005.txt").write_text(head.format(7, 5))  # nobody in view: chains break
    (folder / "00008_00006.txt").write_text(head.format(8, 6) + "*, 0, Sedan, 1, 2, 0, 0, 2, 1, 0.8\n")
    seq = open_dataset(tmp_path)[0]
    labels = seq.all_labels()
    assert {lab.version for lab in labels.values()} == {"v1.0"}
    assert [list(labels[r].track_ids) for r in (5, 6, 7, 8)] == [[0], [0], [], [1]]


def test_sequence_pickles_for_worker_processes(tmp_path):
    import pickle

    make_sequence(tmp_path)
    (tmp_path / "1" / "info_label" / "00006_00004.txt").write_text("* idx(x)=00006_00004\n*, 1, 2\n")
    seq = open_dataset(tmp_path)[0]
    seq.all_labels()  # caches labels and a DataFormatError
    clone = pickle.loads(pickle.dumps(seq))
    assert clone.grid == seq.grid and clone.calibration == seq.calibration
    assert list(clone.read_labels(5).track_ids) == [10, 20]
    with pytest.raises(DataFormatError, match="00006_00004.txt"):
        clone.read_labels(6)
