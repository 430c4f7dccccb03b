"""What differs between the two tasks for the learner: how stored fields become network inputs.

Each task turns collated episodes into tensors (``inputs``), prepares them once per update (ImageNav replays
the actors' weak augmentation from the stored seeds), and evaluates the agent on a minibatch of whole episodes.
The PPO update itself (pipeline/algos/trainer.py) is the same for both.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from pipeline.algos.augment import AugParams, StrongAugment, WeakAugment
from pipeline.store.batches import EpisodeBatch

IMAGENAV_VIEWS = tuple(f"observation.images.rgb_{k}" for k in range(4))
IMAGENAV_GOALS = tuple(f"observation.images.goal_{k}" for k in range(4))


def make_rl_augment(aug_cfg: dict[str, Any], image_size: int) -> WeakAugment | StrongAugment:
    """The augmentation RL sees: weak (section 4.3), or strong for Figure 5's variant."""
    cls = StrongAugment if aug_cfg.get("strong_in_rl", False) else WeakAugment
    return cls(mode=aug_cfg.get("mode", "episodic"), image_size=image_size, num_views=4)


def images_to_tensor(images: np.ndarray) -> torch.Tensor:
    """(..., H, W, 3) uint8 as stored -> (..., 3, H, W) uint8, the layout the encoders take, contiguous: a
    channels-last view would carry its strides into every float copy and convolution after it."""
    return torch.from_numpy(np.ascontiguousarray(images)).movedim(-1, -3).contiguous()


class ImageNavTask:
    """Panoramas and goal panoramas, weakly augmented exactly as the actor did; the goal encoded once."""

    env = "imagenav"

    def __init__(self, augment_cfg: dict[str, Any], image_size: int):
        self.augment = make_rl_augment(augment_cfg, image_size)

    def inputs(self, batch: EpisodeBatch) -> dict[str, torch.Tensor]:
        """``frames``: the real steps' panoramas packed, (n, V, 3, H, W) in episode order (padding never reaches
        the augmentation or the encoder, and no epoch re-gathers it); ``goal``: (B, V, 3, H, W)."""
        obs = np.stack([batch.data[k][batch.mask] for k in IMAGENAV_VIEWS], axis=1)  # (n, V, H, W, 3)
        goal = np.stack(
            [batch.constants[k] if k in batch.constants else batch.data[k][:, 0] for k in IMAGENAV_GOALS], 1
        )
        out = {"frames": images_to_tensor(obs), "goal": images_to_tensor(goal)}
        if "prev_action" in batch.data:  # imitation batches carry it (frames may be drawn apart from their episode)
            out["prev_action"] = torch.from_numpy(batch.data["prev_action"].reshape(batch.mask.shape).astype(np.int64))
        return out

    def prepare(self, inputs: dict[str, torch.Tensor], mask: torch.Tensor, aug_seeds: list[int]) -> dict:
        """Augment every frame and goal once per update; epochs reuse the result (the draws do not change)."""
        aug = self.augment
        params = aug.params_for_episodes(aug_seeds, mask.shape[1])
        if params is not None:  # (B, 1 or T, V) draws -> one per packed frame
            rows, steps = mask.cpu().nonzero(as_tuple=True)
            params = params[rows, steps if params.shape[1] > 1 else torch.zeros_like(steps)]
        frames = aug.apply(inputs["frames"], params)
        goal_params = [aug.params_for_goal(seed) for seed in aug_seeds]
        goal = aug.apply(inputs["goal"], None if goal_params[0] is None else AugParams.stack(goal_params))
        prev = {"prev_action": inputs["prev_action"]} if "prev_action" in inputs else {}
        return {"frames": frames, "goal": goal, **prev}

    def forward(self, agent, prepared: dict, actions: torch.Tensor, mask: torch.Tensor, idx: torch.Tensor):
        """The minibatch forward pass: log-probs, entropy and values of episodes ``idx``'s stored actions."""
        goal_features = agent.encode_goal(prepared["goal"][idx])  # once per episode (section 4.1)
        prev = prepared["prev_action"][idx] if "prev_action" in prepared else None  # else: the stored actions, shifted
        frames = episode_frames(prepared["frames"], mask, idx)
        return agent.evaluate_frames(frames, goal_features, actions[idx], mask[idx], prev_actions=prev)


def episode_frames(frames: torch.Tensor, mask: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """The packed frames (n, ...) of episodes ``idx`` of a (B, T) ``mask``, in the order ``mask[idx]`` packs
    them; all episodes in order is the tensor itself, not a copy (the value pass)."""
    lengths = mask.sum(dim=1)
    if len(idx) == len(lengths) and bool((idx == torch.arange(len(lengths), device=idx.device)).all()):
        return frames
    counts = lengths[idx]
    starts = torch.cumsum(lengths, 0) - lengths
    within = torch.arange(int(counts.sum()), device=idx.device) - torch.repeat_interleave(
        torch.cumsum(counts, 0) - counts, counts
    )
    return frames[torch.repeat_interleave(starts[idx], counts) + within]


ICEMAZE_FIELDS = {
    "rgb": "observation.images.rgb",
    "depth": "observation.depth",
    "occupancy": "observation.occupancy",
    "goal_delta": "observation.goal_delta",
    "imu": "observation.imu",
}


def icemaze_inputs(obs: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    """IceMaze observations (any leading dims) as the agent takes them: one conversion for actor and learner,
    so both feed the network exactly the same tensors (the log-prob replay depends on it)."""
    return {
        "rgb": images_to_tensor(obs["rgb"]),
        "depth": torch.from_numpy(np.ascontiguousarray(obs["depth"])).float().unsqueeze(-3),
        "occupancy": torch.from_numpy(np.ascontiguousarray(obs["occupancy"])),
        "goal_delta": torch.from_numpy(np.ascontiguousarray(obs["goal_delta"])).float(),
        "imu": torch.from_numpy(np.ascontiguousarray(obs["imu"])).float(),
    }


class IceMazeTask:
    """Front camera, depth, occupancy grid, goal delta and IMU, as the seed's policy network takes them."""

    env = "icemaze"

    def inputs(self, batch: EpisodeBatch) -> dict[str, torch.Tensor]:
        return icemaze_inputs({key: batch.data[name] for key, name in ICEMAZE_FIELDS.items()})

    def prepare(self, inputs: dict[str, torch.Tensor], mask: torch.Tensor, aug_seeds: list[int]) -> dict:
        return inputs  # the seed trains without augmentation

    def forward(self, agent, prepared: dict, actions: torch.Tensor, mask: torch.Tensor, idx: torch.Tensor):
        """The minibatch forward pass: log-probs, entropy and values of episodes ``idx``'s stored actions."""
        return agent.evaluate_actions({k: v[idx] for k, v in prepared.items()}, actions[idx], mask[idx])


def make_task(env: str, augment_cfg: dict[str, Any], image_size: int) -> ImageNavTask | IceMazeTask:
    return ImageNavTask(augment_cfg, image_size) if env == "imagenav" else IceMazeTask()
