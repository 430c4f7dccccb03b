"""The paper's self-supervised auxiliary loss (section 4.4, Figure 2 right), in MoCo v2's style.

Given a batch of panoramas x (B, V, 3, H, W):
    x1, x2 = strong_aug(x), strong_aug(x)            independently drawn per view and per copy (appendix C)
    z1 = g_theta(mean_v f_theta(x1_v))               online encoder (shared with RL) + projection
    z2 = g_omega(mean_v f_omega(x2_v))               EMA encoder + EMA projection, no gradient
    L_SSL = InfoNCE(z1, z2) with in-batch negatives  equation 4, temperature 0.07 (Table 3)
and after each optimiser step omega <- m * omega + (1 - m) * theta, m = 0.999 (Table 3).
MoCo v2 is Chen et al. 2020b.
"""

from __future__ import annotations

import copy
from typing import NamedTuple

import torch
from torch import nn
from torch.nn import functional as F

from pipeline.algos.augment import AugParams, ImageAugment
from pipeline.algos.configs import SSLConfig


class InfoNCEOutput(NamedTuple):
    loss: torch.Tensor  # scalar, differentiable
    accuracy: torch.Tensor  # top-1 contrastive accuracy: fraction of queries whose own key scores highest


def info_nce(queries: torch.Tensor, keys: torch.Tensor, temperature: float = 0.07) -> InfoNCEOutput:
    """InfoNCE (van den Oord et al. 2018), equation 4: query i's positive is key i, the other keys in the
    batch are its negatives. Both are L2-normalised first, as in MoCo, so the dot products are cosines.
    queries, keys: (N, D)."""
    q = F.normalize(queries, dim=1)
    k = F.normalize(keys, dim=1)
    logits = q @ k.T / temperature  # (N, N): row i, column j = z1_i . z2_j / tau
    labels = torch.arange(q.shape[0], device=q.device)
    loss = F.cross_entropy(logits, labels)
    with torch.no_grad():
        accuracy = (logits.argmax(dim=1) == labels).float().mean()
    return InfoNCEOutput(loss, accuracy)


@torch.no_grad()
def ema_update(target: nn.Module, online: nn.Module, momentum: float = 0.999) -> None:
    """omega <- m * omega + (1 - m) * theta for every parameter; buffers are copied (MoCo v2)."""
    for t, o in zip(target.parameters(), online.parameters(), strict=True):
        t.mul_(momentum).add_(o.detach(), alpha=1.0 - momentum)
    for t, o in zip(target.buffers(), online.buffers(), strict=True):
        t.copy_(o)


class ProjectionHead(nn.Module):
    """MoCo v2's MLP head: Linear(d, hidden) - ReLU - Linear(hidden, out)."""

    def __init__(self, in_dim: int, hidden_dim: int, out_dim: int) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(in_dim, hidden_dim), nn.ReLU(inplace=True), nn.Linear(hidden_dim, out_dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class MomentumContrast(nn.Module):
    """What SSL adds to the agent: the online projection g_theta and the EMA branch (f_omega, g_omega).

    The online encoder f_theta is the agent's own, passed to :func:`ssl_loss` at call time and not registered
    here, so the optimiser and checkpoints hold it once. The EMA branch starts as a copy of the online one.
    ``feature_dim`` is the pooled features' width, ``encoder.feature_dim`` unless given (for an encoder that is
    a few layers with no such attribute).
    """

    def __init__(self, encoder: nn.Module, cfg: SSLConfig | None = None, feature_dim: int | None = None) -> None:
        super().__init__()
        cfg = cfg or SSLConfig()
        feature_dim = int(encoder.feature_dim if feature_dim is None else feature_dim)
        hidden = cfg.projection_hidden or feature_dim
        self.projection = ProjectionHead(feature_dim, hidden, cfg.projection_dim)
        self.target_encoder = copy.deepcopy(encoder).requires_grad_(False)
        self.target_projection = copy.deepcopy(self.projection).requires_grad_(False)
        self.momentum = cfg.momentum

    def update_target(self, encoder: nn.Module) -> None:
        """EMA step for encoder and projection; call after every optimiser step."""
        ema_update(self.target_encoder, encoder, self.momentum)
        ema_update(self.target_projection, self.projection, self.momentum)


def encode_panorama(encoder: nn.Module, images: torch.Tensor) -> torch.Tensor:
    """(B, V, 3, H, W) -> (B, d): each view encoded, then averaged over the V views (section 4.4, z-bar)."""
    b, v = images.shape[:2]
    return encoder(images.flatten(0, 1)).view(b, v, -1).mean(dim=1)


def ssl_loss(
    panoramas: torch.Tensor,
    encoder: nn.Module,
    ssl: MomentumContrast,
    augment: ImageAugment,
    generator: torch.Generator,
    temperature: float = 0.07,
) -> InfoNCEOutput:
    """Section 4.4's loss on a batch of panoramas (B, V, 3, H, W), uint8 or float in [0, 1].

    Two strong augmentations are drawn independently for every view of every panorama from ``generator``; the
    first copy goes through the online encoder + projection (gradients reach the encoder shared with RL), the
    second through the EMA branch without gradient. Needs B >= 2 for there to be negatives.
    """
    if panoramas.shape[0] < 2:
        raise ValueError("ssl_loss needs at least 2 panoramas: the other panoramas are the negatives")
    draw_shape = panoramas.shape[:2]  # (B, V): one independent draw per view (section 4.4)
    draws = AugParams.stack([augment.sample(draw_shape, generator) for _ in range(2)])  # (2, B, V)
    # Both copies in one call: its chunks share colour-op orders across twice the images (5-9% faster here),
    # and each image's pixels depend on its own draw only, so x1 and x2 are what two calls would give.
    x1, x2 = augment.apply(panoramas.expand(2, *panoramas.shape), draws).unbind(0)
    z1 = ssl.projection(encode_panorama(encoder, x1))
    with torch.no_grad():
        z2 = ssl.target_projection(encode_panorama(ssl.target_encoder, x2))
    return info_nce(z1, z2, temperature)
