"""DenserRadar's weighted hybrid loss (paper Eq. 6):

    L = Σ_{i=0..S-1} w^i (Dice_i + λ_F · Focal_i),   w = 1/2, λ_F = 700,

over the deep-supervision outputs (i = 0 the finest, on the GT grid). Targets of the coarser outputs are
the GT max-pooled by 2^i (a coarse voxel is occupied if any fine voxel inside is); so is the voxel
weight. ``mask`` is either a bool "observed" mask (voxels outside it are excluded from both terms) or a
float weight per voxel (:func:`voxel_weights`: 1 for observed voxels, a small weight for unobserved
ones, so the model is told — softly — that space the LiDAR never saw is empty too): the focal term is
the weighted mean, the Dice sums run over ``weight · p`` and ``weight · t``.

Shapes: logits ``(B, 1, R_i, E_i, A_i)`` or ``(B, R_i, E_i, A_i)``; target and mask ``(B, R, E, A)`` on
the finest grid; ``R_i = ⌈R / 2^i⌉`` (ceil-mode pooling, the sizes the model's heads are cropped to).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from denserradar.models.blocks import pool2


def voxel_weights(observed: torch.Tensor, unobserved_weight: float) -> torch.Tensor:
    """Per-voxel loss weight: 1 where ``observed``, ``unobserved_weight`` elsewhere (float32, same shape).
    ``unobserved_weight = 0`` is the ignore mask, 1 treats every voxel alike."""
    if not 0.0 <= unobserved_weight <= 1.0:
        raise ValueError(f"unobserved_weight must be in [0, 1], got {unobserved_weight}")
    obs = observed.float()
    return obs + (1.0 - obs) * float(unobserved_weight)


def focal_loss(logits: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None, *,
               alpha: float = 0.95, gamma: float = 2.0, balanced: bool = True) -> torch.Tensor:
    """Mean binary focal loss ``-α_t (1 - p_t)^γ log p_t`` (Lin et al. 2017) over the voxels in ``mask``
    (all if None; a float ``mask`` is a weight: ``Σ w·loss / Σ w``; 0 when the mask is empty).

    ``p = σ(logits)``; ``p_t = p`` where target = 1 else ``1 - p``; ``α_t = α`` for positives, ``1 - α``
    for negatives (``balanced``, DenserRadar), or ``α`` for both (``balanced=False``, RPD-Net). Computed
    from logits (log-sigmoid), so it is finite for any logit. Shapes: logits, target, mask alike.
    """
    if logits.shape != target.shape:
        raise ValueError(f"logits {tuple(logits.shape)} and target {tuple(target.shape)} differ in shape")
    if mask is not None and mask.shape != logits.shape:
        raise ValueError(f"mask {tuple(mask.shape)} must have the shape of logits {tuple(logits.shape)}")
    if alpha <= 0 or gamma < 0:
        raise ValueError(f"need alpha > 0 and gamma >= 0, got alpha={alpha}, gamma={gamma}")
    if logits.dtype != torch.float64:  # half-precision logits are scored in float32; float64 stays
        logits = logits.float()
    target = target.to(logits.dtype)
    log_p_t = -F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    p_t = log_p_t.exp()
    alpha_t = target * alpha + (1 - target) * (1 - alpha) if balanced else alpha
    loss = -alpha_t * (1 - p_t).pow(gamma) * log_p_t
    if mask is None:
        return loss.mean()
    m = mask.to(loss.dtype)
    return (loss * m).sum() / m.sum().clamp_min(1.0)


def dice_loss(probabilities: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None, *,
              smooth: float = 1.0) -> torch.Tensor:
    """Soft Dice on probabilities over the whole batch: ``1 - (2 Σ p t + s) / (Σ p + Σ t + s)``,
    sums over the voxels in ``mask`` (a float ``mask`` weighs each voxel's p and t)."""
    p, t = probabilities.float(), target.float()
    if mask is not None:
        m = mask.to(p.dtype)
        p, t = p * m, t * m
    inter = (p * t).sum()
    return 1 - (2 * inter + smooth) / (p.sum() + t.sum() + smooth)


def pyramid_targets(target: torch.Tensor, mask: torch.Tensor, levels: int) -> list[tuple[torch.Tensor, torch.Tensor]]:
    """[(target_i, mask_i)] for i = 0..levels-1: (B, R, E, A) max-pooled by 2^i (ceil mode). A bool mask
    stays bool (observed if any fine voxel is), a float weight is max-pooled as it is."""
    t = target.float().unsqueeze(1)
    is_bool = mask.dtype == torch.bool
    m = mask.float().unsqueeze(1)
    out = [(target.float(), mask if is_bool else mask.float())]
    for _ in range(1, levels):
        t, m = pool2(t), pool2(m)
        out.append((t[:, 0], m[:, 0] > 0 if is_bool else m[:, 0]))
    return out


def _squeeze(logits: torch.Tensor) -> torch.Tensor:
    return logits[:, 0] if logits.dim() == 5 else logits


def hybrid_loss(logits: list[torch.Tensor], target: torch.Tensor, mask: torch.Tensor | None = None, *,
                focal_weight: float = 700.0, alpha: float = 0.95, gamma: float = 2.0, smooth: float = 1.0,
                scale_weight: float = 0.5) -> tuple[torch.Tensor, dict[str, float]]:
    """The paper's loss over ``logits`` (finest first). Returns (loss, parts) where parts holds the
    per-output ``dice_i``, ``focal_i`` (unweighted) as floats for logging."""
    if mask is None:
        mask = torch.ones_like(target, dtype=torch.bool)
    if target.shape != mask.shape:
        raise ValueError(f"target {tuple(target.shape)} and mask {tuple(mask.shape)} differ")
    total = torch.zeros((), device=target.device)
    parts: dict[str, float] = {}
    for i, (lg, (t, m)) in enumerate(zip(logits, pyramid_targets(target, mask, len(logits)))):
        lg = _squeeze(lg)
        if lg.shape != t.shape:
            raise ValueError(f"output {i} has shape {tuple(lg.shape)}, its target {tuple(t.shape)}")
        d = dice_loss(torch.sigmoid(lg.float()), t, m, smooth=smooth)
        f = focal_loss(lg, t, m, alpha=alpha, gamma=gamma)
        total = total + scale_weight ** i * (d + focal_weight * f)
        parts[f"dice_{i}"] = float(d.detach())
        parts[f"focal_{i}"] = float(f.detach())
    return total, parts


def focal_last_loss(logits: list[torch.Tensor], target: torch.Tensor, mask: torch.Tensor | None = None, *,
                    alpha: float = 0.95, gamma: float = 2.0) -> tuple[torch.Tensor, dict[str, float]]:
    """Ablation C: plain focal loss on the last (finest) output only."""
    lg = _squeeze(logits[0])
    if lg.shape != target.shape:
        raise ValueError(f"output has shape {tuple(lg.shape)}, the target {tuple(target.shape)}")
    f = focal_loss(lg, target, mask, alpha=alpha, gamma=gamma)
    return f, {"focal_0": float(f.detach())}
