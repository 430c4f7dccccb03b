"""The relative-pose loss (cross-entropy against Gaussian-smoothed bins) and the read-out of a prediction.

Classifying into bins and smoothing the target (HL-Gauss: Imani & White 2018, Farebrother et al. 2024) keeps a
multi-modal belief (the goal is behind me or ahead of me) instead of averaging it into a wrong angle, and the
read-out takes the strongest mode, refined by the circular mean of the bins around it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from pipeline.models.relpose import RelPoseLogits

MIN_BEARING_DISTANCE = 0.3  # metres: nearer than this B's direction is not defined by anything a panorama shows


@dataclass
class PairTargets:
    """Targets of P pairs: fractional bearing column and yaw shift (in [0, N)), distance in metres."""

    bearing_column: torch.Tensor
    yaw_shift: torch.Tensor
    distance: torch.Tensor


def circular_soft_target(position: torch.Tensor, bins: int, sigma: float) -> torch.Tensor:
    """(P,) fractional bin positions -> (P, bins) a wrapped Gaussian of ``sigma`` bins around each, summing to 1."""
    j = torch.arange(bins, dtype=position.dtype, device=position.device)
    delta = torch.remainder(j[None] - position[:, None] + bins / 2, bins) - bins / 2
    w = torch.exp(-0.5 * (delta / sigma) ** 2)
    return w / w.sum(-1, keepdim=True)


def interval_soft_target(value: torch.Tensor, bins: int, high: float, sigma: float) -> torch.Tensor:
    """(P,) values in [0, high] -> (P, bins): a Gaussian of ``sigma`` bin widths integrated over each bin."""
    edges = torch.linspace(0.0, high, bins + 1, dtype=value.dtype, device=value.device)
    width = high / bins
    cdf = 0.5 * (1 + torch.erf((edges[None] - value[:, None]) / (sigma * width * math.sqrt(2))))
    mass = (cdf[:, 1:] - cdf[:, :-1]).clamp_min(1e-12)
    return mass / mass.sum(-1, keepdim=True)


def _soft_ce(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return -(target * F.log_softmax(logits, dim=-1)).sum(-1)


def relpose_loss(
    logits: RelPoseLogits, targets: PairTargets, max_distance: float, yaw_weight: float = 0.5, sigma: float = 0.75
) -> tuple[torch.Tensor, dict[str, float]]:
    """The mean over pairs of each pair's loss (so a batch of pairs is exactly the pairs taken one by one), and
    its parts. Bearing counts only for pairs at least :data:`MIN_BEARING_DISTANCE` apart."""
    n, k = logits.bearing.shape[-1], logits.distance.shape[-1]
    has_bearing = (targets.distance >= MIN_BEARING_DISTANCE).to(logits.bearing.dtype)
    bearing = _soft_ce(logits.bearing, circular_soft_target(targets.bearing_column, n, sigma)) * has_bearing
    yaw = _soft_ce(logits.yaw, circular_soft_target(targets.yaw_shift, n, sigma))
    distance = targets.distance.clamp(0.0, max_distance)
    dist = _soft_ce(logits.distance, interval_soft_target(distance, k, max_distance, sigma))
    total = (bearing + dist + yaw_weight * yaw).mean()
    parts = {"bearing": bearing.mean().item(), "distance": dist.mean().item(), "yaw": yaw.mean().item()}
    return total, parts


def circular_peak(logits: torch.Tensor, window: int = 2) -> torch.Tensor:
    """(P, N) logits -> (P,) fractional bin of the strongest mode: the circular mean of the probabilities within
    ``window`` bins of the most likely one."""
    n = logits.shape[-1]
    probs = torch.softmax(logits, dim=-1)
    top = probs.argmax(-1)
    offsets = torch.arange(-window, window + 1, device=logits.device)
    idx = torch.remainder(top[:, None] + offsets[None], n)
    w = probs.gather(1, idx)
    angle = 2 * math.pi * idx.to(probs.dtype) / n
    mean = torch.atan2((w * torch.sin(angle)).sum(-1), (w * torch.cos(angle)).sum(-1))
    return torch.remainder(mean * n / (2 * math.pi), n)


def expected_distance(logits: torch.Tensor, max_distance: float) -> torch.Tensor:
    """(P, K) logits -> (P,) the expected distance over the bins' centres."""
    k = logits.shape[-1]
    centres = (torch.arange(k, dtype=logits.dtype, device=logits.device) + 0.5) * max_distance / k
    return (torch.softmax(logits, dim=-1) * centres).sum(-1)
