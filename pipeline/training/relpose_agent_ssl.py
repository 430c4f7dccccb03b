"""The paper's self-supervised loss (section 4.4) beside the learned agent's PPO over the frozen network.

The loss trains the visual layers PPO trains, as the paper's trains the encoder its RL shares. Those are the
agent's column map (:attr:`pipeline.models.relpose_agent.RelPoseAgent.view`) over the frozen network's column
features, or, for an agent with ``tuned_top``, its own copy of the network's last encoder block and column map
(:class:`pipeline.models.relpose_agent.TunedTop`) over the frozen trunk's features:

    x1, x2 = strong_aug(x), strong_aug(x)        every view of every panorama drawn on its own (appendix C)
    z1 = g_theta(mean_n h_theta(f(strip(x1))))    f: the frozen part; h: the tuned part (relu(view) or the top)
    z2 = g_omega(mean_n h_omega(f(strip(x2))))    the EMA copies of h and of the projection, no gradient
    L_SSL = InfoNCE(z1, z2), in-batch negatives  equation 4, temperature 0.07, momentum 0.999 (Table 3)

The augmented views are put back into the strip the network reads (:data:`pipeline.relpose.geometry.STRIP_ORDER`),
so the loss sees the features the policy sees. The frozen part does not learn, which bounds what the loss can
change: it is reported beside PPO alone (Table 1 rows 6 and 8 against 5 and 7), not assumed to help.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from pipeline.algos.augment import AugParams, StrongAugment
from pipeline.algos.configs import SSLTrainConfig
from pipeline.algos.ssl import InfoNCEOutput, MomentumContrast, info_nce
from pipeline.models.relpose import RelPoseNet
from pipeline.models.relpose_agent import RelPoseAgent
from pipeline.relpose.geometry import STRIP_ORDER
from pipeline.relpose.pairs import VIEWS
from pipeline.store import Episode


def tuned(agent: RelPoseAgent) -> nn.Module:
    """The agent's visual layers that PPO trains, h_theta: its tuned top when it has one, else its column map."""
    return agent.top if agent.top is not None else agent.view


def column_contrast(agent: RelPoseAgent, cfg: SSLTrainConfig) -> MomentumContrast:
    """What the loss adds to the agent: the online projection g_theta and the EMA branch, copies of the tuned
    layers and of the projection (:class:`pipeline.algos.ssl.MomentumContrast`, as the learner's own SSL)."""
    width = agent.view.in_channels if agent.top is not None else agent.view.out_channels
    return MomentumContrast(tuned(agent), cfg, feature_dim=width)


def stored_views(episodes: list[Episode]) -> torch.Tensor:
    """(sum T, 4, 3, H, W) uint8: every stored step's four views, in the order the steps are labelled."""
    views = np.concatenate([np.stack([ep.data[v] for v in VIEWS], axis=1) for ep in episodes])
    return torch.from_numpy(views).permute(0, 1, 4, 2, 3)


def strips(views: torch.Tensor) -> torch.Tensor:
    """(B, 4, 3, H, W) float views -> (B, 3, H, 4W) strips in STRIP_ORDER, as :func:`to_strip` lays them out."""
    ordered = views[:, list(STRIP_ORDER)]
    b, v, c, h, w = ordered.shape
    return ordered.permute(0, 2, 3, 1, 4).reshape(b, c, h, v * w)


def pooled(layers: nn.Module, frozen: torch.Tensor, rectify: bool) -> torch.Tensor:
    """The tuned layers' output on the frozen part's features, averaged over the strip's columns (section 4.4's
    average pooling over the frames and their pixels): (B, C) for the column map, rectified as the agent reads
    it, or (B, dim) for the top."""
    out = layers(frozen)
    return (torch.relu(out) if rectify else out).mean(-1)


@dataclass
class ColumnSSL:
    """One update's SSL: the loss's modules, the rollout's stored views (one per labelled step) and settings."""

    contrast: MomentumContrast
    net: RelPoseNet
    views: torch.Tensor
    cfg: SSLTrainConfig
    augment: StrongAugment

    def loss(self, agent: RelPoseAgent, batch: torch.Tensor, generator: torch.Generator) -> InfoNCEOutput:
        """Equation 4 on ``cfg.batch_size`` panoramas drawn from the PPO minibatch ``batch`` (step indices)."""
        pick = batch[torch.randperm(len(batch), generator=generator)[: self.cfg.batch_size]]
        panoramas = self.views[pick]
        draws = AugParams.stack([self.augment.sample(panoramas.shape[:2], generator) for _ in range(2)])
        x1, x2 = self.augment.apply(panoramas.expand(2, *panoramas.shape), draws).unbind(0)
        top = agent.top is not None
        frozen = self.net.encoder.trunk if top else self.net.encoder.column_features
        with torch.no_grad():  # the network below the tuned layers is frozen
            f1, f2 = frozen(strips(x1)), frozen(strips(x2))
            z2 = self.contrast.target_projection(pooled(self.contrast.target_encoder, f2, rectify=not top))
        z1 = self.contrast.projection(pooled(tuned(agent), f1, rectify=not top))
        return info_nce(z1, z2, self.cfg.temperature)


def column_ssl(
    contrast: MomentumContrast, net: RelPoseNet, episodes: list[Episode], cfg: SSLTrainConfig, image_size: int
) -> ColumnSSL:
    """The SSL of one PPO update over ``episodes`` (the rollout's, in its step order)."""
    return ColumnSSL(contrast, net, stored_views(episodes), cfg, StrongAugment(mode="inconsistent",
                     image_size=image_size))  # fmt: skip
