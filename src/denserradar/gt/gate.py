"""Radar-intensity gate: keep occupied GT voxels whose radar cell is bright enough (paper Sec. III-B).

The radar cell's intensity is the Doppler maximum of the 4D tensor's power, in log10. A fine voxel
``i`` (on ``grid.upsampled(factor)``) belongs to native cell ``i // factor`` and passes iff that cell
passes. Gate specifications:

* ``top30`` / ``topP`` — the brightest ``P`` % of the frame's cells pass (the official choice: 30 %);
* ``percentile:Q`` — cells at or above the ``Q``-th percentile pass (``top30`` = ``percentile:70``);
* ``abs:L`` — cells with ``log10(power) >= L`` pass;
* ``none`` — every voxel passes (no radar tensor is read).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

GATE_FORMS = "top<P> (e.g. top30), percentile:<Q>, abs:<log10 power>, none"


@dataclass(frozen=True)
class GateSpec:
    """A parsed gate: ``kind`` in ``{"fraction", "abs", "none"}``; ``value`` = fraction kept or log10 level."""

    kind: str
    value: float = 0.0


def parse_gate(spec: str) -> GateSpec:
    """Parse a gate string (see the module docstring); ``ValueError`` names the accepted forms."""
    s = str(spec).strip().lower()
    if s == "none":
        return GateSpec("none")
    m = re.fullmatch(r"top(\d+(?:\.\d+)?)", s)
    if m and 0 < float(m.group(1)) <= 100:
        return GateSpec("fraction", float(m.group(1)) / 100.0)
    m = re.fullmatch(r"percentile:(\d+(?:\.\d+)?)", s)
    if m and 0 <= float(m.group(1)) < 100:
        return GateSpec("fraction", 1.0 - float(m.group(1)) / 100.0)
    m = re.fullmatch(r"abs:([-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?)", s)
    if m:
        return GateSpec("abs", float(m.group(1)))
    raise ValueError(f"invalid gate {spec!r}; accepted: {GATE_FORMS}")


def doppler_max_log_power(power: np.ndarray) -> np.ndarray:
    """``(D, R, E, A)`` linear power → ``(R, E, A)`` float32 ``log10(max_D power)`` (zeros → -inf clipped
    to the smallest positive float32)."""
    power = np.asarray(power)
    if power.ndim != 4:
        raise ValueError(f"power must be (D, R, E, A), got shape {power.shape}")
    peak = power.max(axis=0).astype(np.float32)
    return np.log10(np.maximum(peak, np.finfo(np.float32).tiny))


def gate_threshold(log_power: np.ndarray, spec: GateSpec | str) -> float:
    """The log10 level a cell must reach (``>=``) to pass; ``-inf`` for ``none``.

    For a fraction ``f`` of ``N`` cells the level is the ``round(f·N)``-th largest value, so exactly
    that many cells pass when values are distinct.
    """
    spec = parse_gate(spec) if isinstance(spec, str) else spec
    if spec.kind == "none":
        return -np.inf
    if spec.kind == "abs":
        return spec.value
    flat = np.asarray(log_power, dtype=np.float32).ravel()
    keep = int(round(spec.value * flat.size))
    if keep <= 0:
        return np.inf
    return float(np.partition(flat, flat.size - keep)[flat.size - keep])


def gate_cells(log_power: np.ndarray, spec: GateSpec | str) -> np.ndarray:
    """``(R, E, A)`` bool: native cells that pass the gate."""
    log_power = np.asarray(log_power)
    return log_power >= gate_threshold(log_power, spec)


def gate_cells_from_power(power: np.ndarray, spec: GateSpec | str) -> np.ndarray:
    """``(R, E, A)`` bool cells passing the gate, straight from the ``(D, R, E, A)`` linear power.

    Same answer as ``gate_cells(doppler_max_log_power(power), spec)`` without taking the log of every
    cell: log10 is monotonic, so the fraction gate ranks the linear Doppler maxima and the absolute gate
    compares them with ``10**L``.
    """
    spec = parse_gate(spec) if isinstance(spec, str) else spec
    power = np.asarray(power)
    if power.ndim != 4:
        raise ValueError(f"power must be (D, R, E, A), got shape {power.shape}")
    peak = power.max(axis=0)
    if spec.kind == "none":
        return np.ones(peak.shape, dtype=bool)
    if spec.kind == "abs":
        return peak >= np.float32(10.0 ** spec.value)
    return peak >= gate_threshold(peak, spec)


def apply_gate(occupied: np.ndarray, passed: np.ndarray, *, factor: int) -> np.ndarray:
    """``(M,)`` bool: which fine voxels ``(M, 3)`` pass, by their native cell ``occupied // factor`` in
    ``passed`` ``(R, E, A)``."""
    if factor < 1:
        raise ValueError(f"factor must be >= 1, got {factor}")
    occupied = np.asarray(occupied)
    if occupied.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    native = occupied.astype(np.int64) // factor
    shape = np.array(passed.shape)
    if np.any(native.max(axis=0) >= shape) or native.min() < 0:
        raise ValueError(f"occupied voxels // {factor} fall outside the native grid {tuple(shape)}")
    return passed[native[:, 0], native[:, 1], native[:, 2]]
