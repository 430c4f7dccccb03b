"""Running observation normalisation whose statistics live in the agent's ``state_dict``.

The statistics are registered buffers, so a checkpoint's ``model.safetensors`` carries them and an actor loading
the checkpoint normalises exactly as the learner did: the log-prob replay holds. The learner updates them from an
iteration's stored observations *after* its PPO epochs (:meth:`RunningNorm.update`), so within an iteration the
behaviour policy and the learner use the same statistics, and the next checkpoint ships the new ones.
"""

from __future__ import annotations

import torch
from torch import nn

CLIP = 10.0  # normalised values beyond this many standard deviations are clipped (as SB3's VecNormalize)
EPS = 1e-8


class RunningNorm(nn.Module):
    """(x - mean) / std over the last dim, with mean and variance merged over all updates (Chan et al.)."""

    def __init__(self, dim: int, enabled: bool = True) -> None:
        super().__init__()
        self.enabled = enabled
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merge the statistics of ``x`` (..., dim) into the running ones."""
        x = x.reshape(-1, self.mean.shape[0]).double()
        n = x.shape[0]
        if not self.enabled or n == 0:
            return
        mean, var = x.mean(0), x.var(0, unbiased=False)
        total = self.count + n
        delta = mean - self.mean
        self.var.copy_((self.var * self.count + var * n + delta.square() * self.count * n / total) / total)
        self.mean.add_(delta * n / total)
        self.count.copy_(total)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.enabled or self.count == 0:
            return x
        std = (self.var + EPS).sqrt().to(x.dtype)
        return ((x - self.mean.to(x.dtype)) / std).clamp(-CLIP, CLIP)
