"""Hybrid loss: hand cases, naive element-wise references, analytic properties."""

from __future__ import annotations

import math

import pytest
import torch

from denserradar.models.losses import (
    dice_loss,
    focal_last_loss,
    focal_loss,
    hybrid_loss,
    pyramid_targets,
    voxel_weights,
)

torch.set_num_threads(1)


# ---------------------------------------------------------------------------------------------- naive references
def naive_focal(logits, target, mask, alpha, gamma):
    total, n = 0.0, 0
    for z, t, m in zip(logits.flatten().tolist(), target.flatten().tolist(), mask.flatten().tolist()):
        if not m:
            continue
        p = 1 / (1 + math.exp(-z))
        pt = p if t == 1 else 1 - p
        at = alpha if t == 1 else 1 - alpha
        total += -at * (1 - pt) ** gamma * math.log(pt)
        n += 1
    return total / max(n, 1)


def naive_dice(prob, target, mask, smooth):
    inter = sp = st = 0.0
    for p, t, m in zip(prob.flatten().tolist(), target.flatten().tolist(), mask.flatten().tolist()):
        if m:
            inter += p * t
            sp += p
            st += t
    return 1 - (2 * inter + smooth) / (sp + st + smooth)


def naive_maxpool(t, s):
    """(B, R, E, A) -> max over s×s×s blocks (ceil: partial blocks at the end)."""
    b, r, e, a = t.shape
    out = torch.zeros(b, -(-r // s), -(-e // s), -(-a // s))
    for i in range(out.shape[1]):
        for j in range(out.shape[2]):
            for k in range(out.shape[3]):
                out[:, i, j, k] = t[:, i * s:(i + 1) * s, j * s:(j + 1) * s, k * s:(k + 1) * s].amax(dim=(1, 2, 3))
    return out


# ---------------------------------------------------------------------------------------------- hand cases
def test_focal_hand_values():
    z, one, zero = torch.zeros(1), torch.ones(1), torch.zeros(1)
    assert focal_loss(z, one, alpha=0.95, gamma=2).item() == pytest.approx(0.95 * 0.25 * math.log(2), rel=1e-6)
    assert focal_loss(z, zero, alpha=0.95, gamma=2).item() == pytest.approx(0.05 * 0.25 * math.log(2), rel=1e-6)


def test_dice_hand_value_on_probabilities():
    p = torch.tensor([1.0, 0.0, 0.5])
    t = torch.tensor([1.0, 0.0, 1.0])
    assert dice_loss(p, t, smooth=0.0).item() == pytest.approx(1 - 3.0 / 3.5)


def test_perfect_prediction_is_near_zero_and_wrong_is_large():
    torch.manual_seed(0)
    target = (torch.rand(2, 8, 4, 6) < 0.2).float()
    perfect = [(target * 2 - 1)[:, None] * 30]  # logits ±30
    loss, parts = hybrid_loss(perfect, target)
    assert loss.item() < 1e-6
    wrong = [-perfect[0]]
    assert hybrid_loss(wrong, target)[0].item() > 10


# ---------------------------------------------------------------------------------------------- references
def test_focal_and_dice_match_naive_references_with_mask():
    torch.manual_seed(1)
    logits = torch.randn(2, 3, 2, 4) * 3
    target = (torch.rand(2, 3, 2, 4) < 0.3).float()
    mask = torch.rand(2, 3, 2, 4) < 0.7
    assert focal_loss(logits, target, mask, alpha=0.8, gamma=1.5).item() == pytest.approx(
        naive_focal(logits, target, mask, 0.8, 1.5), rel=1e-5)
    prob = torch.sigmoid(logits)
    assert dice_loss(prob, target, mask, smooth=1.0).item() == pytest.approx(
        naive_dice(prob, target, mask, 1.0), rel=1e-5)


def test_pyramid_targets_match_naive_maxpool():
    torch.manual_seed(2)
    target = (torch.rand(1, 9, 5, 7) < 0.1).float()
    mask = torch.rand(1, 9, 5, 7) < 0.5
    levels = pyramid_targets(target, mask, 3)
    for i, (t, m) in enumerate(levels):
        torch.testing.assert_close(t, naive_maxpool(target, 2 ** i))
        torch.testing.assert_close(m.float(), naive_maxpool(mask.float(), 2 ** i))


def test_hybrid_is_the_weighted_sum_of_its_parts():
    torch.manual_seed(3)
    target = (torch.rand(2, 8, 4, 6) < 0.2).float()
    logits = [torch.randn(2, 1, 8, 4, 6), torch.randn(2, 1, 4, 2, 3), torch.randn(2, 1, 2, 1, 2)]
    loss, parts = hybrid_loss(logits, target, focal_weight=700, scale_weight=0.5)
    want = sum(0.5 ** i * (parts[f"dice_{i}"] + 700 * parts[f"focal_{i}"]) for i in range(3))
    assert loss.item() == pytest.approx(want, rel=1e-5)
    # each part equals the stand-alone function on the pooled target
    (t1, m1) = pyramid_targets(target, torch.ones_like(target, dtype=torch.bool), 2)[1]
    assert parts["focal_1"] == pytest.approx(focal_loss(logits[1][:, 0], t1).item(), rel=1e-5)


# ---------------------------------------------------------------------------------------------- properties
def test_focal_is_bounded_by_weighted_bce_and_equals_it_at_gamma_zero():
    torch.manual_seed(4)
    z = torch.randn(1000) * 4
    t = (torch.rand(1000) < 0.5).float()
    bce = torch.nn.functional.binary_cross_entropy_with_logits(z, t, reduction="none")
    at = t * 0.7 + (1 - t) * 0.3
    assert focal_loss(z, t, alpha=0.7, gamma=0).item() == pytest.approx((at * bce).mean().item(), rel=1e-5)
    assert focal_loss(z, t, alpha=0.7, gamma=2).item() < (at * bce).mean().item()


def test_masked_voxels_do_not_influence_the_loss():
    torch.manual_seed(5)
    target = (torch.rand(1, 8, 4, 6) < 0.2).float()
    mask = torch.rand(1, 8, 4, 6) < 0.6
    mask |= target.bool()
    logits = torch.randn(1, 1, 8, 4, 6)
    other = logits.clone()
    other[0, 0][~mask[0]] += 10.0
    a = hybrid_loss([logits], target, mask)[0]
    b = hybrid_loss([other], target, mask)[0]
    assert a.item() == pytest.approx(b.item(), rel=1e-6)


def naive_weighted_focal(logits, target, weight, alpha, gamma):
    total = wsum = 0.0
    for z, t, w in zip(logits.flatten().tolist(), target.flatten().tolist(), weight.flatten().tolist()):
        p = 1 / (1 + math.exp(-z))
        pt = p if t == 1 else 1 - p
        at = alpha if t == 1 else 1 - alpha
        total += w * -at * (1 - pt) ** gamma * math.log(pt)
        wsum += w
    return total / wsum


def naive_weighted_dice(prob, target, weight, smooth):
    inter = sp = st = 0.0
    for p, t, w in zip(prob.flatten().tolist(), target.flatten().tolist(), weight.flatten().tolist()):
        inter += w * p * w * t
        sp += w * p
        st += w * t
    return 1 - (2 * inter + smooth) / (sp + st + smooth)


def test_unobserved_weight_matches_naive_references_and_limits():
    torch.manual_seed(8)
    logits = torch.randn(2, 6, 4, 5) * 2
    target = (torch.rand(2, 6, 4, 5) < 0.2).float()
    observed = (torch.rand(2, 6, 4, 5) < 0.6) | target.bool()
    w = voxel_weights(observed, 0.1)
    assert torch.unique(w).tolist() == pytest.approx([0.1, 1.0])
    assert focal_loss(logits, target, w, alpha=0.9, gamma=2).item() == pytest.approx(
        naive_weighted_focal(logits, target, w, 0.9, 2), rel=1e-5)
    prob = torch.sigmoid(logits)
    assert dice_loss(prob, target, w).item() == pytest.approx(naive_weighted_dice(prob, target, w, 1.0), rel=1e-5)
    # weight 0 = the ignore mask, weight 1 = no mask
    lg = [logits.unsqueeze(1)]
    assert hybrid_loss(lg, target, voxel_weights(observed, 0.0))[0].item() == pytest.approx(
        hybrid_loss(lg, target, observed)[0].item(), rel=1e-6)
    assert hybrid_loss(lg, target, voxel_weights(observed, 1.0))[0].item() == pytest.approx(
        hybrid_loss(lg, target, None)[0].item(), rel=1e-6)
    with pytest.raises(ValueError, match="unobserved_weight"):
        voxel_weights(observed, 1.5)


def test_unobserved_weight_penalises_confidence_in_unseen_space():
    """Raising the logits of unobserved negatives raises the loss in proportion to their weight (zero at
    weight 0): a model is no longer free to put points where nothing was seen."""
    torch.manual_seed(9)
    target = (torch.rand(1, 8, 4, 6) < 0.2).float()
    observed = (torch.rand(1, 8, 4, 6) < 0.6) | target.bool()
    logits = torch.randn(1, 1, 8, 4, 6) - 2
    hot = logits.clone()
    hot[0, 0][~observed[0]] += 6.0
    rise = {u: (hybrid_loss([hot], target, voxel_weights(observed, u))[0]
                - hybrid_loss([logits], target, voxel_weights(observed, u))[0]).item() for u in (0.0, 0.05, 0.5)}
    assert rise[0.0] == pytest.approx(0.0, abs=1e-6)
    assert 0 < rise[0.05] < rise[0.5]
    # the pyramid max-pools a weight map (a coarse voxel weighs as its most-observed fine voxel)
    levels = pyramid_targets(target, voxel_weights(observed, 0.05), 2)
    torch.testing.assert_close(levels[1][1], naive_maxpool(voxel_weights(observed, 0.05), 2))


def test_focal_finite_for_extreme_logits_and_gradient_flows():
    z = torch.tensor([-200.0, 200.0, 0.0], requires_grad=True)
    t = torch.tensor([1.0, 0.0, 1.0])
    loss = focal_loss(z, t) + dice_loss(torch.sigmoid(z), t)
    loss.backward()
    assert torch.isfinite(loss) and torch.isfinite(z.grad).all() and z.grad[2] < 0


def test_focal_last_uses_only_the_finest_output():
    target = (torch.rand(1, 8, 4, 6) < 0.2).float()
    logits = [torch.randn(1, 1, 8, 4, 6), torch.randn(1, 1, 4, 2, 3)]
    loss, parts = focal_last_loss(logits, target)
    assert loss.item() == pytest.approx(focal_loss(logits[0][:, 0], target).item()) and list(parts) == ["focal_0"]


def test_shape_mismatch_is_an_error():
    with pytest.raises(ValueError, match="output 0"):
        hybrid_loss([torch.zeros(1, 1, 4, 4, 4)], torch.zeros(1, 8, 8, 8))
