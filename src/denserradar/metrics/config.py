"""Evaluation configuration (owned by the metrics package)."""

from __future__ import annotations

from denserradar.config import StrictModel


class EvalConfig(StrictModel):
    delta_density_m: float = 0.3  # δd of RPCD
    delta_accuracy_m: float = 0.5  # δa of RPCA
    budgets: list[int] = [5000, 10000, 20000, 50000]  # points/frame on the K-Radar grid
