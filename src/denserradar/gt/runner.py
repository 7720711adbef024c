"""Whole-dataset GT runs: resumable, parallel over sequences / frame ranges, one bad frame never stops a run.

* Resume: ``GT_DIR/meta.json`` holds the config and its hash; a rerun with the same hash skips frames
  whose ``.npz`` exists, a different hash is refused (:class:`~denserradar.errors.ConfigError`), and so
  is a dataset whose fingerprint (``dataset_fingerprint``, :mod:`denserradar.io.fingerprint`) differs.
* Parallel: each task is a contiguous range of a sequence's labelled frames, processed in order in one
  process (scans cached across the windows); a task re-reads the ``t`` scans before its first frame.
* Every write is atomic; a frame that fails is recorded (``summary.json``) and skipped, ``strict`` stops.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from denserradar.errors import DataFormatError, DenserRadarError
from denserradar.geometry.se3 import DEFAULT_Z_OFFSET_M
from denserradar.gt.config import GTConfig
from denserradar.gt.quality import QualityGateError, gate_sequence
from denserradar.io.gt_store import frame_path, load_gt, save_gt, stitched_path
from denserradar.io.atomic import is_disk_error, write_json
from denserradar.io.batch import FrameResult, claim_output, map_frames
from denserradar.io.fingerprint import FINGERPRINT_KEY, check_resumed_output, dataset_fingerprint

SUMMARY_FILE = "summary.json"
ODOMETRY_FILE = "odometry_tasks.json"  # per task (a contiguous frame range) its odometry errors, kept across runs
OUTPUT_ENTRIES = ("meta.json", SUMMARY_FILE, ODOMETRY_FILE, "*/")  # what `gt` writes (`overwrite` removes)
QUALITY_SIGNALS = ("inlier_ratio", "rms_residual_m", "fb_rpe_m", "fb_end_m", "thickness_m", "scan_misfit_m")  # need no truth


def _frame_stats(result: FrameResult, key: str) -> dict:
    return (result.value or {}).get(key, {})


@dataclass
class RunSummary:
    """The whole GT folder after a run: every labelled frame's result (this run's or one already on disk,
    with its counts read back) and each sequence's odometry errors (when truth is known).

    Attributes:
        frames: one :class:`~denserradar.io.batch.FrameResult` per frame (key ``seq/RRRRR``, status
            ``done`` / ``skipped`` / ``failed``, value ``{"counts", "timings", "quality"}``).
        odometry: per sequence the mean errors and truth-free quality signals over every task (frame range)
            that built the folder.
        flags: per sequence the quality gates it failed (``GTConfig.quality``).
    """

    gt_dir: Path
    config_hash: str
    resumed: bool
    frames: list[FrameResult]
    odometry: dict[str, dict] = field(default_factory=dict)
    seconds: float = 0.0
    flags: dict[str, list[str]] = field(default_factory=dict)

    def per_sequence(self) -> list[dict]:
        """One row per sequence: frame counts, means of occupied voxels / stitched points, drift, quality
        (over every frame of the folder)."""
        rows = []
        for name in dict.fromkeys(f.sequence for f in self.frames):
            fr = [f for f in self.frames if f.sequence == name]
            have = [f for f in fr if f.status in ("done", "skipped")]

            def mean(key, src="counts", have=have):
                vals = [_frame_stats(f, src).get(key) for f in have]
                vals = [v for v in vals if v is not None and not (isinstance(v, float) and math.isnan(v))]
                return float(np.mean(vals)) if vals else float("nan")

            odo = self.odometry.get(name, {})
            rows.append({"sequence": name, "done": sum(f.status == "done" for f in fr),
                         "skipped": sum(f.status == "skipped" for f in fr),
                         "failed": sum(f.status == "failed" for f in fr), "mean_occupied": mean("occupied"),
                         "mean_occupied_ungated": mean("occupied_ungated"),
                         "mean_stitched_points": mean("stitched_points"),
                         "odometry_ate_m": odo.get("ate_m", float("nan")),
                         "odometry_rpe_m": odo.get("rpe_m", float("nan")),
                         "precision_tol1": mean("ungated_precision_tol1", "quality"),
                         "recall_tol1": mean("ungated_recall_tol1", "quality"),
                         "odometry_end_drift_m": odo.get("end_drift_m", float("nan")),
                         **{k: odo.get(k, float("nan")) for k in QUALITY_SIGNALS},
                         "weather_removed": mean("weather_removed"),
                         "weather_removed_precision": mean("weather_removed_precision", "quality"),
                         "weather_removed_recall": mean("weather_removed_recall", "quality"),
                         "flagged": "; ".join(self.flags.get(name, []))})
        return rows

    def stage_seconds(self) -> dict[str, float]:
        """Mean seconds per frame of every stage (frames computed in this run)."""
        done = [f for f in self.frames if f.status == "done"]
        keys = sorted({k for f in done for k in _frame_stats(f, "timings")})
        return {k: float(np.mean([_frame_stats(f, "timings").get(k, 0.0) for f in done])) for k in keys}

    def failures(self) -> list[FrameResult]:
        return [f for f in self.frames if f.status == "failed"]

    def to_json(self) -> dict:
        return {"gt_dir": str(self.gt_dir), "config_hash": self.config_hash, "resumed": self.resumed,
                "seconds": self.seconds, "frames": len(self.frames), "sequences": self.per_sequence(),
                "stage_seconds": self.stage_seconds(), "odometry": self.odometry, "flags": self.flags,
                "failed": [{"frame": f.key, "error": f.error} for f in self.failures()]}


def gt_meta(config: GTConfig, native_grid, sequences=None) -> dict:
    """The ``meta.json`` of a GT folder (``docs/contracts.md``); ``sequences``: the dataset's, so that the fog
    filter's keys enter the hash only where it runs (``GTPipeline.config_hash``; ``None``: as if it ran)."""
    from denserradar.gt.pipeline import GTPipeline
    from denserradar.io.gt_store import gt_meta as store_meta

    pipeline = GTPipeline(config)
    fog = True if sequences is None else pipeline.fog_filter_runs(sequences)
    return store_meta(config=config.model_dump(mode="json"),
                      config_hash=pipeline.config_hash(native_grid, fog_filter_runs=fog),
                      native_grid=native_grid, factor=config.factor, window=config.window)


def _chunks(todo: list[int], n_chunks: int, min_frames: int) -> list[list[int]]:
    """Split a sorted list of frames into at most ``n_chunks`` contiguous pieces of >= ``min_frames``."""
    if not todo:
        return []
    n = max(1, min(n_chunks, len(todo) // max(1, min_frames)))
    bounds = np.linspace(0, len(todo), n + 1).round().astype(int)
    return [todo[a:b] for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


def _stored_result(gt_dir: str | Path, sequence: str, radar_index: int) -> FrameResult:
    """A frame already in the folder, its counts and quality read back from its ``meta``."""
    key = f"{sequence}/{radar_index:05d}"
    try:
        meta = load_gt(frame_path(gt_dir, sequence, radar_index))[2]
    except DenserRadarError as exc:  # a damaged old frame is reported (and redone by the next run)
        return FrameResult(key, "failed", error=str(exc))
    counts = {k: v for k, v in meta.items()
              if k not in ("sequence", "radar_index", "lidar_index") and not k.startswith("quality_")}
    quality = {k[len("quality_"):]: v for k, v in meta.items() if k.startswith("quality_")}
    return FrameResult(key, "skipped", {"counts": counts, "quality": quality})


def _gt_setup(config_json: dict, gt_dir: str, z_offset: float, save_stitched: bool) -> dict:
    """The state of a process of a GT batch (:func:`denserradar.io.batch.map_frames`)."""
    return {"config": GTConfig.model_validate(config_json), "gt_dir": gt_dir, "z_offset": z_offset,
            "save_stitched": save_stitched}


def _gt_task(state: dict, task: tuple[str, list[int], bool], tick) -> tuple[list[FrameResult], dict]:
    sequence_root, radar_indices, strict = task
    return process_task(state["config"], sequence_root, radar_indices, state["gt_dir"], z_offset=state["z_offset"],
                        save_stitched=state["save_stitched"], strict=strict, tick=tick)


def process_task(config: GTConfig, sequence_root: str, radar_indices: Sequence[int], gt_dir: str, *,
                 z_offset: float, save_stitched: bool = False, strict: bool = False, tick=None):
    """Process frames of one sequence in order (a worker's job); returns ``(results, odometry errors)``.

    A bad frame is reported and skipped (``strict`` raises); ``tick(1)`` after every frame."""
    from denserradar.gt.pipeline import GTPipeline
    from denserradar.io.dataset import open_dataset
    from denserradar.io.pcd import write_pcd

    tick = tick or (lambda n=1: None)
    sequence = open_dataset(sequence_root, z_offset=z_offset)[0]
    pipeline = GTPipeline(config)
    results = []
    try:
        pipeline.begin_sequence(sequence)
    except Exception as exc:  # e.g. no pose file: every frame of the task fails with the same reason
        if strict or is_disk_error(exc):
            raise
        return [FrameResult(f"{sequence.name}/{r:05d}", "failed", error=f"{type(exc).__name__}: {exc}")
                for r in radar_indices], {}
    for radar_index in radar_indices:
        key = f"{sequence.name}/{radar_index:05d}"
        t0 = time.perf_counter()
        try:
            frame = pipeline.process_frame(sequence, radar_index)
            if save_stitched:  # the stitched cloud first: the .npz marks the frame done
                write_pcd(stitched_path(gt_dir, sequence.name, radar_index), frame.stitched_xyz, ("x", "y", "z"),
                          binary=True)
            save_gt(frame_path(gt_dir, sequence.name, radar_index), frame.occupied, frame.visible_until,
                    frame.meta(), radial_velocity_mps=frame.radial_velocity_mps)
            results.append(FrameResult(key, "done", {"counts": frame.counts, "timings": frame.timings,
                                                     "quality": frame.quality}, None, time.perf_counter() - t0))
        except Exception as exc:  # a bad frame is reported and skipped; strict (or a full disk) stops the run
            if strict or is_disk_error(exc):
                raise
            results.append(FrameResult(key, "failed", error=f"{type(exc).__name__}: {exc}",
                                       seconds=time.perf_counter() - t0))
        finally:
            pipeline.evict(sequence, radar_index)
            tick(1)
    return results, pipeline.sequence_report(sequence)


def run_gt(config: GTConfig, data: str | Path, out: str | Path, *, sequences: Sequence[str] | None = None,
           workers: int = 1, strict: bool = False, save_stitched: bool = False, progress: bool = True,
           min_task_frames: int = 30, z_offset: float = DEFAULT_Z_OFFSET_M,
           overwrite: bool = False) -> RunSummary:
    """Build (or resume) the GT folder ``out`` from the dataset ``data``.

    Args:
        config: the GT config (its hash guards ``out``).
        data: dataset root or one sequence folder (any layout of ``io.dataset``).
        out: the GT folder.
        sequences: only these sequence names.
        workers: processes (tasks are sequences split into contiguous frame ranges).
        strict: stop at the first failing frame instead of skipping it, and raise
            :class:`~denserradar.gt.quality.QualityGateError` when a sequence fails its quality gates.
        save_stitched: also write ``<seq>/stitched/<RRRRR>.pcd``.
        progress: show a progress bar (frames).
        overwrite: when ``out`` holds GT of another config, remove it (:data:`OUTPUT_ENTRIES`) and start again.
        min_task_frames: smallest frame range of a parallel task (each task re-reads ``t`` scans).
        z_offset: the reader's LiDAR → radar vertical offset (``config.z_offset_m`` overrides it).

    Returns:
        :class:`RunSummary` (also written to ``out/summary.json``).
    """
    from denserradar.io.dataset import open_dataset

    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    start = time.perf_counter()
    seqs = open_dataset(data, z_offset=z_offset, sequences=sequences)
    grid = seqs[0].grid
    for s in seqs[1:]:
        if s.grid != grid:
            raise DataFormatError(s.root, f"radar grid differs from sequence {seqs[0].name}'s; run them separately")
    fingerprint = dataset_fingerprint(seqs)  # travels with the GT: evaluate compares it with predictions
    # the fog filter's keys enter the hash when it runs on any sequence of the whole dataset (not only those asked
    # for: a folder built sequence by sequence keeps one hash)
    every = open_dataset(data, z_offset=z_offset) if sequences else seqs
    meta = {**gt_meta(config, grid, every), FINGERPRINT_KEY: fingerprint}
    old_meta = claim_output(out, meta["config_hash"], meta=meta, command="gt", overwrite=overwrite,
                            owns=OUTPUT_ENTRIES, inputs={"DATA": Path(data)})
    check_resumed_output(out, old_meta, fingerprint, what="ground truth", data=data)
    resumed = old_meta is not None
    results: list[FrameResult] = []
    tasks = []
    for s in seqs:
        frames = s.labelled_radar_indices()
        done = {r for r in frames if frame_path(out, s.name, r).is_file()}
        results += [_stored_result(out, s.name, r) for r in sorted(done)]
        todo = [r for r in frames if r not in done]
        n_chunks = max(1, workers)
        tasks += [(s, chunk) for chunk in _chunks(todo, n_chunks, min_task_frames if workers > 1 else len(todo))]
    outcomes = map_frames(_gt_task, [(str(s.root), chunk, strict) for s, chunk in tasks], setup=_gt_setup,
                          setup_args=(config.model_dump(mode="json"), str(out), z_offset, save_stitched),
                          workers=workers, key=lambda t: f"{Path(t[0]).name}:{t[1][0]}-{t[1][-1]}",
                          size=lambda t: len(t[1]), strict=True, progress=progress, desc="gt")
    odometry = _read_odometry(out)
    for (s, chunk), outcome in zip(tasks, outcomes):
        frame_results, odo = outcome.value
        results += frame_results
        if odo:
            odometry.setdefault(s.name, {})[f"{chunk[0]}-{chunk[-1]}"] = odo
    if tasks:
        write_json(Path(out) / ODOMETRY_FILE, odometry)
    order = {s.name: i for i, s in enumerate(seqs)}
    results.sort(key=lambda f: (order[f.sequence], f.radar_index))
    merged = {name: _merge_tasks(odos) for name, odos in odometry.items() if name in order and odos}
    flags = {name: reasons for name, sig in merged.items()
             if (reasons := gate_sequence(sig, config.quality.limits()))}
    summary = RunSummary(Path(out), meta["config_hash"], resumed, results, merged, time.perf_counter() - start,
                         flags)
    write_json(Path(out) / SUMMARY_FILE, summary.to_json())
    if strict and flags:
        raise QualityGateError("; ".join(f"sequence {n}: {', '.join(r)}" for n, r in flags.items())
                               + f" (summary in {Path(out) / SUMMARY_FILE})")
    return summary


def _merge_tasks(odos: dict[str, dict]) -> dict[str, float]:
    """Mean of every signal over the tasks that have it (JSON ``null`` = NaN is skipped)."""
    keys = dict.fromkeys(k for o in odos.values() for k in o)
    out = {}
    for k in keys:
        vals = [o[k] for o in odos.values() if isinstance(o.get(k), (int, float)) and not math.isnan(o[k])]
        out[k] = float(np.mean(vals)) if vals else float("nan")
    return out


def _read_odometry(out: str | Path) -> dict[str, dict[str, dict]]:
    """``{sequence: {"first-last" radar indices of a task: errors}}`` of every task that wrote this folder."""
    path = Path(out) / ODOMETRY_FILE
    if not path.is_file():
        return {}
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise DataFormatError(path, f"invalid JSON ({exc})") from exc
