"""Model configuration (owned by the models package)."""

from __future__ import annotations

from denserradar.config import StrictModel


class ModelConfig(StrictModel):
    name: str = "denserradar"  # denserradar | rpdnet
    widths: list[int] = [16, 32, 64, 128]
