"""The shared batch machinery: claim_output, map_frames, atomic writes (permissions, temporaries), strict JSON."""

from __future__ import annotations

import json
import math
import os
import stat

import numpy as np
import pytest

from denserradar.errors import ConfigError, DataFormatError
from denserradar.io.atomic import atomic_path, save_npy, write_json, write_text
from denserradar.io.batch import claim_output, clean_temporaries, map_frames, summarize


# ---------------------------------------------------------------------------------------------- claim_output
def test_claim_output_new_resume_refuse_overwrite(tmp_path):
    out = tmp_path / "out"
    assert claim_output(out, "h1", meta={"config": {"a": 1}}) is None  # new
    assert json.loads((out / "meta.json").read_text()) == {"config": {"a": 1}, "config_hash": "h1"}
    (out / "1").mkdir()
    (out / "1" / "00001.npy").write_text("x")
    assert claim_output(out, "h1")["config"] == {"a": 1}  # resumed: the old meta, files kept
    assert (out / "1" / "00001.npy").is_file()
    with pytest.raises(ConfigError, match="another configuration"):
        claim_output(out, "h2", what="CFAR output")
    assert (out / "1" / "00001.npy").is_file()  # a refusal touches nothing
    assert claim_output(out, "h2", overwrite=True, meta={}) is None
    assert sorted(p.name for p in out.iterdir()) == ["meta.json"]
    assert json.loads((out / "meta.json").read_text())["config_hash"] == "h2"


def test_claim_output_refuses_a_file_and_bad_meta(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(ConfigError, match="is a file"):
        claim_output(tmp_path / "f", "h")
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "meta.json").write_text("{not json")
    with pytest.raises(DataFormatError, match="meta.json"):
        claim_output(tmp_path / "d", "h")


def test_claim_output_removes_temporaries_of_a_killed_run(tmp_path):
    out = tmp_path / "out"
    claim_output(out, "h", meta={})
    # what kill -9 during an atomic write leaves: the temporary beside the final name
    (out / "1").mkdir()
    stale = [out / "1" / ".00003.k2j4_x.tmp.pcd", out / ".summary.abc.tmp.json"]
    for p in stale:
        p.write_bytes(b"")
    keep = out / "1" / "00003.npy"
    keep.write_bytes(b"x")
    claim_output(out, "h")
    assert not any(p.exists() for p in stale) and keep.is_file()
    assert clean_temporaries(out) == []


# ---------------------------------------------------------------------------------------------- atomic writes
@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_atomic_files_get_the_umask_permissions(tmp_path, umask):
    old = os.umask(umask)
    try:
        write_text(tmp_path / "a.txt", "x")
        save_npy(tmp_path / "b.npy", np.zeros(3))
        with open(tmp_path / "plain.txt", "w") as f:  # what a plain open() gives
            f.write("x")
    finally:
        os.umask(old)
    want = stat.S_IMODE((tmp_path / "plain.txt").stat().st_mode)
    assert want == 0o666 & ~umask
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == want
    assert stat.S_IMODE((tmp_path / "b.npy").stat().st_mode) == want


def test_atomic_path_leaves_nothing_on_failure(tmp_path):
    with pytest.raises(RuntimeError):
        with atomic_path(tmp_path / "x.npy") as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("killed")
    assert list(tmp_path.iterdir()) == []


def test_write_json_is_strict_json(tmp_path):
    write_json(tmp_path / "s.json", {"ate": float("nan"), "n": np.int64(3), "v": np.array([1.5, np.inf]),
                                     "nested": [{"x": np.float32("nan")}], "p": tmp_path})
    text = (tmp_path / "s.json").read_text()
    assert "NaN" not in text and "Infinity" not in text

    def refuse(c):
        raise ValueError(c)

    data = json.loads(text, parse_constant=refuse)  # a strict parser accepts it
    assert data == {"ate": None, "n": 3, "v": [1.5, "inf"], "nested": [{"x": None}], "p": str(tmp_path)}


# ---------------------------------------------------------------------------------------------- map_frames
def _square(state, item, tick):
    if item == 3:
        raise ValueError(f"frame {item} is bad")
    tick(1)
    return item * item + (state or 0)


def _offset(k):
    return k


def test_map_frames_skip_report_order_and_summary():
    res = map_frames(_square, list(range(6)), skip=lambda i: i == 1, progress=False, key=lambda i: f"s/{i:05d}")
    assert [r.key for r in res] == [f"s/{i:05d}" for i in range(6)]
    assert [r.status for r in res] == ["done", "skipped", "done", "failed", "done", "done"]
    assert [r.value for r in res] == [0, None, 4, None, 16, 25]
    assert res[3].error == "ValueError: frame 3 is bad" and res[4].radar_index == 4 and res[4].sequence == "s"
    s = summarize(res)
    assert (s.done, s.skipped, s.failed) == (4, 1, {"s/00003": "ValueError: frame 3 is bad"})
    with pytest.raises(ValueError, match="frame 3"):
        map_frames(_square, list(range(6)), strict=True, progress=False)


def test_map_frames_parallel_matches_serial_with_per_process_state():
    serial = map_frames(_square, list(range(8)), setup=_offset, setup_args=(100,), progress=False)
    parallel = map_frames(_square, list(range(8)), setup=_offset, setup_args=(100,), workers=2, progress=False)
    assert [(r.key, r.status, r.value, r.error) for r in parallel] == \
        [(r.key, r.status, r.value, r.error) for r in serial]
    assert serial[0].value == 100 and math.isclose(serial[7].value, 149)
    with pytest.raises(ValueError, match="frame 3"):
        map_frames(_square, list(range(8)), workers=2, strict=True, progress=False)
    with pytest.raises(ConfigError, match="workers"):
        map_frames(_square, [1], workers=0)


def test_limit_blas_threads_caps_the_pool_unless_the_user_chose_a_size():
    """The CLI and batch workers run numpy's BLAS on one thread (its idle threads spin on the other cores);
    an explicit OPENBLAS_NUM_THREADS is the user's choice and stays."""
    import os
    import subprocess
    import sys

    code = ("import numpy, threadpoolctl\n"
            "from denserradar.threads import limit_blas_threads\n"
            "applied = limit_blas_threads(1)\n"
            "n = [i['num_threads'] for i in threadpoolctl.threadpool_info() if i['user_api'] == 'blas']\n"
            "print(applied, max(n))")
    env = {k: v for k, v in os.environ.items() if k not in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                                            "OMP_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "1"]
    out = subprocess.run([sys.executable, "-c", code], env=dict(env, OPENBLAS_NUM_THREADS="2"), capture_output=True,
                         text=True, check=True)
    assert out.stdout.split() == ["False", "2"]
