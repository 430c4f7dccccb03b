"""ImageNav's standard evaluation protocol: the shipped test episode set under the task's own rules.

A checkpoint may have trained on a smaller task (2-3 room apartments, EASY only, 100-step episodes); its figures
are comparable with the paper's and with each other only when every policy plays the same episodes under the same
rules. So ``navpipe eval`` plays, unless told otherwise, ``test-v1`` (14 held-out scenes, 10 episodes per
difficulty each: 420 episodes) with the paper's rules (section 3): at most 500 steps, success is STOP within 1 m,
0.25 m forward steps and 10-degree turns, and the default 3-8 room layout the set was drawn in.

The protocol fixes only the fields that define the task. How a policy sees it (the view resolution, the renderer,
its tessellation) stays the checkpoint's.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from pipeline.envs.imagenav.config import ImageNavConfig
from pipeline.envs.imagenav.env import read_episode_set, resolve_episode_set

EPISODE_SET = "test-v1"
# The ImageNavConfig fields that define the task: the protocol sets each to the class default (the paper's
# value), except the split and the episode set it plays.
TASK_FIELDS = (
    "split",
    "episode_set",
    "difficulty",
    "start_distance",
    "max_steps",
    "success_distance",
    "forward_step",
    "turn_degrees",
    "agent_radius",
    "eye_height",
    "slide",
    "scene_seed",
    "num_train_scenes",
    "num_test_scenes",
    "layout",
)
DESCRIPTION = f"{EPISODE_SET}: 420 held-out episodes, 500 steps, success within 1 m, 3-8 room apartments"


def task_fields() -> dict[str, Any]:
    """The env-config fields the standard protocol fixes, as plain config values."""
    defaults = {f.name: f.default for f in dataclasses.fields(ImageNavConfig) if f.name in TASK_FIELDS}
    defaults["layout"] = dataclasses.asdict(ImageNavConfig().layout)
    defaults.update(split="test", episode_set=EPISODE_SET)
    return defaults


def standard_env_config(env_config: dict[str, Any]) -> dict[str, Any]:
    """``env_config`` (a checkpoint's, say) with every task field set to the protocol's value."""
    return {**env_config, **task_fields()}


def episode_count(episode_set: str = EPISODE_SET) -> int:
    """How many episodes a fixed episode set holds (the protocol plays them all by default)."""
    episodes, _ = read_episode_set(resolve_episode_set(episode_set))
    return len(episodes)
