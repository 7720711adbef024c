"""CFAR configuration (owned by the cfar package)."""

from __future__ import annotations

from typing import Literal

from denserradar.config import StrictModel


class CFARConfig(StrictModel):
    method: Literal["ca", "os"] = "ca"
    domain: Literal["cube", "polar"] = "polar"
    pfa: float = 0.0005
