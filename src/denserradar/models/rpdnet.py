"""RPD-Net baseline, adapted to 4D radar tensors.

RPD-Net (Cheng et al., "A novel radar point cloud generation method for robot environment perception",
IEEE T-RO 2022) detects real targets in a radar map with a U-Net generator that predicts a per-cell
target probability, trained with a focal loss and, optionally, adversarially against a WGAN critic that
compares "radar map × binarised predicted mask" with "radar map × ground-truth mask".

What is kept from the original (its public description and code):

* input: the radar map min–max normalised per frame, plus CoordConv channels (normalised index
  coordinates in [-1, 1] concatenated to the input);
* generator: U-Net of batch-norm double convolutions (conv → BN → ReLU, twice), max-pool down,
  interpolation up + skip concatenation, a 1×1 output convolution giving logits;
* loss: focal loss ``α (1 - p_t)^γ · BCE`` with α = 1, γ = 2, averaged over cells;
* adversarial mode: critic of strided convolutions + batch-norm + LeakyReLU(0.2); the predicted
  probability is binarised with a straight-through estimator (hard threshold forward, identity
  gradient backward); WGAN training with weight clipping at ±0.01, RMSprop with lr 5e-4 for both
  networks, 5 critic steps per generator step; the generator minimises focal + adversarial term.
  Without the GAN the original uses Adam (lr 5e-4, betas (0.9, 0.99)); so do we.

Adaptations (each also noted where it is implemented):

1. **Input** — RPD-Net sees a 2D range–Doppler map; we feed the Doppler-max log power over
   range × elevation × azimuth (batch key ``log_power_max``, ``(B, R, E, A)``), the same
   preprocessing as DenserRadar up to the Doppler reduction. Min–max is per frame, as in the original.
2. **3D networks** — every 2D layer becomes its 3D counterpart; CoordConv gets three channels
   (range, elevation, azimuth index) instead of two.
3. **Native resolution** — RPD-Net has no super-resolution, so the output is on the radar's native
   grid (``output_factor = 1``), one probability per radar cell.
4. **Any grid size** — K-Radar's native grid (256 × 37 × 107) has odd sizes: pooling uses
   ``ceil_mode`` and skips never pool an axis of length 1; the up path interpolates to the skip's
   exact size (the original pads instead). The critic uses kernel 3 / stride 2 / padding 1 (original:
   kernel 4), which maps any length n ≥ 1 to ceil(n / 2) ≥ 1.
5. **Adversarial distance** — two choices (``adversarial_loss``), both with clipping + RMSprop +
   several critic steps. ``"paired_abs"`` (default) is what RPD-Net's released code does: the critic
   ends on a feature map, real and fake of the *same* radar map are compared element-wise,
   ``d = mean |F(map·gt) - F(map·fake)|``; the critic maximises ``d``, the generator minimises it (a
   conditional, feature-matching flavour of WGAN). ``"wgan"`` is the textbook objective on a
   per-sample score (a 1×1×1 convolution to one channel averaged over space),
   ``d = mean C(map·gt) - mean C(map·fake)``. Real and fake go through the critic in *one* batch
   (RPD-Net makes two calls), so batch-norm statistics are shared: measured, separate calls made the
   ``"wgan"`` score difference ~1e-7 (each batch normalised away its own mean), and an all-empty fake
   batch — the usual state early in training — gets a zero-variance batch of its own whose
   normalisation gradient is ~1/sqrt(eps).
6. **Binarisation threshold** — the original thresholds the *logits* at 0.5; we threshold the
   *probability* at ``binarise_threshold`` (default 0.5 = logit 0), the meaning the description gives.
7. **Clipping after each critic step** — the original clamps before each critic step (so weights are
   unclipped after the last one); we clamp after every critic optimiser step so the Lipschitz
   constraint holds whenever the critic is used.
8. **Critic steps on one batch** — the original draws a fresh batch for every critic step; the
   model-agnostic trainer hands one batch per step, so the critic takes ``critic_steps`` steps on that
   batch (the generator's prediction is computed once; it does not change during critic steps).
9. **Prior bias** — the output bias starts at ``logit(prior_probability)`` (default 0.01), the
   initialisation the focal-loss paper recommends for sparse targets (RPD-Net starts at 0, i.e. p = 0.5).
   With ~1 % occupied cells this avoids a long first phase spent only pushing the background down,
   which matters for the short CPU trainings of the demo.
10. **Adversarial weight** — RPD-Net adds the adversarial term with weight 1. On the synthetic
   benchmark (``benchmarks/rpdnet.md``: 32×8×16 grid, 80 steps) weight 1 swamped the focal loss
   (the straight-through gradient reaches *every* cell in proportion to its power, the focal gradient
   of easy background cells is tiny): targets were never ranked above background (precision@K 0.00
   vs 0.87 without the GAN). Weight 0.1 trains (precision@K 0.92), so it is the default;
   ``adversarial_weight: 1.0`` restores the original.
11. **Supervision** — single-frame LiDAR GT (``denserradar gt ... --window 0 --factor 1``) on the
   native grid; every voxel that is not occupied is a negative (``ignore_unobserved: false``, as
   DenserRadar's default, benchmarks/model.md "Unobserved space"); with ``ignore_unobserved: true`` the
   voxels the GT marks as unobserved are left out of the focal loss (``valid`` mask) and zeroed in both
   critic inputs.
12. **Shared training infrastructure** — the trainer's LR schedule (warm-up + cosine by default) acts on
   both optimisers and ``train.grad_clip_norm`` clips the generator's gradients; RPD-Net trains at a
   constant lr without clipping (``train.schedule: constant``, ``train.grad_clip_norm: null`` restore
   that). No weight decay (RPD-Net has none), whatever ``train.weight_decay`` says.

Shapes: ``B`` batch, ``R, E, A`` range, elevation, azimuth cells of the native grid.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass
from typing import ClassVar

import torch
import torch.nn.functional as F
from pydantic import BaseModel, ValidationError
from torch import nn

from denserradar.models.blocks import coord_channels, float32_logits
from denserradar.errors import ConfigError
from denserradar.models.config import RPDNetConfig
from denserradar.models.task import Task

__all__ = [
    "ADVERSARIAL_LOSSES",
    "DoubleConv3d",
    "GANStepResult",
    "RPDNetConfig",
    "RPDNetCritic",
    "RPDNetGenerator",
    "RPDNetTask",
    "adversarial_distance",
    "binarise_straight_through",
    "clip_weights_",
    "coord_channels",
    "focal_loss",
    "focal_step",
    "gan_step",
    "minmax_normalise",
    "prepare_input",
    "rpdnet_config",
]


# ---------------------------------------------------------------------------------------------- input


def minmax_normalise(log_power: torch.Tensor, *, eps: float = 1e-12) -> torch.Tensor:
    """Min–max normalise each frame to [0, 1] (RPD-Net's per-frame normalisation).

    Args:
        log_power: ``(B, R, E, A)`` radar map (any unit; here Doppler-max log power, dB).
        eps: guard for constant frames (they map to all zeros).

    Returns:
        ``(B, R, E, A)`` tensor, ``(x - min_b) / (max_b - min_b)`` per frame ``b``.
    """
    if log_power.ndim != 4:
        raise ValueError(f"log_power must be (B, R, E, A), got shape {tuple(log_power.shape)}")
    flat = log_power.flatten(1)
    lo = flat.min(dim=1).values.view(-1, 1, 1, 1)
    hi = flat.max(dim=1).values.view(-1, 1, 1, 1)
    return (log_power - lo) / (hi - lo).clamp_min(eps)


def prepare_input(log_power_max: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Build the generator input from the Doppler-max log power.

    Args:
        log_power_max: ``(B, R, E, A)`` Doppler-max log power (batch key ``log_power_max``).

    Returns:
        ``(net_input, radar_map)``: ``net_input`` ``(B, 4, R, E, A)`` = [normalised map, 3 CoordConv
        channels]; ``radar_map`` ``(B, 1, R, E, A)`` the normalised map (what the critic sees).
    """
    if log_power_max.ndim != 4:
        raise ValueError(f"log_power_max must be (B, R, E, A), got shape {tuple(log_power_max.shape)}")
    if not torch.is_floating_point(log_power_max):
        log_power_max = log_power_max.float()
    if not bool(torch.isfinite(log_power_max).all()):
        # min-max normalisation would turn one inf/NaN cell into a NaN frame
        raise ValueError("log_power_max holds non-finite values (floor the power before taking the log)")
    radar_map = minmax_normalise(log_power_max).unsqueeze(1)  # (B, 1, R, E, A)
    b = radar_map.shape[0]
    coords = coord_channels(tuple(radar_map.shape[2:]), device=radar_map.device, dtype=radar_map.dtype)
    coords = coords.unsqueeze(0).expand(b, -1, -1, -1, -1)  # (B, 3, R, E, A)
    return torch.cat([radar_map, coords], dim=1), radar_map


# ---------------------------------------------------------------------------------------------- losses


def focal_loss(logits: torch.Tensor, target: torch.Tensor, *, alpha: float = 1.0, gamma: float = 2.0,
               valid: torch.Tensor | None = None) -> torch.Tensor:
    """Binary focal loss (Lin et al. 2017) as RPD-Net uses it, averaged over (valid) cells.

    ``FL = α (1 - p_t)^γ · BCE(logit, y)``, with ``p_t = exp(-BCE)`` (the probability given to the
    true class). α = 1 weighs both classes equally (no class balancing), as in RPD-Net.

    Args:
        logits: ``(B, R, E, A)`` pre-sigmoid scores.
        target: ``(B, R, E, A)`` 0/1 occupancy (float or bool).
        alpha: weight (> 0). gamma: focusing exponent (>= 0; 0 gives α·BCE).
        valid: optional ``(B, R, E, A)`` bool mask; cells outside it are left out of the mean.

    Returns:
        Scalar tensor: the mean over cells (over valid cells when ``valid`` is given; 0 if none).
    """
    if logits.shape != target.shape:
        raise ValueError(f"logits {tuple(logits.shape)} and target {tuple(target.shape)} differ in shape")
    if alpha <= 0 or gamma < 0:
        raise ValueError(f"need alpha > 0 and gamma >= 0, got alpha={alpha}, gamma={gamma}")
    target = target.to(logits.dtype)
    bce = F.binary_cross_entropy_with_logits(logits, target, reduction="none")
    p_t = torch.exp(-bce)
    loss = alpha * (1.0 - p_t).pow(gamma) * bce
    if valid is None:
        return loss.mean()
    if valid.shape != logits.shape:
        raise ValueError(f"valid {tuple(valid.shape)} must have the shape of logits {tuple(logits.shape)}")
    valid = valid.to(logits.dtype)
    return (loss * valid).sum() / valid.sum().clamp_min(1.0)


def binarise_straight_through(probability: torch.Tensor, *, threshold: float = 0.5) -> torch.Tensor:
    """Hard mask forward, identity gradient backward (straight-through estimator).

    Forward: ``1.0`` where ``probability > threshold`` else ``0.0``. Backward: ``d out / d p = 1``,
    so the critic's gradient reaches the generator although thresholding has zero derivative.

    Args:
        probability: any shape, values in [0, 1].
        threshold: in (0, 1).
    """
    if not 0.0 < threshold < 1.0:
        raise ValueError(f"threshold must be in (0, 1), got {threshold}")
    hard = (probability > threshold).to(probability.dtype)
    # value = hard; gradient flows through the ``probability`` term only.
    return probability + (hard - probability).detach()


@torch.no_grad()
def clip_weights_(module: nn.Module, *, limit: float = 0.01) -> None:
    """Clamp every parameter of ``module`` to ``[-limit, limit]`` in place (WGAN weight clipping).

    All parameters are clipped, batch-norm affine ones included, as in WGAN and RPD-Net.
    """
    if not limit > 0:
        raise ValueError(f"limit must be > 0, got {limit}")
    for p in module.parameters():
        p.clamp_(-limit, limit)


# ---------------------------------------------------------------------------------------------- networks


class DoubleConv3d(nn.Sequential):
    """(3×3×3 conv → BatchNorm → ReLU) × 2; ``(B, C_in, R, E, A) → (B, C_out, R, E, A)``."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__(
            nn.Conv3d(in_channels, out_channels, kernel_size=3, padding=1, bias=False),
            nn.BatchNorm3d(out_channels),
            nn.ReLU(inplace=True),
            nn.Conv3d(out_channels, out_channels, kernel_size=3, padding=1, bias=False),
            nn.BatchNorm3d(out_channels),
            nn.ReLU(inplace=True),
        )


def _pool_kernel(size: tuple[int, ...]) -> tuple[int, ...]:
    # Adaptation 4: never pool an axis of length 1 (elevation can be tiny on coarse grids).
    return tuple(2 if n > 1 else 1 for n in size)


class RPDNetGenerator(nn.Module):
    """3D U-Net generator of RPD-Net: per-cell target logits at the input resolution.

    Args:
        in_channels: input channels (1 normalised map + 3 CoordConv = 4).
        base_width: channels at full resolution; level ``i`` has ``base_width · 2**i``.
        levels: resolution levels (``levels - 1`` max-poolings), >= 1.
        prior_probability: initial output probability everywhere (adaptation 9), in (0, 1).

    ``forward``: ``(B, in_channels, R, E, A) → (B, R, E, A)`` logits, any ``R, E, A >= 1``.
    """

    def __init__(self, *, in_channels: int = 4, base_width: int = 8, levels: int = 3,
                 prior_probability: float = 0.01):
        super().__init__()
        if in_channels < 1 or base_width < 1 or levels < 1:
            raise ValueError(f"need in_channels, base_width, levels >= 1, got {in_channels}, {base_width}, {levels}")
        if not 0.0 < prior_probability < 1.0:
            raise ValueError(f"prior_probability must be in (0, 1), got {prior_probability}")
        widths = [base_width * 2**i for i in range(levels)]
        self.widths = widths
        self.down = nn.ModuleList([DoubleConv3d(in_channels, widths[0])])
        for i in range(1, levels):
            self.down.append(DoubleConv3d(widths[i - 1], widths[i]))
        # Up block i merges level i+1 (upsampled) with the skip of level i.
        self.up = nn.ModuleList([DoubleConv3d(widths[i + 1] + widths[i], widths[i]) for i in range(levels - 1)])
        self.head = nn.Conv3d(widths[0], 1, kernel_size=1)
        nn.init.constant_(self.head.bias, math.log(prior_probability / (1.0 - prior_probability)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 5:
            raise ValueError(f"generator input must be (B, C, R, E, A), got shape {tuple(x.shape)}")
        skips = []
        for i, block in enumerate(self.down):
            if i > 0:
                # ceil_mode keeps the last cell of odd axes (adaptation 4)
                k = _pool_kernel(tuple(x.shape[2:]))
                x = F.max_pool3d(x, kernel_size=k, stride=k, ceil_mode=True)
            x = block(x)
            skips.append(x)
        x = skips.pop()
        for i in reversed(range(len(self.up))):
            skip = skips.pop()
            # trilinear up to the skip's exact size (handles odd sizes; the original pads)
            x = F.interpolate(x, size=skip.shape[2:], mode="trilinear", align_corners=False)
            x = self.up[i](torch.cat([skip, x], dim=1))
        return float32_logits(self.head, x).squeeze(1)  # (B, R, E, A), float32 even under autocast


class RPDNetCritic(nn.Module):
    """Critic of RPD-Net: strided convolutions + batch-norm + LeakyReLU(0.2).

    Args:
        in_channels: channels of the masked radar map (1).
        widths: channels of the strided stages (each maps an axis of length n to ceil(n / 2)).
        score_head: add a 1×1×1 convolution to one channel averaged over space (the textbook WGAN
            critic, ``adversarial_loss="wgan"``); without it the critic returns its last feature map,
            as RPD-Net's does (``"paired_abs"``). Unused parameters would break DDP, hence the switch.

    ``forward``: ``(B, in_channels, R, E, A)`` → ``(B,)`` scores with ``score_head``, else the feature
    map ``(B, widths[-1], r, e, a)`` with ``r = ceil(R / 2**len(widths))`` (likewise e, a).
    """

    def __init__(self, *, in_channels: int = 1, widths: tuple[int, ...] = (8, 16, 32), score_head: bool = False):
        super().__init__()
        widths = tuple(int(w) for w in widths)
        if in_channels < 1 or not widths or min(widths) < 1:
            raise ValueError(f"need in_channels >= 1 and positive widths, got {in_channels}, {widths}")
        layers: list[nn.Module] = []
        c = in_channels
        for w in widths:
            # kernel 3 / stride 2 / pad 1: n -> ceil(n/2) >= 1 for any n >= 1 (adaptation 4)
            layers += [nn.Conv3d(c, w, kernel_size=3, stride=2, padding=1),
                       nn.BatchNorm3d(w), nn.LeakyReLU(0.2, inplace=True)]
            c = w
        self.features = nn.Sequential(*layers)
        self.score = nn.Conv3d(c, 1, kernel_size=1) if score_head else None  # adaptation 5
        self._init_weights()

    def _init_weights(self) -> None:
        # He-normal convolutions, BN gamma ~ N(1, 0.02) as in RPD-Net's critic (clipping then bounds them).
        for m in self.modules():
            if isinstance(m, nn.Conv3d):
                fan_out = math.prod(m.kernel_size) * m.out_channels
                nn.init.normal_(m.weight, 0.0, math.sqrt(2.0 / fan_out))
                if m.bias is not None:
                    nn.init.zeros_(m.bias)
            elif isinstance(m, nn.BatchNorm3d):
                nn.init.normal_(m.weight, 1.0, 0.02)
                nn.init.zeros_(m.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 5:
            raise ValueError(f"critic input must be (B, C, R, E, A), got shape {tuple(x.shape)}")
        features = self.features(x)  # (B, widths[-1], r, e, a)
        if self.score is None:
            return features
        return self.score(features).mean(dim=(1, 2, 3, 4))  # (B,)


ADVERSARIAL_LOSSES = ("paired_abs", "wgan")


def adversarial_distance(critic: nn.Module, real: torch.Tensor, fake: torch.Tensor, *,
                         kind: str = "paired_abs") -> torch.Tensor:
    """The critic's distance ``d`` between real and fake masked maps (adaptation 5).

    The critic maximises it (its loss is ``-d``); the generator minimises it (its adversarial term is
    ``d``; for ``"wgan"`` that has the gradient of the usual ``-mean C(fake)``).

    Args:
        critic: an :class:`RPDNetCritic` (or its DDP wrapper) built with ``score_head = (kind == "wgan")``.
        real: ``(B, 1, R, E, A)`` radar map × GT mask. fake: ``(B, 1, R, E, A)`` radar map × binarised
            prediction, paired with ``real`` sample by sample.
        kind: ``"paired_abs"``: ``mean |F(real) - F(fake)|`` over the critic's feature map (RPD-Net's
            code); ``"wgan"``: ``mean C(real) - mean C(fake)`` over per-sample scores.

    Returns:
        Scalar tensor ``d``.
    """
    if kind not in ADVERSARIAL_LOSSES:
        raise ValueError(f"adversarial loss must be one of {ADVERSARIAL_LOSSES}, got {kind!r}")
    if real.shape != fake.shape:
        raise ValueError(f"real {tuple(real.shape)} and fake {tuple(fake.shape)} must be paired (same shape)")
    # one critic pass over real and fake together (adaptation 5): batch-norm statistics are shared, so an
    # all-empty fake batch (common early in training) cannot give a zero-variance batch of its own
    out_real, out_fake = critic(torch.cat([real, fake], dim=0)).chunk(2, dim=0)
    want_ndim = 5 if kind == "paired_abs" else 1
    if out_real.ndim != want_ndim:
        raise ValueError(f"adversarial loss {kind!r} needs a critic with score_head={kind == 'wgan'} "
                         f"(got output of shape {tuple(out_real.shape)})")
    if kind == "paired_abs":
        return (out_real - out_fake).abs().mean()
    return out_real.mean() - out_fake.mean()


# ---------------------------------------------------------------------------------------------- steps


@dataclass
class GANStepResult:
    """Scalars of one training step (python floats, for logging)."""

    loss: float  # generator total loss (focal + adversarial_weight · adversarial)
    focal: float
    grad_norm: float = float("nan")  # generator gradient norm before clipping (nan when clipping is off)
    adversarial: float = 0.0  # generator's adversarial term d (after the critic steps)
    critic: float = 0.0  # last critic loss -d (before its last update)

    def as_dict(self) -> dict[str, float]:
        return dict(self.__dict__)


def _step(loss: torch.Tensor, optimizer: torch.optim.Optimizer, module: nn.Module,
          grad_clip_norm: float | None) -> float:
    """zero_grad, backward, optional gradient-norm clipping, step; the norm before clipping (or nan)."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    norm = float("nan")
    if grad_clip_norm is not None:
        params = [p for p in module.parameters() if p.grad is not None]
        if params:
            norm = float(torch.nn.utils.clip_grad_norm_(params, grad_clip_norm))
    optimizer.step()
    return norm


def focal_step(generator: nn.Module, optimizer: torch.optim.Optimizer, net_input: torch.Tensor,
               target: torch.Tensor, *, valid: torch.Tensor | None = None, alpha: float = 1.0,
               gamma: float = 2.0, grad_clip_norm: float | None = None,
               autocast=contextlib.nullcontext) -> GANStepResult:
    """One generator step on the focal loss only (RPD-Net without the GAN).

    Args:
        net_input: ``(B, 4, R, E, A)`` from :func:`prepare_input`. target/valid: ``(B, R, E, A)``.
        grad_clip_norm: clip the generator's gradient norm to this (None = off).
        autocast: a context-manager factory wrapped around forward passes (mixed precision).
    """
    generator.train()
    with autocast():
        logits = generator(net_input)
    loss = focal_loss(logits.float(), target, alpha=alpha, gamma=gamma, valid=valid)
    norm = _step(loss, optimizer, generator, grad_clip_norm)
    value = float(loss.detach())
    return GANStepResult(loss=value, focal=value, grad_norm=norm)


def gan_step(generator: nn.Module, critic: nn.Module, generator_optimizer: torch.optim.Optimizer,
             critic_optimizer: torch.optim.Optimizer, net_input: torch.Tensor, radar_map: torch.Tensor,
             target: torch.Tensor, *, valid: torch.Tensor | None = None, critic_steps: int = 5,
             weight_clip: float = 0.01, adversarial_weight: float = 0.1, binarise_threshold: float = 0.5,
             adversarial_loss: str = "paired_abs", alpha: float = 1.0, gamma: float = 2.0,
             grad_clip_norm: float | None = None, autocast=contextlib.nullcontext) -> GANStepResult:
    """One RPD-Net adversarial step: ``critic_steps`` critic updates, then one generator update.

    With ``d`` = :func:`adversarial_distance` between ``map · mask_gt`` and ``map · mask_fake``:
    the critic minimises ``-d``, weights clipped to ``±weight_clip`` after each update; the generator
    minimises ``focal(logits, gt) + adversarial_weight · d`` with ``mask_fake =
    binarise(sigmoid(logits))``; the straight-through binariser carries the critic's gradient to it.

    Args:
        net_input: ``(B, 4, R, E, A)``; radar_map: ``(B, 1, R, E, A)`` (both from :func:`prepare_input`).
        target: ``(B, R, E, A)`` 0/1 GT. valid: optional ``(B, R, E, A)`` bool; where given, both
            the focal loss and the critic's inputs ignore cells outside it (so the critic cannot tell
            real from fake by the unobserved cells the GT leaves empty).
        grad_clip_norm: clip the *generator's* gradient norm (None = off); the critic is bounded by
            weight clipping instead.
        autocast: a context-manager factory wrapped around forward passes (mixed precision).

    Works with DDP-wrapped modules: each network runs ``forward`` only, the generator once, and the
    critic's parameters keep ``requires_grad`` (they receive, and later discard, gradients from the
    generator's loss).
    """
    if critic_steps < 1:
        raise ValueError(f"critic_steps must be >= 1, got {critic_steps}")
    if adversarial_loss not in ADVERSARIAL_LOSSES:
        raise ValueError(f"adversarial_loss must be one of {ADVERSARIAL_LOSSES}, got {adversarial_loss!r}")
    generator.train()
    critic.train()
    keep = None if valid is None else valid.to(radar_map.dtype).unsqueeze(1)  # (B, 1, R, E, A)
    real = radar_map * target.to(radar_map.dtype).unsqueeze(1)
    if keep is not None:
        real = real * keep

    with autocast():
        logits = generator(net_input).float()  # (B, R, E, A); one forward serves all the steps below
    probability = torch.sigmoid(logits)
    fake_mask = binarise_straight_through(probability, threshold=binarise_threshold).unsqueeze(1)
    fake = radar_map * fake_mask
    if keep is not None:
        fake = fake * keep

    # ---- critic: the generator is fixed during these steps, so its detached output is reused
    fake_detached = fake.detach()
    critic_loss = torch.zeros(())
    for _ in range(critic_steps):
        with autocast():
            critic_loss = -adversarial_distance(critic, real, fake_detached, kind=adversarial_loss).float()
        _step(critic_loss, critic_optimizer, critic, None)
        clip_weights_(critic, limit=weight_clip)  # adaptation 7: after every step

    # ---- generator: focal + adversarial (the critic's gradients from this backward are discarded)
    with autocast():
        adversarial = adversarial_distance(critic, real, fake, kind=adversarial_loss).float()
    focal = focal_loss(logits, target, alpha=alpha, gamma=gamma, valid=valid)
    loss = focal + adversarial_weight * adversarial
    norm = _step(loss, generator_optimizer, generator, grad_clip_norm)
    critic_optimizer.zero_grad(set_to_none=True)
    return GANStepResult(loss=float(loss.detach()), focal=float(focal.detach()), grad_norm=norm,
                         adversarial=float(adversarial.detach()), critic=float(critic_loss.detach()))


# ---------------------------------------------------------------------------------------------- config


def rpdnet_config(model_config) -> RPDNetConfig:
    """The RPD-Net section of a model config: ``model_config.rpdnet`` (as an object or a dict), or
    ``model_config`` itself if it is an :class:`RPDNetConfig`, else the defaults.

    Raises:
        ConfigError: the section has unknown keys or invalid values (named in the message).
    """
    if isinstance(model_config, RPDNetConfig):
        return model_config
    section = getattr(model_config, "rpdnet", None)
    if section is None:
        return RPDNetConfig()
    if isinstance(section, RPDNetConfig):
        return section
    if isinstance(section, BaseModel):
        section = section.model_dump()
    try:
        return RPDNetConfig.model_validate(section)
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(str(p) for p in e['loc'])}: {e['msg']}" for e in exc.errors())
        raise ConfigError(f"invalid model.rpdnet config: {problems}") from exc


# ---------------------------------------------------------------------------------------------- task


class RPDNetTask(Task):
    """RPD-Net's training task (registry name ``"rpdnet"``): native-grid probabilities (output_factor 1).

    Batch keys used: ``log_power_max`` (B, R, E, A), ``target`` (B, R, E, A), ``mask`` (B, R, E, A)
    (when ``ignore_unobserved``); ``input`` (the per-Doppler normalised tensor) is not used — RPD-Net
    sees only the Doppler-max map (adaptation 1), so ``doppler_bins`` does not change the network.

    Modules: ``"model"`` (generator) and, with the GAN, ``"critic"``. Optimizers: RMSprop for both with
    the GAN (RPD-Net), Adam(betas 0.9, 0.99) for the generator without it (RPD-Net's non-GAN setting);
    no weight decay (RPD-Net has none). ``train.grad_clip_norm`` applies to the generator only.
    """

    name = "rpdnet"
    output_factor = 1  # adaptation 3: no super-resolution; the model config's output_factor is ignored
    # RPD-Net's supervision is single-frame LiDAR: GT built with ``--window 0`` (a trainer may check the
    # GT meta's "window" against this; not part of the base Task interface)
    expected_gt_window: ClassVar[int | None] = 0

    def __init__(self, model_config, train_config, *, doppler_bins: int, device="cpu"):
        super().__init__(model_config, train_config, doppler_bins=doppler_bins, device=device)
        self.config = rpdnet_config(model_config)
        c = self.config
        self.generator = RPDNetGenerator(in_channels=4, base_width=c.base_width, levels=c.levels,
                                         prior_probability=c.prior_probability)
        self.critic = (RPDNetCritic(in_channels=1, widths=tuple(c.critic_widths),
                                    score_head=c.adversarial_loss == "wgan") if c.use_gan else None)
        if self.critic is not None:
            clip_weights_(self.critic, limit=c.weight_clip)  # the constraint holds from the start

    def modules(self) -> dict[str, nn.Module]:
        if self.critic is None:
            return {"model": self.generator}
        return {"model": self.generator, "critic": self.critic}

    @property
    def lr(self) -> float:
        return self.config.lr if self.config.lr is not None else float(self.train_config.lr)

    def build_optimizers(self) -> dict[str, torch.optim.Optimizer]:
        if self.critic is None:
            return {"model": torch.optim.Adam(self.generator.parameters(), lr=self.lr, betas=(0.9, 0.99))}
        return {"model": torch.optim.RMSprop(self.generator.parameters(), lr=self.lr),
                "critic": torch.optim.RMSprop(self.critic.parameters(), lr=self.lr)}

    # ------------------------------------------------------------------ batch handling
    def inputs(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        """``(net_input (B, 4, R, E, A), radar_map (B, 1, R, E, A))`` on the device."""
        if "log_power_max" not in batch:
            raise ValueError("RPD-Net needs the batch key 'log_power_max' (B, R, E, A)")
        net_input, radar_map = prepare_input(batch["log_power_max"].to(self.device, non_blocking=True).float())
        return self.prepare(net_input), radar_map

    def targets(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor | None]:
        """``(target (B, R, E, A) float, valid (B, R, E, A) bool or None)`` on the device."""
        target = batch["target"].to(self.device, non_blocking=True).float()
        valid = None
        if self.config.ignore_unobserved and batch.get("mask") is not None:
            valid = batch["mask"].to(self.device, non_blocking=True).bool()
        return target, valid

    # ------------------------------------------------------------------ Task interface
    def training_step(self, batch: dict, step: int) -> dict[str, float]:
        c = self.config
        net_input, radar_map = self.inputs(batch)
        target, valid = self.targets(batch)
        if target.shape != radar_map.shape[:1] + radar_map.shape[2:]:
            raise ValueError(f"target {tuple(target.shape)} is not on the native grid "
                             f"{tuple(radar_map.shape[2:])}: build GT with --factor 1")
        common = {"valid": valid, "alpha": c.focal_alpha, "gamma": c.focal_gamma,
                  "grad_clip_norm": self.grad_clip_norm, "autocast": self.autocast}
        if self.critic is None:
            result = focal_step(self.net("model"), self.optimizers["model"], net_input, target, **common)
        else:
            result = gan_step(self.net("model"), self.net("critic"), self.optimizers["model"],
                              self.optimizers["critic"], net_input, radar_map, target,
                              critic_steps=c.critic_steps, weight_clip=c.weight_clip,
                              adversarial_weight=c.adversarial_weight, binarise_threshold=c.binarise_threshold,
                              adversarial_loss=c.adversarial_loss, **common)
        logs = result.as_dict()
        if self.critic is None:
            logs.pop("adversarial")
            logs.pop("critic")
        return logs

    @torch.no_grad()
    def validation_step(self, batch: dict) -> dict[str, float]:
        net_input, _ = self.inputs(batch)
        target, valid = self.targets(batch)
        with self.autocast():
            logits = self.generator(net_input).float()
        focal = float(focal_loss(logits, target, alpha=self.config.focal_alpha, gamma=self.config.focal_gamma,
                                 valid=valid))
        return {"loss": focal, "focal": focal}

    @torch.no_grad()
    def predict(self, batch: dict) -> torch.Tensor:
        """``(B, R, E, A)`` float32 target probabilities on the native grid."""
        net_input, _ = self.inputs(batch)
        with self.autocast():
            logits = self.generator(net_input)
        return torch.sigmoid(logits.float())
