"""``denserradar odometry`` end to end on a tiny simulated sequence, and its bad inputs."""

from __future__ import annotations

import json

import numpy as np
import pytest

from denserradar.cli import main
from denserradar.io.predictions import write_columns, write_frame
from denserradar.io.types import FrameKey
from denserradar.odometry.trajectory import read_tum


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """One 6-frame `mini` sequence and its polar CA-CFAR clouds."""
    from denserradar.cfar.pipeline import run_cfar
    from denserradar.synth.config import SynthConfig
    from denserradar.synth.sequence import synthesize_dataset

    root = tmp_path_factory.mktemp("odo")
    cfg = SynthConfig(preset="mini", frames=6, sequences=1)
    cfg.scene.moving_vehicles = 2
    cfg.scene.pedestrians = 1
    cfg.scene.ego_speed_min_mps = 6.0  # fast enough that every static point's Doppler is aliased
    data = root / "data"
    synthesize_dataset(data, sequences=1, frames=6, preset="mini", seed=11, config=cfg)
    pred = root / "ca"
    run_cfar(data, pred, method="ca", domain="polar", progress=False)
    return root, data, pred


def _exit_code(argv) -> int:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    return exc.value.code


def test_cli_end_to_end_on_a_tiny_simulated_sequence(sim, capsys):
    root, data, pred = sim
    out = root / "out"
    main(["odometry", str(data), str(out), "--pred", f"CA-CFAR={pred}", "--points", "800", "--no-progress"])
    printed = capsys.readouterr().out
    assert "| CA-CFAR | 800 |" in printed
    summary = json.loads((out / "summary.json").read_text())["methods"]["CA-CFAR"]
    assert summary["frames"] == 6 and summary["segments"] == 1
    # the simulator's truth is the reference: aliased Doppler unwrapped, ~metre-scale path recovered
    assert summary["path_m"] > 3.0
    assert summary["velocity_rmse_mps"] < 0.15
    assert summary["ate_m"] < 0.1
    tums = sorted((out / "CA-CFAR").rglob("*.tum"))
    assert len(tums) == 1
    t, poses = read_tum(tums[0])
    assert len(t) == 6 and np.allclose(poses[0], np.eye(4))
    ref_t, ref = read_tum(next((out / "reference").rglob("*.tum")))
    np.testing.assert_allclose(ref_t, t)
    assert (out / "trajectories.png").stat().st_size > 1000
    assert (out / "CA-CFAR" / "frames.csv").read_text().count("\n") == 7


def test_cli_planar_ego_motion_flag(sim, capsys):
    root, data, pred = sim
    out = root / "out_planar"
    main(["odometry", str(data), str(out), "--pred", f"CA-CFAR={pred}", "--points", "800", "--ego-motion", "planar",
          "--no-progress"])
    capsys.readouterr()
    meta = json.loads((out / "meta.json").read_text())
    assert meta["config"]["ego_motion"] == "planar"
    rows = (out / "CA-CFAR" / "frames.csv").read_text().splitlines()
    header = rows[0].split(",")
    assert all(float(r.split(",")[header.index("vz")]) == 0.0 for r in rows[1:])  # the model's v_z, exactly 0
    assert json.loads((out / "summary.json").read_text())["methods"]["CA-CFAR"]["velocity_rmse_mps"] < 0.15
    assert _exit_code(["odometry", str(data), str(root / "out_bad"), "--pred", f"CA-CFAR={pred}",
                       "--ego-motion", "flat", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "ego_motion" in err and "Traceback" not in err


def _copy_pred(src, dst, *, frames=None, transform=lambda a: a, columns=None):
    keys = sorted((p for p in src.glob("*/*.npy")), key=lambda p: p.stem)[: frames]
    write_columns(dst, method="test", score_description="test")
    for p in keys:
        write_frame(dst, FrameKey(p.parent.name, int(p.stem)), transform(np.load(p)), write_pcd=False)
    if columns is not None:
        info = json.loads((dst / "columns.json").read_text())
        info["columns"] = columns
        (dst / "columns.json").write_text(json.dumps(info))


def test_cli_bad_inputs_give_one_clear_line(sim, tmp_path, capsys):
    root, data, pred = sim
    # no doppler column
    nodop = tmp_path / "nodop"
    _copy_pred(pred, nodop, columns=["x", "y", "z", "power", "velocity", "score"])
    assert _exit_code(["odometry", str(data), str(tmp_path / "o1"), "--pred", f"X={nodop}"]) == 2
    err = capsys.readouterr().err
    assert "columns.json" in err and "doppler" in err and "Traceback" not in err
    # a NaN Doppler column (cube CFAR without a Doppler cube): every frame skipped, then one clear error
    nan = tmp_path / "nan"
    _copy_pred(pred, nan, transform=lambda a: np.c_[a[:, :4], np.full(len(a), np.nan), a[:, 5:]])
    assert _exit_code(["odometry", str(data), str(tmp_path / "o2"), "--pred", f"N={nan}", "--no-progress"]) == 2
    assert "Doppler column is all NaN" in capsys.readouterr().err
    # one-frame sequence
    one = tmp_path / "one"
    _copy_pred(pred, one, frames=1)
    assert _exit_code(["odometry", str(data), str(tmp_path / "o3"), "--pred", f"O={one}", "--no-progress"]) == 2
    assert "at least 2 consecutive frames" in capsys.readouterr().err
    # bad --pred syntax
    assert _exit_code(["odometry", str(data), str(tmp_path / "o4"), "--pred", "nothing"]) == 2
    assert "--pred must be NAME=PRED_DIR, got 'nothing'" in capsys.readouterr().err


def test_cli_empty_frames_count_as_failed_registrations(sim, tmp_path, capsys):
    root, data, pred = sim
    empty = tmp_path / "empty"
    _copy_pred(pred, empty, transform=lambda a: a[:0])
    main(["odometry", str(data), str(tmp_path / "o"), "--pred", f"E={empty}", "--no-progress"])
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())["methods"]["E"]
    assert summary["failed_share"] == 1.0 and summary["frames"] == 6
    assert "100.0 %" in capsys.readouterr().out
