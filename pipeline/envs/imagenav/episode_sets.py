"""Generating the fixed evaluation episode sets shipped with the package (``navpipe episodes``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from pipeline.config import to_dict
from pipeline.envs.imagenav.config import ImageNavConfig
from pipeline.envs.imagenav.env import load_apartment
from pipeline.envs.imagenav.episodes import (
    DIFFICULTIES,
    EpisodeSpec,
    NoEpisodeError,
    sample_episode,
    write_episode_set,
)


def generate_episode_set(config: ImageNavConfig, split: str, per_difficulty: int, seed: int) -> list[EpisodeSpec]:
    """``per_difficulty`` episodes of each difficulty in every scene of ``split``, from ``seed``."""
    episodes = []
    scene_ids = config.scene_ids(split)
    for scene_id in tqdm(scene_ids, desc=f"{split} episodes", unit="scene"):
        apt = load_apartment(config.scene_seed, scene_id, config.layout)
        navigable = apt.navigable_grid(config.agent_radius)
        for d_index, difficulty in enumerate(DIFFICULTIES):
            for i in range(per_difficulty):
                ep_seed = int(np.random.SeedSequence([seed, scene_id, d_index, i]).generate_state(1)[0] >> 1)
                try:
                    episode, _ = sample_episode(
                        navigable,
                        apt.cell_size,
                        np.random.default_rng(ep_seed),
                        difficulty,
                        episode_id=f"{split}-{scene_id:03d}-{difficulty}-{i:03d}",
                        scene_id=scene_id,
                        split=split,
                        seed=ep_seed,
                    )
                except NoEpisodeError:
                    continue  # a small apartment may hold no HARD pair; the set records what exists
                episodes.append(episode)
    return episodes


def write_default_set(path: str | Path, config: ImageNavConfig, split: str, per_difficulty: int, seed: int) -> Path:
    episodes = generate_episode_set(config, split, per_difficulty, seed)
    meta = {
        "split": split,
        "per_difficulty": per_difficulty,
        "seed": seed,
        "scene_seed": config.scene_seed,
        "agent_radius": config.agent_radius,
        "layout": to_dict(config.layout),
        "scene_ids": list(config.scene_ids(split)),
    }
    return write_episode_set(path, episodes, meta)
