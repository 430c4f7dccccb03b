"""The agents a ``navpipe train`` run builds, one builder per class an env entry names (``EnvEntry.agent``),
and the check an ``init_from`` agent must pass to play the run's env."""

from __future__ import annotations

from collections.abc import Callable

import torch

from pipeline.actors.envs import env_entry
from pipeline.algos.configs import ModelConfig
from pipeline.errors import NavpipeError
from pipeline.training.config import TrainConfig


def _icemaze_agent(m: ModelConfig, image_size: int) -> torch.nn.Module:
    from pipeline.models import IceMazeAgent

    return IceMazeAgent(
        hidden_size=m.hidden_size,
        critic=m.critic,
        value_head=m.value_head,
        init_log_std=m.init_log_std,
        memory=m.memory or "lstm",
        action_head=m.action_head,
        obs_norm=m.obs_norm,
        use_images=m.use_images,
    )


def _imagenav_agent(m: ModelConfig, image_size: int) -> torch.nn.Module:
    from pipeline.models import ImageNavAgent

    return ImageNavAgent(
        encoder=m.encoder,
        image_size=image_size,
        hidden_size=m.hidden_size,
        blind=m.blind,
        value_head=m.value_head,
        stop_logit_bias=m.stop_logit_bias,
        goal_fusion=m.goal_fusion,
        memory=m.memory or "gru",
        aux_head=m.aux_head,
        prev_action=m.prev_action,
    )


# How to build each agent class an env entry names (EnvEntry.agent).
AGENT_BUILDERS: dict[str, Callable[[ModelConfig, int], torch.nn.Module]] = {
    "IceMazeAgent": _icemaze_agent,
    "ImageNavAgent": _imagenav_agent,
}


def build_agent(cfg: TrainConfig, image_size: int) -> torch.nn.Module:
    """A new agent of the class the run's env trains."""
    torch.manual_seed(cfg.seed)  # initial weights are part of "same seed, same run"
    return AGENT_BUILDERS[env_entry(cfg.env).agent](cfg.model, image_size)


def check_init_agent(agent: torch.nn.Module, source: str, env: str, image_size: int) -> None:
    """Refuse an ``init_from`` agent that cannot play this run's env: another env's agent, another image size,
    or weights that are not finite (they would train to NaN from the first update)."""
    name, want = type(agent).__name__, env_entry(env).agent
    if want is not None and name != want:
        raise NavpipeError(
            f"init_from {source} is a {name}, but env={env} trains a {want}: init from a checkpoint of an {env} run"
        )
    size = getattr(agent, "kwargs", {}).get("image_size")
    if size is not None and int(size) != image_size:
        raise NavpipeError(
            f"init_from {source} is a {size} px model, but this run's env renders {image_size} px views: set "
            f"env_config.resolution={size} or init from a {image_size} px checkpoint"
        )
    bad = next((k for k, v in agent.state_dict().items() if v.is_floating_point() and not v.isfinite().all()), None)
    if bad is not None:
        raise NavpipeError(
            f"init_from {source} holds non-finite weights ({bad} has NaN or inf): init from an earlier checkpoint"
        )
