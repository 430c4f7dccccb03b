"""A learned ImageNav policy over a frozen relative-pose network (:class:`pipeline.models.relpose.RelPoseNet`).

Its inputs, per step:

- ``columns``: the frozen network's column features of the current panorama, (dim, N): what lies in each
  direction around the agent (walls, doorways, open floor), in the agent's own frame;
- ``context``: a vector of what the network says of the goal and of the agent's own recent past, built by
  :func:`pipeline.relpose.agent.context_vector` (the bearing and distance distributions for the goal panorama,
  their read-outs, the goal fused over the episode by dead reckoning, the previous action, whether it was
  blocked).

A per-column linear map shrinks the column features (their direction kept: column k is always the same
bearing), and an MLP turns both into action logits. The network stays frozen, so its direction and distance
estimates, learned from millions of stored pairs, are not traded away by the far fewer action labels; and its
features can be computed once per stored frame.
"""

from __future__ import annotations

import torch
from torch import nn

from pipeline.envs.imagenav.actions import NUM_ACTIONS
from pipeline.models.relpose import RelPoseNet


class RelPoseAgent(nn.Module):
    """Action logits from the frozen network's features of the current panorama and a context vector."""

    def __init__(self, relpose: dict, context_dim: int, view_channels: int = 8, hidden: int = 256):
        super().__init__()
        self.kwargs = {"relpose": dict(relpose), "context_dim": context_dim, "view_channels": view_channels,
                       "hidden": hidden}  # fmt: skip
        self.relpose = RelPoseNet(**relpose).requires_grad_(False).eval()
        dim = int(relpose.get("dim", 64))
        self.view = nn.Conv1d(dim, view_channels, 1)
        self.mlp = nn.Sequential(
            nn.Linear(view_channels * self.relpose.columns + context_dim, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, NUM_ACTIONS),
        )

    def train(self, mode: bool = True) -> RelPoseAgent:
        super().train(mode)
        self.relpose.eval()  # frozen: always in inference mode
        return self

    def forward(self, columns: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """(P, dim, N) column features and (P, context_dim) context -> (P, NUM_ACTIONS) action logits."""
        view = torch.relu(self.view(columns.float())).flatten(1)
        return self.mlp(torch.cat([view, context], dim=1))
