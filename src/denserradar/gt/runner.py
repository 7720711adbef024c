"""Whole-dataset GT runs: resumable, parallel over sequences / frame ranges, one bad frame never stops a run.

* Resume: ``GT_DIR/meta.json`` holds the config and its hash; a rerun with the same hash skips frames
  whose ``.npz`` exists, a different hash is refused (:class:`~denserradar.errors.ConfigError`).
* Parallel: each task is a contiguous range of a sequence's labelled frames, processed in order in one
  process (scans cached across the windows); a task re-reads the ``t`` scans before its first frame.
* Every write is atomic; a frame that fails is recorded (``summary.json``) and skipped, ``strict`` stops.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from denserradar.errors import DataFormatError
from denserradar.gt.config import GTConfig
from denserradar.gt.store import frame_path, prepare_gt_dir, save_gt, stitched_path
from denserradar.io.atomic import write_json

SUMMARY_FILE = "summary.json"


@dataclass
class FrameResult:
    """Outcome of one frame: ``status`` is ``done``, ``skipped`` (already on disk) or ``failed``."""

    sequence: str
    radar_index: int
    status: str
    error: str | None = None
    counts: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    quality: dict = field(default_factory=dict)


@dataclass
class RunSummary:
    """What a run did: every frame's result and each sequence's odometry errors (when truth is known)."""

    gt_dir: Path
    config_hash: str
    resumed: bool
    frames: list[FrameResult]
    odometry: dict[str, dict] = field(default_factory=dict)
    seconds: float = 0.0

    def per_sequence(self) -> list[dict]:
        """One row per sequence: frame counts, means of occupied voxels / stitched points, drift, quality."""
        rows = []
        for name in dict.fromkeys(f.sequence for f in self.frames):
            fr = [f for f in self.frames if f.sequence == name]
            done = [f for f in fr if f.status == "done"]

            def mean(key, src="counts", done=done):
                vals = [getattr(f, src).get(key) for f in done]
                vals = [v for v in vals if v is not None and not (isinstance(v, float) and math.isnan(v))]
                return float(np.mean(vals)) if vals else float("nan")

            odo = self.odometry.get(name, {})
            rows.append({"sequence": name, "done": len(done), "skipped": sum(f.status == "skipped" for f in fr),
                         "failed": sum(f.status == "failed" for f in fr), "mean_occupied": mean("occupied"),
                         "mean_occupied_ungated": mean("occupied_ungated"),
                         "mean_stitched_points": mean("stitched_points"),
                         "odometry_ate_m": odo.get("ate_m", float("nan")),
                         "odometry_rpe_m": odo.get("rpe_m", float("nan")),
                         "precision_tol1": mean("ungated_precision_tol1", "quality"),
                         "recall_tol1": mean("ungated_recall_tol1", "quality")})
        return rows

    def stage_seconds(self) -> dict[str, float]:
        """Mean seconds per frame of every stage (frames computed in this run)."""
        done = [f for f in self.frames if f.status == "done"]
        keys = sorted({k for f in done for k in f.timings})
        return {k: float(np.mean([f.timings.get(k, 0.0) for f in done])) for k in keys}

    def failures(self) -> list[FrameResult]:
        return [f for f in self.frames if f.status == "failed"]

    def to_json(self) -> dict:
        return {"gt_dir": str(self.gt_dir), "config_hash": self.config_hash, "resumed": self.resumed,
                "seconds": self.seconds, "sequences": self.per_sequence(), "stage_seconds": self.stage_seconds(),
                "odometry": self.odometry, "failed": [asdict(f) for f in self.failures()]}


def gt_meta(config: GTConfig, native_grid) -> dict:
    """The ``meta.json`` of a GT folder (``docs/contracts.md``)."""
    from denserradar.gt.pipeline import GTPipeline
    from denserradar.gt.store import gt_meta as store_meta

    return store_meta(config=config.model_dump(mode="json"), config_hash=GTPipeline(config).config_hash(native_grid),
                      native_grid=native_grid, factor=config.factor, window=config.window)


def _chunks(todo: list[int], n_chunks: int, min_frames: int) -> list[list[int]]:
    """Split a sorted list of frames into at most ``n_chunks`` contiguous pieces of >= ``min_frames``."""
    if not todo:
        return []
    n = max(1, min(n_chunks, len(todo) // max(1, min_frames)))
    bounds = np.linspace(0, len(todo), n + 1).round().astype(int)
    return [todo[a:b] for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


def process_task(config_json: dict, sequence_root: str, radar_indices: Sequence[int], gt_dir: str, *,
                 z_offset: float, save_stitched: bool = False, strict: bool = False, progress_queue=None):
    """Process frames of one sequence in order (a worker's job); returns ``(results, odometry errors)``."""
    from denserradar.gt.pipeline import GTPipeline
    from denserradar.io.kradar import open_dataset
    from denserradar.io.pcd import write_pcd

    config = GTConfig.model_validate(config_json)
    sequence = open_dataset(sequence_root, z_offset=z_offset)[0]
    pipeline = GTPipeline(config)
    results = []
    try:
        pipeline.begin_sequence(sequence)
    except Exception as exc:  # e.g. no pose file: every frame of the task fails with the same reason
        if strict:
            raise
        if progress_queue is not None:
            progress_queue.put(len(radar_indices))
        return [FrameResult(sequence.name, r, "failed", f"{type(exc).__name__}: {exc}") for r in radar_indices], {}
    for radar_index in radar_indices:
        try:
            frame = pipeline.process_frame(sequence, radar_index)
            save_gt(frame_path(gt_dir, sequence.name, radar_index), frame.occupied, frame.visible_until,
                    frame.meta())
            if save_stitched:
                write_pcd(stitched_path(gt_dir, sequence.name, radar_index), frame.stitched_xyz, ("x", "y", "z"),
                          binary=True)
            results.append(FrameResult(sequence.name, radar_index, "done", None, frame.counts, frame.timings,
                                       frame.quality))
        except Exception as exc:  # a bad frame is reported and skipped; strict stops the run
            if strict:
                raise
            results.append(FrameResult(sequence.name, radar_index, "failed", f"{type(exc).__name__}: {exc}"))
        finally:
            pipeline.evict(sequence, radar_index)
            if progress_queue is not None:
                progress_queue.put(1)
    return results, pipeline.odometry_quality(sequence)


def run_gt(config: GTConfig, data: str | Path, out: str | Path, *, sequences: Sequence[str] | None = None,
           workers: int = 1, strict: bool = False, save_stitched: bool = False, progress: bool = True,
           min_task_frames: int = 30, z_offset: float = 0.7) -> RunSummary:
    """Build (or resume) the GT folder ``out`` from the dataset ``data``.

    Args:
        config: the GT config (its hash guards ``out``).
        data: dataset root or one sequence folder (K-Radar layout).
        out: the GT folder.
        sequences: only these sequence names.
        workers: processes (tasks are sequences split into contiguous frame ranges).
        strict: stop at the first failing frame instead of skipping it.
        save_stitched: also write ``<seq>/stitched/<RRRRR>.pcd``.
        progress: show a progress bar (frames).
        min_task_frames: smallest frame range of a parallel task (each task re-reads ``t`` scans).
        z_offset: the reader's LiDAR → radar vertical offset (``config.z_offset_m`` overrides it).

    Returns:
        :class:`RunSummary` (also written to ``out/summary.json``).
    """
    from denserradar.io.kradar import open_dataset

    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    start = time.perf_counter()
    seqs = open_dataset(data, z_offset=z_offset, sequences=sequences)
    grid = seqs[0].grid
    for s in seqs[1:]:
        if s.grid != grid:
            raise DataFormatError(s.root, f"radar grid differs from sequence {seqs[0].name}'s; run them separately")
    meta = gt_meta(config, grid)
    resumed = prepare_gt_dir(out, meta)
    results: list[FrameResult] = []
    tasks = []
    for s in seqs:
        frames = s.labelled_radar_indices()
        done = [r for r in frames if frame_path(out, s.name, r).is_file()]
        results += [FrameResult(s.name, r, "skipped") for r in done]
        todo = [r for r in frames if r not in set(done)]
        n_chunks = max(1, workers)
        tasks += [(s, chunk) for chunk in _chunks(todo, n_chunks, min_task_frames if workers > 1 else len(todo))]
    total = sum(len(c) for _, c in tasks)
    config_json = config.model_dump(mode="json")
    odometry: dict[str, list[dict]] = {}
    from tqdm import tqdm

    bar = tqdm(total=total, unit="frame", desc="gt", disable=not progress or total == 0, dynamic_ncols=True)
    try:
        if workers == 1:
            for s, chunk in tasks:
                res, odo = process_task(config_json, str(s.root), chunk, str(out), z_offset=z_offset,
                                        save_stitched=save_stitched, strict=strict, progress_queue=_BarQueue(bar))
                results += res
                if odo:
                    odometry.setdefault(s.name, []).append(odo)
        else:
            results_p, odometry_p = _run_parallel(tasks, config_json, out, workers, z_offset, save_stitched,
                                                  strict, bar)
            results += results_p
            for name, odo in odometry_p:
                odometry.setdefault(name, []).append(odo)
    finally:
        bar.close()
    order = {s.name: i for i, s in enumerate(seqs)}
    results.sort(key=lambda f: (order[f.sequence], f.radar_index))
    merged = {name: {k: float(np.mean([o[k] for o in odos])) for k in odos[0]} for name, odos in odometry.items()}
    summary = RunSummary(Path(out), meta["config_hash"], resumed, results, merged, time.perf_counter() - start)
    write_json(Path(out) / SUMMARY_FILE, summary.to_json())
    return summary


class _BarQueue:
    """A queue-like sink that advances a tqdm bar (the single-process path)."""

    def __init__(self, bar):
        self.bar = bar

    def put(self, n: int) -> None:
        self.bar.update(n)


def _run_parallel(tasks, config_json, out, workers, z_offset, save_stitched, strict, bar):
    import multiprocessing as mp
    import queue as queue_mod
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    ctx = mp.get_context("spawn")  # no fork of a process that may hold OpenMP threads
    results, odometry = [], []
    with ctx.Manager() as manager, ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        q = manager.Queue()
        futures = {pool.submit(process_task, config_json, str(s.root), chunk, str(out), z_offset=z_offset,
                               save_stitched=save_stitched, strict=strict, progress_queue=q): s.name
                   for s, chunk in tasks}
        pending = set(futures)
        try:
            while pending:
                finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                _drain(q, bar, queue_mod)
                for fut in finished:
                    res, odo = fut.result()  # strict: a worker's exception surfaces here
                    results += res
                    if odo:
                        odometry.append((futures[fut], odo))
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise
        _drain(q, bar, queue_mod)
    return results, odometry


def _drain(q, bar, queue_mod) -> None:
    while True:
        try:
            bar.update(q.get_nowait())
        except queue_mod.Empty:
            return
