"""Training configuration (owned by the train package)."""

from __future__ import annotations

from denserradar.config import StrictModel


class TrainConfig(StrictModel):
    steps: int = 200
    batch_size: int = 4
    lr: float = 1e-3
