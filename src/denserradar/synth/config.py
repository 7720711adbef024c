"""Simulator configuration (owned by the synth package)."""

from __future__ import annotations

from typing import Literal

from denserradar.config import StrictModel


class SynthConfig(StrictModel):
    preset: Literal["mini", "kradar"] = "mini"  # radar grid + LiDAR resolution preset
    sequences: int = 2
    frames: int = 40
    seed: int = 0
    weather: str = "normal"
