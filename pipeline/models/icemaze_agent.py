"""The IceMaze seed's actor-critic (ice-maze-quadruped-ppo.txt, "Policy Network (Actor)" and "Value Network").

Actor: three independent CNN branches (rgb, depth, occupancy grid), their features concatenated with the goal
heuristic (dx, dy to the goal) and the IMU vector, an LSTM for memory over the trajectory, and a Gaussian head
that outputs the mean and log std of the velocity command [vx, vy, yaw_rate].

Critic, by ``critic=``:
- "state_value" (default, our choice): a value head on the LSTM output, as in standard recurrent PPO
  (CleanRL).
- "seed": the seed's critic, which sees only the goal heuristic, the heading and the sampled action, through
  tanh layers (the seed switched to tanh "to account for negative numbers in the heading and y component").

Options the IceMaze issue asks for (all off by default, so older checkpoints rebuild unchanged):
- ``memory="none"``: a feed-forward layer instead of the LSTM (the ablation of memory);
- ``action_head="bounded"``: the mean is ``tanh``-squashed into the command box and the log std is one
  state-independent parameter, so the noise starts small everywhere; samples are clipped by the env (a clipped
  Gaussian, whose log-prob is that of the unclipped sample, as CleanRL's continuous PPO does);
- ``obs_norm=True``: running normalisation of the goal delta and IMU (:class:`RunningNorm`, in the state dict);
- ``use_images=False``: no rgb and depth branches, for envs run with ``render_images: false``.

Observations are a dict of tensors with a leading batch dim (N, ...) for acting or (B, T, ...) for learning:
``rgb`` (3, H, W) uint8 or float in [0, 1]; ``depth`` (1, H, W) metres; ``occupancy`` (1, G, G) or (G, G),
uint8 or float in [0, 1]; ``goal_delta`` (2,); ``imu`` (imu_dim,), with the heading at ``heading_index``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import torch
from torch import nn
from torch.distributions import Normal

from pipeline.config import ConfigError
from pipeline.models.encoders import layer_init, recurrent_init, to_float_image
from pipeline.models.normalization import RunningNorm
from pipeline.models.recorded import records_kwargs
from pipeline.models.value_heads import build_value_head

ACTION_DIM = 3  # [vx, vy, yaw_rate]
LOG_STD_MIN, LOG_STD_MAX = (
    -5.0,
    2.0,
)  # keeps the Gaussian from collapsing or exploding (our bound, not the seed's)
OBS_KEYS = ("rgb", "depth", "occupancy", "goal_delta", "imu")
COMMAND_HIGH = (0.6, 0.3, 1.0)  # the env's command box, pipeline.envs.icemaze.robot.COMMAND_HIGH (a test pins it)
MEMORIES = ("lstm", "none")
ACTION_HEADS = ("seed", "bounded")

LSTMState = tuple[torch.Tensor, torch.Tensor]


class ActOutput(NamedTuple):
    action: torch.Tensor  # (N, 3) unclipped sample: store this one, so the learner can recompute its log-prob
    log_prob: torch.Tensor  # (N,)
    value: torch.Tensor  # (N,)
    hidden: LSTMState  # ((L, N, H), (L, N, H))


class EvalOutput(NamedTuple):
    log_prob: torch.Tensor  # (B, T), 0 on padding
    entropy: torch.Tensor  # (B, T), 0 on padding
    value: torch.Tensor  # (B, T), 0 on padding
    value_out: torch.Tensor  # (B, T) scalar head or (B, T, bins) HL-Gauss logits
    mean: torch.Tensor  # (B, T, 3)
    log_std: torch.Tensor  # (B, T, 3)


class ConvBranch(nn.Module):
    """Nature-CNN-like branch for one image modality; pooled to 4x4 so any input size >= 36 px works."""

    def __init__(self, in_channels: int, feature_dim: int = 128) -> None:
        super().__init__()
        self.net = nn.Sequential(
            layer_init(nn.Conv2d(in_channels, 32, kernel_size=8, stride=4)),
            nn.ReLU(inplace=True),
            layer_init(nn.Conv2d(32, 64, kernel_size=4, stride=2)),
            nn.ReLU(inplace=True),
            layer_init(nn.Conv2d(64, 64, kernel_size=3, stride=1)),
            nn.ReLU(inplace=True),
            nn.AdaptiveAvgPool2d(4),
            nn.Flatten(),
            layer_init(nn.Linear(64 * 16, feature_dim)),
            nn.ReLU(inplace=True),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def gaussian_noise(mean: torch.Tensor, generator: torch.Generator | Sequence[torch.Generator] | None) -> torch.Tensor:
    """Standard normal noise shaped like ``mean`` (N, A): from one generator, or row i from ``generator[i]``."""
    like = {"device": mean.device, "dtype": mean.dtype}
    if generator is None or isinstance(generator, torch.Generator):
        return torch.randn(mean.shape, generator=generator, **like)
    if len(generator) != len(mean):
        raise ValueError(f"{len(generator)} generators for {len(mean)} rows: give one per row")
    return torch.stack([torch.randn(mean.shape[1:], generator=g, **like) for g in generator])


class IceMazeAgent(nn.Module):
    """CNN branches + LSTM + Gaussian head; the critic is a state-value head or the seed's critic."""

    @records_kwargs
    def __init__(
        self,
        imu_dim: int = 7,
        goal_dim: int = 2,
        heading_index: int = -1,
        branch_dim: int = 128,
        hidden_size: int = 256,
        lstm_layers: int = 1,
        max_depth: float = 10.0,
        critic: str = "state_value",
        critic_hidden: int = 64,
        value_head: str = "scalar",
        value_head_kwargs: dict[str, Any] | None = None,
        init_log_std: float = 0.0,
        memory: str = "lstm",
        action_head: str = "seed",
        obs_norm: bool = False,
        use_images: bool = True,
        action_high: tuple[float, ...] = COMMAND_HIGH,
    ) -> None:
        """``init_log_std`` sets the starting command noise: at 0 (std 1) most sampled commands fall outside the
        command box (vx +-0.6, vy +-0.3, yaw +-1) and are clipped, so the gait is jerked to a limit every step."""
        super().__init__()
        if not LOG_STD_MIN <= init_log_std <= LOG_STD_MAX:
            raise ConfigError(f"init_log_std={init_log_std} must be in [{LOG_STD_MIN}, {LOG_STD_MAX}]")
        if critic not in ("state_value", "seed"):
            raise ConfigError(f"critic={critic!r} is not known; use 'state_value' (default) or 'seed'")
        if not -imu_dim <= heading_index < imu_dim:
            raise ConfigError(f"heading_index={heading_index} is outside the IMU vector of {imu_dim}; fix imu_dim")
        if max_depth <= 0:
            raise ConfigError(f"max_depth={max_depth} must be > 0 (metres); the depth image is divided by it")
        if memory not in MEMORIES or action_head not in ACTION_HEADS:
            raise ConfigError(
                f"memory={memory!r} / action_head={action_head!r}: pick memory from {MEMORIES} "
                f"and action_head from {ACTION_HEADS}"
            )
        self.heading_index = heading_index
        self.max_depth = max_depth
        self.critic_kind = critic
        self.hidden_size = hidden_size
        self.lstm_layers = lstm_layers
        self.memory = memory
        self.action_head = action_head
        self.use_images = use_images
        # Three independent CNN branches (seed: "Three independent CNN branches process each visual input").
        if use_images:
            self.rgb_branch = ConvBranch(3, branch_dim)
            self.depth_branch = ConvBranch(1, branch_dim)
        self.occupancy_branch = ConvBranch(1, branch_dim)
        self.obs_norm = RunningNorm(goal_dim + imu_dim, enabled=obs_norm)
        core_in = (3 if use_images else 1) * branch_dim + goal_dim + imu_dim
        if memory == "lstm":
            self.lstm = recurrent_init(nn.LSTM(core_in, hidden_size, num_layers=lstm_layers, batch_first=True))
        else:
            self.feedforward = nn.Sequential(layer_init(nn.Linear(core_in, hidden_size)), nn.Tanh())
        if action_head == "seed":
            self.actor = layer_init(nn.Linear(hidden_size, 2 * ACTION_DIM), std=0.01)  # mean and log std
            with torch.no_grad():
                self.actor.bias[ACTION_DIM:] = init_log_std
        else:
            self.actor = layer_init(nn.Linear(hidden_size, ACTION_DIM), std=0.01)  # pre-tanh mean
            self.log_std = nn.Parameter(torch.full((ACTION_DIM,), float(init_log_std)))
            self.register_buffer("action_high", torch.tensor(action_high, dtype=torch.float32))
        if critic == "state_value":
            self.critic_body: nn.Module = nn.Identity()
            critic_out = hidden_size
        else:
            # Seed critic: goal heuristic (2) + heading (1) + action (3), tanh layers.
            self.critic_body = nn.Sequential(
                layer_init(nn.Linear(goal_dim + 1 + ACTION_DIM, critic_hidden)),
                nn.Tanh(),
                layer_init(nn.Linear(critic_hidden, critic_hidden)),
                nn.Tanh(),
            )
            critic_out = critic_hidden
        self.value_head = build_value_head(value_head, critic_out, **(value_head_kwargs or {}))

    def initial_state(self, batch_size: int, device: torch.device | str = "cpu") -> LSTMState:
        """Zero LSTM state; the seed resets it at the start of each trajectory."""
        zeros = torch.zeros(self.lstm_layers, batch_size, self.hidden_size, device=device)
        return (zeros, zeros.clone())

    def encode(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """(N, ...) observation dict -> (N, LSTM input) features."""
        missing = [k for k in OBS_KEYS if k not in obs]
        if missing:
            raise KeyError(f"IceMaze observation is missing {missing}; expected keys {list(OBS_KEYS)}")
        occupancy = to_float_image(obs["occupancy"])
        if occupancy.ndim == 3:
            occupancy = occupancy.unsqueeze(1)
        parts = [self.occupancy_branch(occupancy), self.obs_norm(self.vector_obs(obs))]
        if self.use_images:
            rgb = to_float_image(obs["rgb"])
            depth = obs["depth"].float().clamp(0.0, self.max_depth) / self.max_depth
            parts = [self.rgb_branch(rgb), self.depth_branch(depth), *parts]
        return torch.cat(parts, dim=-1)

    @staticmethod
    def vector_obs(obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """Goal delta and IMU side by side: what :class:`RunningNorm` normalises."""
        return torch.cat([obs["goal_delta"].float(), obs["imu"].float()], dim=-1)

    def update_obs_norm(self, obs: dict[str, torch.Tensor], mask: torch.Tensor) -> None:
        """Merge an iteration's real (unpadded) frames into the normalisation statistics."""
        self.obs_norm.update(self.vector_obs({k: obs[k][mask.bool()] for k in ("goal_delta", "imu")}))

    def _core(self, feats: torch.Tensor, hidden: LSTMState) -> tuple[torch.Tensor, LSTMState]:
        """(B, T, in) -> (B, T, hidden): the LSTM, or the feed-forward layer that ignores (and keeps) ``hidden``."""
        if self.memory == "lstm":
            return self.lstm(feats, hidden)
        return self.feedforward(feats), hidden

    def _critic(self, h: torch.Tensor, obs: dict[str, torch.Tensor], action: torch.Tensor) -> torch.Tensor:
        if self.critic_kind == "state_value":
            return self.value_head(h)
        heading = obs["imu"][..., [self.heading_index]].float()
        x = torch.cat([obs["goal_delta"].float(), heading, action], dim=-1)
        return self.value_head(self.critic_body(x))

    def _gaussian(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if self.action_head == "seed":
            mean, log_std = self.actor(h).chunk(2, dim=-1)
        else:
            mean = self.action_high * torch.tanh(self.actor(h))
            log_std = self.log_std.expand_as(mean)
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)

    def act(
        self,
        obs: dict[str, torch.Tensor],
        hidden: LSTMState,
        episode_start: torch.Tensor,
        generator: torch.Generator | Sequence[torch.Generator] | None = None,
        deterministic: bool = False,
    ) -> ActOutput:
        """One step for N actors; episode_start (N,) bool zeroes the LSTM state (CleanRL's ``1 - done``).
        ``generator``: one for all rows, or one per row (each actor's episode draws its noise from its own, so
        one batched forward samples what N forwards of one row would)."""
        keep = (~episode_start.bool()).float().view(1, -1, 1)
        hidden = (hidden[0] * keep, hidden[1] * keep)
        out, hidden = self._core(self.encode(obs).unsqueeze(1), hidden)
        h = out.squeeze(1)
        mean, log_std = self._gaussian(h)
        std = log_std.exp()
        action = mean if deterministic else mean + std * gaussian_noise(mean, generator)
        log_prob = Normal(mean, std).log_prob(action).sum(-1)
        value = self.value_head.value(self._critic(h, obs, action))
        return ActOutput(action, log_prob, value, hidden)

    def evaluate_actions(
        self,
        obs: dict[str, torch.Tensor],
        actions: torch.Tensor,
        mask: torch.Tensor,
        initial_hidden: LSTMState | None = None,
    ) -> EvalOutput:
        """Padded complete episodes: obs values (B, T, ...), actions (B, T, 3), mask (B, T). The LSTM state is
        recomputed from zeros at episode start; padded frames are not encoded."""
        b, t = mask.shape
        mask = mask.bool()
        real = {k: v[mask] for k, v in obs.items() if k in OBS_KEYS}
        enc = self.encode(real)
        feats = torch.zeros(b, t, enc.shape[-1], device=enc.device)
        feats[mask] = enc
        if initial_hidden is None:
            initial_hidden = self.initial_state(b, feats.device)
        out, _ = self._core(feats, initial_hidden)
        mean, log_std = self._gaussian(out)
        dist = Normal(mean, log_std.exp())
        actions = actions.float()
        maskf = mask.float()
        log_prob = dist.log_prob(actions).sum(-1) * maskf
        entropy = dist.entropy().sum(-1) * maskf
        value_out = self._critic(out, {k: obs[k] for k in ("goal_delta", "imu")}, actions)
        value = self.value_head.value(value_out) * maskf
        return EvalOutput(log_prob, entropy, value, value_out, mean, log_std)
