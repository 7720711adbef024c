"""Model configuration (owned by the models package).

Paper scale: ``widths: [64, 128, 256, 512]``; the default is the small CPU configuration.
Ablations of the paper: B = ``attention: none``; C = ``loss.kind: focal_last`` (plain focal loss at the
last output only; the deep-supervision heads are then not built).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import field_validator

from denserradar.config import StrictModel


class LossConfig(StrictModel):
    """L = Σ_{i=0..S-1} w^i (Dice_i + λ_F · Focal_i) over the deep-supervision outputs (i = 0 finest)."""

    kind: Literal["hybrid", "focal_last"] = "hybrid"  # focal_last = ablation C
    focal_weight: float = 700.0  # λ_F of the paper
    focal_alpha: float = 0.95  # weight of positives in the focal loss (official code's value)
    focal_gamma: float = 2.0
    dice_smooth: float = 1.0  # additive smoothing of the soft Dice (numerator and denominator)
    scale_weight: float = 0.5  # w: output i weighs w**i (the paper's 1 / 2**i)
    ignore_unobserved: bool = True  # exclude voxels the GT never observed (mask from visible_until)
    # with ignore_unobserved: weight of the unobserved voxels as negatives (0 = ignored; 1 = the same as
    # ignore_unobserved: false). Small weights tell the model that space nobody saw holds nothing it can
    # claim (below the ground, behind walls) without letting it dominate; benchmarks/model.md
    unobserved_weight: float = 0.0

    @field_validator("focal_alpha", "unobserved_weight")
    @classmethod
    def _unit(cls, v: float) -> float:
        if not 0.0 <= v <= 1.0:
            raise ValueError("must be in [0, 1]")
        return v


class ModelConfig(StrictModel):
    name: str = "denserradar"  # denserradar | rpdnet (the training task, see models/registry.py)
    widths: list[int] = [16, 32, 64, 128]  # channels of the stem and the three down stages
    kernel_size: tuple[int, int, int] = (5, 3, 3)  # (R, E, A) of every backbone convolution
    attention: Literal["gate", "sdpa", "none"] = "gate"  # gate = additive attention gate; none = ablation B
    attention_heads: int = 4  # heads of the SDPA range-ring cross-attention
    coord_conv: bool = True  # append 3 normalised (range, elevation, azimuth) coordinate channels
    deep_supervision: bool = True  # probability heads on the two coarser decoder stages too
    norm: Literal["none", "batch", "group"] = "group"  # after each backbone conv (official code: none;
    # GroupNorm learns the tiny-batch overfit ~10x faster, see benchmarks/model.md)
    dropout: float = 0.0  # dropout after each backbone conv (official code: 0.2)
    grad_checkpointing: bool = False  # recompute backbone blocks in backward (memory for time)
    output_factor: int = 2  # the output grid is the radar grid up-sampled by this factor
    loss: LossConfig = LossConfig()
    # RPD-Net's options (validated by models.rpdnet.RPDNetConfig when the rpdnet task is built; kept a
    # plain mapping here so loading a config never imports torch)
    rpdnet: dict[str, Any] = {}

    @field_validator("widths")
    @classmethod
    def _widths(cls, v: list[int]) -> list[int]:
        if len(v) != 4 or any(w < 2 for w in v):
            raise ValueError("widths must list 4 channel counts >= 2 (stem, down1, down2, down3)")
        return v

    @field_validator("kernel_size")
    @classmethod
    def _kernel(cls, v: tuple[int, int, int]) -> tuple[int, int, int]:
        if any(k < 1 or k % 2 == 0 for k in v):
            raise ValueError("kernel_size entries must be odd and >= 1")
        return v
