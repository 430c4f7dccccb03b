"""The paper's general-purpose ImageNav agent (section 4.1, Figure 2 left).

    V_t  = [f(x_t^0), ..., f(x_t^3)]          one shared encoder f per RGB view, concatenated (4*d)
    G    = mean_i f(x*^i)                       goal views average-pooled (d): orientation invariant
    h_t  = GRU([V_t, G], h_{t-1})               a single-layer GRU (equation 1)
    pi   = softmax(W h_t),  V = value_head(h_t)

Options beyond the paper, for learning from stored oracle labels with little data:

- ``goal_fusion="mid"`` adds a mid-level fusion of goal and observation feature maps to the late fusion above:
  every cell of each view's last feature map is compared with each goal view's pooled descriptor (cosine
  similarity, max and mean over goal views: invariant to the goal's random yaw), and a 3x3 conv over
  ``[map, pooled goal, similarities]`` gives a goal-aware feature per view; each view's pooled similarity to
  the goal views (max and mean) goes in too. The late features stay, so the encoder is still probed per single view.
- ``memory="none"``: a feed-forward layer instead of the GRU, so frames are independent samples (frame-level
  batches for behaviour cloning).
- ``prev_action=True``: the previous action (habitat's ``prev_action`` embedding; "none" at an episode's first
  step) goes into the core too, so a feed-forward policy can keep turning the way it started instead of
  dithering left and right.
- ``aux_head=True``: a linear head that predicts the goal's distance and bearing (cos, sin) in the agent frame
  from the core's output; trained on the stored ``info.goal_distance`` / ``info.goal_bearing`` labels.

Two ways to run it, which must agree to within 1e-5 (tested):
- actors call :meth:`ImageNavAgent.act` one step at a time with a carried hidden state, after encoding the
  goal once per episode with :meth:`ImageNavAgent.encode_goal`;
- the learner calls :meth:`ImageNavAgent.evaluate_actions` on padded batches of complete episodes (B, T, ...),
  recomputing the hidden state from episode start (docs/ARCHITECTURE.md section 5).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import torch
from torch import nn
from torch.distributions import Categorical

from pipeline.config import ConfigError
from pipeline.envs.imagenav.actions import NUM_ACTIONS, STOP  # the env's action ids (section 3), env not loaded
from pipeline.models.encoders import build_encoder, layer_init, recurrent_init
from pipeline.models.gru import gru_sequence
from pipeline.models.recorded import records_kwargs
from pipeline.models.value_heads import build_value_head


class ActOutput(NamedTuple):
    action: torch.Tensor  # (N,) long
    log_prob: torch.Tensor  # (N,)
    value: torch.Tensor  # (N,) scalar value (expectation for HL-Gauss)
    hidden: torch.Tensor  # (1, N, hidden_size), feed back at the next step


class EvalOutput(NamedTuple):
    log_prob: torch.Tensor  # (B, T), 0 on padding
    entropy: torch.Tensor  # (B, T), 0 on padding
    value: torch.Tensor  # (B, T) scalar value, 0 on padding
    value_out: torch.Tensor  # (B, T) for the scalar head, (B, T, bins) logits for HL-Gauss
    logits: torch.Tensor  # (B, T, num_actions)
    aux: torch.Tensor | None = None  # (B, T, 3) goal distance, cos and sin of its bearing (aux_head=True)


GOAL_FUSIONS = ("late", "mid")
MEMORIES = ("gru", "none")
FUSED_DIM = 64  # channels of the mid-level fusion conv, per view
PREV_ACTION_DIM = 32  # habitat's prev_action embedding width


def previous_actions(actions: torch.Tensor) -> torch.Tensor:
    """(B, T) actions -> the action before each step, -1 at the first (what ``act`` sees at each step)."""
    return torch.cat([torch.full_like(actions[:, :1], -1), actions[:, :-1]], dim=1)


class MidFusion(nn.Module):
    """Goal-aware features from the views' feature maps (module docstring): (N, V, C, h, w) maps and the goal
    descriptors -> (N, V * FUSED_DIM + V * 2)."""

    def __init__(self, channels: int, num_views: int) -> None:
        super().__init__()
        self.num_views = num_views
        self.conv = layer_init(nn.Conv2d(2 * channels + 2, FUSED_DIM, kernel_size=3, padding=1))
        self.out_dim = num_views * FUSED_DIM + num_views * 2

    def forward(self, maps: torch.Tensor, goal_mean: torch.Tensor, goal_views: torch.Tensor) -> torch.Tensor:
        """maps (N, V, C, h, w); goal_mean (N, C); goal_views (N, V, C) unit-normalised."""
        n, v, c, h, w = maps.shape
        unit = nn.functional.normalize(maps, dim=2)
        sim = torch.einsum("nvchw,ngc->nvghw", unit, goal_views)  # (N, V, G, h, w) cosine similarities
        stats = torch.stack([sim.amax(dim=2), sim.mean(dim=2)], dim=2)  # invariant to the goal views' order
        x = torch.cat([maps, goal_mean.view(n, 1, c, 1, 1).expand(n, v, c, h, w), stats], dim=2)
        fused = torch.relu(self.conv(x.flatten(0, 1))).mean(dim=(2, 3)).view(n, v * FUSED_DIM)
        view_sim = torch.einsum("nvc,ngc->nvg", nn.functional.normalize(maps.mean(dim=(3, 4)), dim=2), goal_views)
        view_stats = torch.stack([view_sim.amax(dim=2), view_sim.mean(dim=2)], dim=2)  # (N, V, 2)
        return torch.cat([fused, view_stats.flatten(1)], dim=1)


def sample_rows(probs: torch.Tensor, generator: torch.Generator | Sequence[torch.Generator] | None) -> torch.Tensor:
    """One categorical draw per row of ``probs`` (N, A): from one generator, or row i from ``generator[i]``.
    torch.multinomial takes a generator; Categorical.sample() would use the global RNG."""
    if generator is None or isinstance(generator, torch.Generator):
        return torch.multinomial(probs, 1, generator=generator).squeeze(-1)
    if len(generator) != len(probs):
        raise ValueError(f"{len(generator)} generators for {len(probs)} rows: give one per row")
    return torch.cat([torch.multinomial(p, 1, generator=g) for p, g in zip(probs, generator, strict=True)])


class ImageNavAgent(nn.Module):
    """Shared encoder + GRU policy. ``blind=True`` zeroes every visual feature (the no-vision baseline).
    ``self.kwargs`` rebuilds it from a checkpoint (probes load the encoder by its name there)."""

    @records_kwargs
    def __init__(
        self,
        encoder: str = "small_cnn",
        image_size: int = 64,
        num_views: int = 4,
        hidden_size: int = 512,
        num_actions: int = NUM_ACTIONS,
        blind: bool = False,
        value_head: str = "scalar",
        value_head_kwargs: dict[str, Any] | None = None,
        encoder_kwargs: dict[str, Any] | None = None,
        stop_logit_bias: float = 0.0,
        goal_fusion: str = "late",
        memory: str = "gru",
        aux_head: bool = False,
        prev_action: bool = False,
    ) -> None:
        """``stop_logit_bias`` < 0 starts the policy with a rarer STOP: uniform odds end a random episode after
        about 4 steps, too few to ever reach a goal, so short runs see no success to learn from."""
        super().__init__()
        if num_views < 1:
            raise ConfigError(f"num_views={num_views} must be >= 1; the paper's panorama has 4 views")
        if hidden_size < 1:
            raise ConfigError(f"hidden_size={hidden_size} must be >= 1; habitat's agents use 512")
        if goal_fusion not in GOAL_FUSIONS or memory not in MEMORIES:
            raise ConfigError(
                f"goal_fusion={goal_fusion!r} / memory={memory!r}: pick goal_fusion from {GOAL_FUSIONS} "
                f"(the paper's is late) and memory from {MEMORIES} (the paper's is a GRU)"
            )
        self.num_views = num_views
        self.hidden_size = hidden_size
        self.blind = blind
        self.goal_fusion = goal_fusion
        self.memory = memory
        self.encoder = build_encoder(encoder, image_size=image_size, **(encoder_kwargs or {}))
        self.feature_dim: int = self.encoder.feature_dim
        d = self.feature_dim
        # What encode_goal returns per episode: G (d), then for mid fusion the unit goal view descriptors (V*d).
        self.goal_dim = d if goal_fusion == "late" else d + num_views * d
        self.fusion = MidFusion(d, num_views) if goal_fusion == "mid" else None
        core_in = (num_views + 1) * d + (self.fusion.out_dim if self.fusion else 0)  # [V_t (4d), G (d)], eq. 1
        # Index 0 is "no previous action" (an episode's first step), a + 1 the action a.
        self.prev_action_embed = nn.Embedding(num_actions + 1, PREV_ACTION_DIM) if prev_action else None
        core_in += PREV_ACTION_DIM if prev_action else 0
        if memory == "gru":
            self.gru = recurrent_init(nn.GRU(core_in, hidden_size, num_layers=1, batch_first=True))
        else:
            self.core = nn.Sequential(layer_init(nn.Linear(core_in, hidden_size)), nn.ReLU())
        self.aux = layer_init(nn.Linear(hidden_size, 3), std=0.01) if aux_head else None
        self.actor = layer_init(nn.Linear(hidden_size, num_actions), std=0.01)  # CleanRL: near-uniform start
        with torch.no_grad():
            self.actor.bias[STOP] = stop_logit_bias
        self.value_head = build_value_head(value_head, hidden_size, **(value_head_kwargs or {}))

    # ----------------------------------------------------------------------------------------------- encoding
    def _encode_views(self, images: torch.Tensor) -> torch.Tensor:
        """(N, V, 3, H, W) -> (N, V, d); zeros when blind, without running the encoder."""
        n, v = images.shape[:2]
        if v != self.num_views:
            raise ValueError(f"expected {self.num_views} views per panorama, got shape {tuple(images.shape)}")
        if self.blind:
            return torch.zeros(n, v, self.feature_dim, device=images.device)
        return self.encoder(images.flatten(0, 1)).view(n, v, self.feature_dim)

    def encode_goal(self, goal_images: torch.Tensor) -> torch.Tensor:
        """(N, V, 3, H, W) goal panoramas -> (N, goal_dim): G, the view features averaged (section 4.1), and for
        mid fusion each view's unit descriptor after it. Once per episode."""
        views = self._encode_views(goal_images)
        if self.fusion is None:
            return views.mean(dim=1)
        return torch.cat([views.mean(dim=1), nn.functional.normalize(views, dim=2).flatten(1)], dim=1)

    def encode_observation(self, images: torch.Tensor) -> torch.Tensor:
        """(N, V, 3, H, W) panoramas -> (N, V*d), the view features concatenated (section 4.1)."""
        return self._encode_views(images).flatten(1)

    def core_inputs(
        self, images: torch.Tensor, goal_features: torch.Tensor, prev_actions: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(N, V, 3, H, W) panoramas, their episodes' (N, goal_dim) goal features and (N,) previous actions (-1:
        none; needed with ``prev_action=True``) -> the core's input."""
        x = self._visual_inputs(images, goal_features)
        if self.prev_action_embed is None:
            return x
        if prev_actions is None:
            raise ValueError("this agent takes the previous action (prev_action=True): pass prev_actions")
        return torch.cat([x, self.prev_action_embed(prev_actions.long().clamp(min=-1) + 1)], dim=-1)

    def _visual_inputs(self, images: torch.Tensor, goal_features: torch.Tensor) -> torch.Tensor:
        d = self.feature_dim
        if self.fusion is None:
            return torch.cat([self.encode_observation(images), goal_features], dim=-1)
        n, v = images.shape[:2]
        if self.blind:
            maps = torch.zeros(n, v, d, 1, 1, device=images.device)
        else:
            maps = self.encoder.feature_maps(images.flatten(0, 1))
            maps = maps.view(n, v, *maps.shape[1:])
        late = self.encoder.pool(maps.flatten(0, 1)).view(n, v * d) if not self.blind else maps.view(n, v * d)
        goal_mean, goal_views = goal_features[:, :d], goal_features[:, d:].view(n, v, d)
        return torch.cat([late, goal_mean, self.fusion(maps, goal_mean, goal_views)], dim=-1)

    def _core(self, x: torch.Tensor, hidden: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, T, in) -> (B, T, hidden_size) and the next state; a feed-forward core passes the state on. The GRU
        runs as :func:`gru_sequence` (nn.GRU's numbers, a batched backward) on the actors' and learner's paths."""
        if self.memory == "gru":
            return gru_sequence(self.gru, x, hidden)
        return self.core(x), hidden

    def initial_state(self, batch_size: int, device: torch.device | str = "cpu") -> torch.Tensor:
        """Zero GRU state (1, N, hidden) for the first step of an episode."""
        return torch.zeros(1, batch_size, self.hidden_size, device=device)

    # --------------------------------------------------------------------------------------------- acting
    def act(
        self,
        images: torch.Tensor,
        goal_features: torch.Tensor,
        hidden: torch.Tensor,
        episode_start: torch.Tensor,
        generator: torch.Generator | Sequence[torch.Generator] | None = None,
        deterministic: bool = False,
        prev_action: torch.Tensor | None = None,
    ) -> ActOutput:
        """One step for N actors. images (N, V, 3, H, W); goal_features (N, d) from :meth:`encode_goal`;
        hidden (1, N, hidden); episode_start (N,) bool resets the hidden state, like CleanRL's ``1 - done``.
        ``generator``: one for all rows, or one per row (each actor's episode draws from its own generator, so
        one batched forward samples what N forwards of one row would).
        """
        keep = (~episode_start.bool()).float().view(1, -1, 1)
        hidden = hidden * keep
        if prev_action is not None:
            prev_action = torch.where(episode_start.bool(), torch.full_like(prev_action, -1), prev_action)
        out, hidden = self._core(self.core_inputs(images, goal_features, prev_action).unsqueeze(1), hidden)
        h = out.squeeze(1)
        logits = self.actor(h)
        action = logits.argmax(dim=-1) if deterministic else sample_rows(torch.softmax(logits, dim=-1), generator)
        log_prob = Categorical(logits=logits).log_prob(action)
        value = self.value_head.value(self.value_head(h))
        return ActOutput(action, log_prob, value, hidden)

    # ------------------------------------------------------------------------------------------- learning
    def evaluate_actions(
        self,
        images: torch.Tensor,
        goal_features: torch.Tensor,
        actions: torch.Tensor,
        mask: torch.Tensor,
        initial_hidden: torch.Tensor | None = None,
        prev_actions: torch.Tensor | None = None,
    ) -> EvalOutput:
        """Whole padded episodes at once. images (B, T, V, 3, H, W); goal_features (B, d); actions (B, T);
        mask (B, T) true on real steps; see :meth:`evaluate_frames`, which takes the real frames packed."""
        return self.evaluate_frames(images[mask.bool()], goal_features, actions, mask, initial_hidden, prev_actions)

    def evaluate_frames(
        self,
        frames: torch.Tensor,
        goal_features: torch.Tensor,
        actions: torch.Tensor,
        mask: torch.Tensor,
        initial_hidden: torch.Tensor | None = None,
        prev_actions: torch.Tensor | None = None,
    ) -> EvalOutput:
        """Whole episodes, their real frames packed: frames (n, V, 3, H, W) in the order ``mask`` (B, T) holds
        them (row by row); goal_features (B, d); actions (B, T). Rows start at their episode's first step
        (hidden from zeros) unless ``initial_hidden`` (1, B, hidden) is given. Padding sits at the end of a row,
        so it cannot leak into earlier GRU outputs; padded frames are never encoded."""
        b, t = mask.shape
        mask = mask.bool()
        if frames.shape[0] != int(mask.sum()):
            raise ValueError(f"{frames.shape[0]} packed frames for a mask of {int(mask.sum())} real steps")
        rows = torch.arange(b, device=frames.device).unsqueeze(1).expand(b, t)[mask]
        if prev_actions is None and self.prev_action_embed is not None:
            prev_actions = previous_actions(actions)  # whole episodes: the stored actions, shifted
        prev = prev_actions[mask] if prev_actions is not None else None
        real = self.core_inputs(frames, goal_features[rows], prev)
        x = real.new_zeros(b, t, real.shape[-1])
        x[mask] = real
        if initial_hidden is None:
            initial_hidden = self.initial_state(b, frames.device)
        out, _ = self._core(x, initial_hidden)
        logits = self.actor(out)
        dist = Categorical(logits=logits)
        maskf = mask.float()
        log_prob = dist.log_prob(actions.long().clamp(min=0)) * maskf
        entropy = dist.entropy() * maskf
        value_out = self.value_head(out)
        value = self.value_head.value(value_out) * maskf
        aux = self.aux(out) if self.aux is not None else None
        return EvalOutput(log_prob, entropy, value, value_out, logits, aux)
