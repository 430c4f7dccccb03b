"""A learned ImageNav policy over a frozen relative-pose network (:class:`pipeline.models.relpose.RelPoseNet`).

Its inputs, per step:

- ``columns``: the frozen network's column features of the current panorama, (dim, N): what lies in each
  direction around the agent (walls, doorways, open floor), in the agent's own frame;
- ``context``: a vector of what the network says of the goal and of the agent's own recent past, built by
  :func:`pipeline.relpose.agent.context_vector` (the bearing and distance distributions for the goal panorama,
  their read-outs, the goal fused over the episode by dead reckoning, the previous action, whether it was
  blocked).

With ``tuned_top`` the column features are the agent's own: a copy of the network's last encoder block and column
map (:class:`TunedTop`) over the frozen trunk's features, which PPO (and the self-supervised loss) may tune while
the goal's read-out stays the frozen network's. It starts as the network's, so it acts as the agent it starts from.

A per-column linear map shrinks the column features (their direction kept: column k is always the same
bearing), and an MLP turns both into action logits. The network stays frozen, so its direction and distance
estimates, learned from millions of stored pairs, are not traded away by the far fewer action labels; and its
features can be computed once per stored frame.
"""

from __future__ import annotations

import copy

import torch
from torch import nn

from pipeline.envs.imagenav.actions import NUM_ACTIONS
from pipeline.models.recorded import records_kwargs
from pipeline.models.relpose import RelPoseNet, StripEncoder, encoder_top


class TunedTop(nn.Module):
    """A trainable copy of a strip encoder's last conv block and column map: frozen trunk features (float16, as
    stored) -> (B, dim, N) column features."""

    def __init__(self, encoder: StripEncoder):
        super().__init__()
        self.block = copy.deepcopy(encoder.convs[-1]).requires_grad_(True)
        self.columns = copy.deepcopy(encoder.columns).requires_grad_(True)

    def start_from(self, encoder: StripEncoder) -> None:
        """Take the encoder's own weights: the agent then reads exactly the frozen network's column features."""
        self.block.load_state_dict(encoder.convs[-1].state_dict())
        self.columns.load_state_dict(encoder.columns.state_dict())

    def forward(self, trunk: torch.Tensor) -> torch.Tensor:
        return encoder_top(self.block, self.columns, trunk.float())


class RelPoseAgent(nn.Module):
    """Action logits from the frozen network's features of the current panorama and a context vector."""

    @records_kwargs
    def __init__(
        self,
        relpose: dict,
        context_dim: int,
        view_channels: int = 8,
        hidden: int = 256,
        critic: bool = False,
        tuned_top: bool = False,
        memory: dict | None = None,
    ):
        super().__init__()
        # The settings of its confidence-weighted goal memory (pipeline.relpose.agent.ConfidentMemory.to_dict), or
        # None for the fixed-rate one: what its context vector's inputs were computed by, kept with its weights.
        self.memory = memory
        self.relpose = RelPoseNet(**relpose).requires_grad_(False).eval()
        self.top = TunedTop(self.relpose.encoder) if tuned_top else None
        dim = int(relpose.get("dim", 64))
        self.view = nn.Conv1d(dim, view_channels, 1)
        self.mlp = nn.Sequential(
            nn.Linear(view_channels * self.relpose.columns + context_dim, hidden),
            nn.ReLU(),
            nn.Linear(hidden, hidden),
            nn.ReLU(),
            nn.Linear(hidden, NUM_ACTIONS),
        )
        # PPO's value estimate, an MLP of its own on the same inputs: warming it up (or learning it at all) never
        # moves the cloned actor. None for an agent that only imitates.
        self.critic = None
        if critic:
            self.critic = nn.Sequential(
                nn.Linear(view_channels * self.relpose.columns + context_dim, hidden), nn.ReLU(), nn.Linear(hidden, 1)
            )

    def train(self, mode: bool = True) -> RelPoseAgent:
        super().train(mode)
        self.relpose.eval()  # frozen: always in inference mode
        return self

    @torch.no_grad()
    def trunk(self, strips: torch.Tensor) -> torch.Tensor:
        """(B, H, 4H, 3) uint8 strips -> the frozen trunk's features, float16 (what a stored step keeps)."""
        return self.relpose.encoder.trunk(strips.permute(0, 3, 1, 2).float().div_(255.0)).half()

    def inputs(self, columns: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """The MLPs' input: the shrunk column features beside the context."""
        return torch.cat([torch.relu(self.view(columns.float())).flatten(1), context], dim=1)

    def forward(self, columns: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """(P, dim, N) column features and (P, context_dim) context -> (P, NUM_ACTIONS) action logits."""
        return self.mlp(self.inputs(columns, context))

    def value(self, columns: torch.Tensor, context: torch.Tensor) -> torch.Tensor:
        """(P,) the critic's value of each step; the column map is the actor's, read without its gradient."""
        if self.critic is None:
            raise ValueError("this RelPoseAgent has no critic (built with critic=False)")
        return self.critic(self.inputs(columns, context).detach())[:, 0]

    def load_actor(self, state: dict[str, torch.Tensor]) -> None:
        """Load another agent's actor (and frozen network), whose context may be shorter than this one's: the
        inputs it lacked, at the context's end, get zero weight, so this agent acts exactly as that one did
        until training gives them weight. A critic it lacks is left as built."""
        state = dict(state)
        w, own = state.get("mlp.0.weight"), self.mlp[0].weight
        if w is not None and w.shape[1] < own.shape[1]:
            state["mlp.0.weight"] = torch.cat([w, w.new_zeros(w.shape[0], own.shape[1] - w.shape[1])], dim=1)
        self.load_state_dict(state, strict=False)

    def actor_parameters(self) -> list[nn.Parameter]:
        """What imitation and the actor's PPO step train: everything but the frozen network and the critic (the
        tuned top included)."""
        return [p for name, p in self.named_parameters() if p.requires_grad and not name.startswith("critic.")]
