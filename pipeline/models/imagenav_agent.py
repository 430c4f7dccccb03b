"""The paper's general-purpose ImageNav agent (section 4.1, Figure 2 left).

    V_t  = [f(x_t^0), ..., f(x_t^3)]          one shared encoder f per RGB view, concatenated (4*d)
    G    = mean_i f(x*^i)                       goal views average-pooled (d): orientation invariant
    h_t  = GRU([V_t, G], h_{t-1})               a single-layer GRU (equation 1)
    pi   = softmax(W h_t),  V = value_head(h_t)

Two ways to run it, which must agree to within 1e-5 (tested):
- actors call :meth:`ImageNavAgent.act` one step at a time with a carried hidden state, after encoding the
  goal once per episode with :meth:`ImageNavAgent.encode_goal`;
- the learner calls :meth:`ImageNavAgent.evaluate_actions` on padded batches of complete episodes (B, T, ...),
  recomputing the hidden state from episode start (docs/ARCHITECTURE.md section 5).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch
from torch import nn
from torch.distributions import Categorical

from pipeline.config import ConfigError
from pipeline.envs.imagenav.actions import NUM_ACTIONS, STOP  # the env's action ids (section 3), env not loaded
from pipeline.models.encoders import build_encoder, layer_init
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


class ImageNavAgent(nn.Module):
    """Shared encoder + GRU policy. ``blind=True`` zeroes every visual feature (the no-vision baseline)."""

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
    ) -> None:
        """``stop_logit_bias`` < 0 starts the policy with a rarer STOP: uniform odds end a random episode after
        about 4 steps, too few to ever reach a goal, so short runs see no success to learn from."""
        super().__init__()
        if num_views < 1:
            raise ConfigError(f"num_views={num_views} must be >= 1; the paper's panorama has 4 views")
        if hidden_size < 1:
            raise ConfigError(f"hidden_size={hidden_size} must be >= 1; habitat's agents use 512")
        # Everything needed to rebuild the agent from a checkpoint (probes load the encoder by this name).
        self.kwargs: dict[str, Any] = {
            "encoder": encoder,
            "image_size": image_size,
            "num_views": num_views,
            "hidden_size": hidden_size,
            "num_actions": num_actions,
            "blind": blind,
            "value_head": value_head,
            "value_head_kwargs": dict(value_head_kwargs or {}),
            "encoder_kwargs": dict(encoder_kwargs or {}),
            "stop_logit_bias": stop_logit_bias,
        }
        self.num_views = num_views
        self.hidden_size = hidden_size
        self.blind = blind
        self.encoder = build_encoder(encoder, image_size=image_size, **(encoder_kwargs or {}))
        self.feature_dim: int = self.encoder.feature_dim
        gru_in = (num_views + 1) * self.feature_dim  # [V_t (4d), G (d)], equation 1
        self.gru = nn.GRU(gru_in, hidden_size, num_layers=1, batch_first=True)
        for name, param in self.gru.named_parameters():
            if "weight" in name:
                nn.init.orthogonal_(param, 1.0)
            else:
                nn.init.constant_(param, 0.0)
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
        """(N, V, 3, H, W) goal panoramas -> (N, d), averaged over views. Once per episode (section 4.1)."""
        return self._encode_views(goal_images).mean(dim=1)

    def encode_observation(self, images: torch.Tensor) -> torch.Tensor:
        """(N, V, 3, H, W) panoramas -> (N, V*d), the view features concatenated (section 4.1)."""
        return self._encode_views(images).flatten(1)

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
        generator: torch.Generator | None = None,
        deterministic: bool = False,
    ) -> ActOutput:
        """One step for N actors. images (N, V, 3, H, W); goal_features (N, d) from :meth:`encode_goal`;
        hidden (1, N, hidden); episode_start (N,) bool resets the hidden state, like CleanRL's ``1 - done``.
        """
        keep = (~episode_start.bool()).float().view(1, -1, 1)
        hidden = hidden * keep
        x = torch.cat([self.encode_observation(images), goal_features], dim=-1)
        out, hidden = self.gru(x.unsqueeze(1), hidden)
        h = out.squeeze(1)
        logits = self.actor(h)
        if deterministic:
            action = logits.argmax(dim=-1)
        else:
            # torch.multinomial takes a generator; Categorical.sample() would use the global RNG.
            action = torch.multinomial(torch.softmax(logits, dim=-1), 1, generator=generator).squeeze(-1)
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
    ) -> EvalOutput:
        """Whole padded episodes at once. images (B, T, V, 3, H, W); goal_features (B, d); actions (B, T);
        mask (B, T) true on real steps. Rows start at their episode's first step (hidden from zeros) unless
        ``initial_hidden`` (1, B, hidden) is given. Padding sits at the end of a row, so it cannot leak into
        earlier GRU outputs; padded frames are not encoded at all."""
        b, t = mask.shape
        mask = mask.bool()
        feats = torch.zeros(b, t, self.num_views * self.feature_dim, device=images.device)
        feats[mask] = self.encode_observation(images[mask])  # only real frames go through the CNN
        x = torch.cat([feats, goal_features.unsqueeze(1).expand(b, t, -1)], dim=-1)
        if initial_hidden is None:
            initial_hidden = self.initial_state(b, images.device)
        out, _ = self.gru(x, initial_hidden)
        logits = self.actor(out)
        dist = Categorical(logits=logits)
        maskf = mask.float()
        log_prob = dist.log_prob(actions.long().clamp(min=0)) * maskf
        entropy = dist.entropy() * maskf
        value_out = self.value_head(out)
        value = self.value_head.value(value_out) * maskf
        return EvalOutput(log_prob, entropy, value, value_out, logits)
