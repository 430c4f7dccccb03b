"""Value heads: scalar regression (the paper's and CleanRL's default) or categorical HL-Gauss.

HL-Gauss (Farebrother et al. 2024, "Stop Regressing") turns value regression into classification over fixed
bins: the target for a scalar return y is the probability mass a Gaussian N(y, sigma^2) puts in each bin, the
loss is cross-entropy against that histogram, and the value is the expectation of the predicted distribution.
The IceMaze seed ("Key Analysis") proposes treating the value as classification; this is that fix.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from pipeline.config import ConfigError
from pipeline.models.encoders import layer_init


class ScalarValueHead(nn.Module):
    """Linear layer to one number; ``forward`` returns (N,) values, which are also the raw output."""

    kind = "scalar"

    def __init__(self, in_features: int) -> None:
        super().__init__()
        self.linear = layer_init(nn.Linear(in_features, 1), std=1.0)  # CleanRL: critic head std 1

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return self.linear(h).squeeze(-1)

    def value(self, out: torch.Tensor) -> torch.Tensor:
        return out


def hl_gauss_target(values: torch.Tensor, bin_edges: torch.Tensor, sigma: float) -> torch.Tensor:
    """Histogram of N(value, sigma^2) over the bins: CDF differences at the edges, renormalised to sum to 1.

    Deviation: values outside [edges[0], edges[-1]] are clamped first (their reference code does not clamp;
    far outside the support its normaliser underflows to 0/0). values: (...,) -> (..., num_bins).
    """
    y = values.clamp(bin_edges[0], bin_edges[-1]).unsqueeze(-1)
    cdf = 0.5 * (1.0 + torch.erf((bin_edges - y) / (math.sqrt(2.0) * sigma)))
    mass = cdf[..., 1:] - cdf[..., :-1]
    total = cdf[..., -1:] - cdf[..., :1]  # mass inside the support, the normaliser in their reference code
    return mass / total


def hl_gauss_expectation(logits: torch.Tensor, bin_centers: torch.Tensor) -> torch.Tensor:
    """Scalar value of a categorical prediction: sum_i softmax(logits)_i * center_i."""
    return (torch.softmax(logits, dim=-1) * bin_centers).sum(-1)


def hl_gauss_loss(
    logits: torch.Tensor, target_values: torch.Tensor, bin_edges: torch.Tensor, sigma: float
) -> torch.Tensor:
    """Per-element cross-entropy between predicted logits (..., bins) and the HL-Gauss target of (...,)
    values."""
    target = hl_gauss_target(target_values, bin_edges, sigma)
    return -(target * F.log_softmax(logits, dim=-1)).sum(-1)


class HLGaussValueHead(nn.Module):
    """Linear layer to ``num_bins`` logits over [v_min, v_max]; sigma defaults to 0.75 bin widths (their
    choice)."""

    kind = "hl_gauss"

    def __init__(
        self,
        in_features: int,
        v_min: float = -10.0,
        v_max: float = 10.0,
        num_bins: int = 51,
        sigma_ratio: float = 0.75,
    ) -> None:
        super().__init__()
        if not v_max > v_min:
            raise ConfigError(f"value_head v_max={v_max} must be greater than v_min={v_min}; widen the range")
        if num_bins < 2:
            raise ConfigError(f"value_head num_bins={num_bins} must be at least 2; the default is 51")
        if not sigma_ratio > 0:
            raise ConfigError(f"value_head sigma_ratio={sigma_ratio} must be > 0; Farebrother et al. use 0.75")
        self.linear = layer_init(nn.Linear(in_features, num_bins), std=0.01)  # start near uniform
        edges = torch.linspace(v_min, v_max, num_bins + 1)
        self.register_buffer("bin_edges", edges, persistent=False)
        self.register_buffer("bin_centers", 0.5 * (edges[1:] + edges[:-1]), persistent=False)
        self.sigma = sigma_ratio * (v_max - v_min) / num_bins

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return self.linear(h)

    def value(self, out: torch.Tensor) -> torch.Tensor:
        return hl_gauss_expectation(out, self.bin_centers)

    def loss(self, logits: torch.Tensor, target_values: torch.Tensor) -> torch.Tensor:
        """Per-element cross-entropy (no mean: the PPO code applies the padding mask)."""
        return hl_gauss_loss(logits, target_values, self.bin_edges, self.sigma)


def build_value_head(
    kind: str,
    in_features: int,
    v_min: float = -10.0,
    v_max: float = 10.0,
    num_bins: int = 51,
    sigma_ratio: float = 0.75,
) -> ScalarValueHead | HLGaussValueHead:
    """``kind`` is "scalar" (default everywhere) or "hl_gauss"."""
    if kind == "scalar":
        return ScalarValueHead(in_features)
    if kind == "hl_gauss":
        return HLGaussValueHead(in_features, v_min, v_max, num_bins, sigma_ratio)
    raise ConfigError(f"value_head={kind!r} is not known; use 'scalar' or 'hl_gauss'")
