"""ImageNav's standard evaluation protocol: the shipped test episode set under the task's own rules.

A checkpoint may have trained on a smaller task (2-3 room apartments, EASY only, 100-step episodes); its figures
are comparable with the paper's and with each other only when every policy plays the same episodes under the same
rules. So ``navpipe eval`` plays, unless told otherwise, ``test-v1`` (14 held-out scenes, 10 episodes per
difficulty each: 420 episodes) with the paper's rules (section 3): at most 500 steps, success is STOP within 1 m,
0.25 m forward steps and 10-degree turns, and the default 3-8 room layout the set was drawn in.

``val-v1`` is its validation twin: the same rules, layout and difficulty mix in 14 other scenes that are in
neither test-v1 nor any training split (``ImageNavConfig.scene_ids("val")``). Every choice between runs, settings
and checkpoints is made on it (``navpipe eval protocol=validation``), so test-v1 stays the set rows are reported
on.

The protocol fixes only the fields that define the task. How a policy sees it (the view resolution, the renderer,
its tessellation) stays the checkpoint's.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from pipeline.envs.imagenav.config import ImageNavConfig
from pipeline.envs.imagenav.env import read_episode_set, resolve_episode_set

EPISODE_SET = "test-v1"
VALIDATION_SET = "val-v1"
SET_SPLITS = {EPISODE_SET: "test", VALIDATION_SET: "val"}  # the scenes each set was drawn in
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
VALIDATION_DESCRIPTION = (
    f"{VALIDATION_SET}: 420 validation episodes in scenes outside test-v1 and training, the standard protocol's rules"
)


def task_fields(episode_set: str = EPISODE_SET) -> dict[str, Any]:
    """The env-config fields the protocol fixes, as plain config values, for one of its sets."""
    defaults = {f.name: f.default for f in dataclasses.fields(ImageNavConfig) if f.name in TASK_FIELDS}
    defaults["layout"] = dataclasses.asdict(ImageNavConfig().layout)
    defaults.update(split=SET_SPLITS[episode_set], episode_set=episode_set)
    return defaults


def standard_env_config(env_config: dict[str, Any], episode_set: str = EPISODE_SET) -> dict[str, Any]:
    """``env_config`` (a checkpoint's, say) with every task field set to the protocol's value, playing
    ``episode_set`` (test-v1, or val-v1 for choices)."""
    return {**env_config, **task_fields(episode_set)}


def episode_count(episode_set: str = EPISODE_SET) -> int:
    """How many episodes a fixed episode set holds (the protocol plays them all by default)."""
    episodes, _ = read_episode_set(resolve_episode_set(episode_set))
    return len(episodes)
