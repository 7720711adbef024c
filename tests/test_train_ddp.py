"""DDP smoke test: the same train command under torchrun with 2 CPU processes (gloo)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
import torch
from conftest import write_dataset

pytestmark = pytest.mark.slow


@pytest.mark.skipif(not torch.distributed.is_available(), reason="torch.distributed not built")
def test_two_process_gloo_training(tmp_path):
    write_dataset(tmp_path / "data", tmp_path / "gt", frames=8)
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("model:\n  widths: [4, 4, 8, 8]\n"
                   "train:\n  steps: 4\n  batch_size: 1\n  log_every: 1\n  val_every: 2\n  checkpoint_every: 2\n"
                   "  tensorboard: false\n  amp: 'off'\n  channels_last: false\n  val_max_frames: 2\n"
                   "  data:\n    block_frames: 4\n    gap_frames: 1\n")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
           "-m", "denserradar", "train", "--config", str(cfg), "--data", str(tmp_path / "data"),
           "--gt", str(tmp_path / "gt"), "--out", str(tmp_path / "run"), "--device", "cpu"]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    ckpt = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    assert ckpt["step"] == 4
    assert not any(k.startswith("module.") for k in ckpt["modules"]["model"])  # unwrapped state_dict
    lines = [json.loads(x) for x in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    train_steps = [x["step"] for x in lines if x["kind"] == "train"]
    assert train_steps == [1, 2, 3, 4]  # rank 0 logs once per step (not once per process)
    assert any(x["kind"] == "val" for x in lines)
