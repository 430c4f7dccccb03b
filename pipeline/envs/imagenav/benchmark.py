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

Fewer episodes than a set holds play a stratified subset of it (:func:`stratified_subset`): test-v1 is ordered scene
by scene and difficulty by difficulty, so its first 12 episodes are 10 EASY and 2 MEDIUM of one scene.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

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
SUBSET_FIELD = "episode_subset"  # the env-config field naming the set's episodes a subset plays (ImageNavConfig)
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


def stratified_subset(episode_set: str, count: int, seed: int) -> tuple[int, ...]:
    """``count`` episodes of a set, as its indices in set order: the set's difficulty mix, spread over its scenes,
    the same for the same ``seed`` (:func:`stratified_indices`)."""
    episodes, _ = read_episode_set(resolve_episode_set(episode_set))
    return stratified_indices([(e.difficulty, e.scene_id) for e in episodes], count, seed)


def stratified_indices(strata: list[tuple[str, int]], count: int, seed: int) -> tuple[int, ...]:
    """``count`` indices of a set whose episode i has (difficulty, scene) ``strata[i]``, sorted.

    Each difficulty gets its share of ``count`` (largest remainders: 12 of test-v1 are 4 EASY, 4 MEDIUM, 4 HARD).
    The picks then take turns over the difficulties and walk a seeded cycle of the scenes, one scene a pick, so
    ``count`` episodes cover min(``count``, scenes) scenes; within a scene and difficulty the episode is a seeded
    draw. A scene without an episode left of that difficulty is passed over."""
    rng = np.random.default_rng(seed)
    pools: dict[str, dict[int, list[int]]] = {}
    for index, (difficulty, scene) in enumerate(strata):
        pools.setdefault(difficulty, {}).setdefault(scene, []).append(index)
    for by_scene in pools.values():
        for indices in by_scene.values():
            rng.shuffle(indices)
    quotas = difficulty_shares(count, {d: sum(map(len, by_scene.values())) for d, by_scene in pools.items()})
    scenes = [int(s) for s in rng.permutation(sorted({scene for _, scene in strata}))]
    picked: list[int] = []
    turn = 0
    while any(quotas.values()):
        for difficulty, by_scene in pools.items():
            if quotas[difficulty] == 0:
                continue
            while not by_scene.get(scenes[turn % len(scenes)]):  # ends: a quota never exceeds what is left
                turn += 1
            picked.append(by_scene[scenes[turn % len(scenes)]].pop())
            turn += 1
            quotas[difficulty] -= 1
    return tuple(sorted(picked))


def difficulty_shares(count: int, sizes: dict[str, int]) -> dict[str, int]:
    """``count`` shared in proportion to ``sizes`` in whole numbers (largest remainders; a tie goes to the first)."""
    total = sum(sizes.values())
    shares = {key: count * size // total for key, size in sizes.items()}
    by_remainder = sorted(sizes, key=lambda key: -(count * sizes[key] % total))
    for key in by_remainder[: count - sum(shares.values())]:
        shares[key] += 1
    return shares
