"""A trained checkpoint as a behaviour policy for the actors (``navpipe collect --policy <checkpoint>``).

It acts exactly as the learner will later replay it: the weak augmentation of each frame comes from the
episode's stored augmentation seed (``WeakAugment.params_for_step``), the goal panorama is encoded once per
episode, the recurrent state starts from zero at every episode start, and actions are sampled with a
``torch.Generator`` seeded by the episode's policy seed. So the learner, loading this checkpoint, recomputes
the stored ``policy.log_prob`` of every step (``tests/test_learner.py`` checks it to 1e-5).
"""

from __future__ import annotations

import multiprocessing
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import torch

from pipeline.algos.augment import make_generator
from pipeline.algos.tasks import icemaze_inputs, images_to_tensor, make_rl_augment
from pipeline.checkpoints.files import load_agent
from pipeline.errors import NavpipeError
from pipeline.policy import PolicyOutput


class ImageNavCheckpointPolicy:
    """Plays an ImageNavAgent checkpoint in N sub-envs at once."""

    def __init__(self, agent, ckpt, path: Path, num_envs: int, deterministic: bool = False):
        self.agent = agent
        self.name = str(path)
        self.version = ckpt.version
        image_size = int(ckpt.meta["agent_kwargs"].get("image_size", 64))
        self.augment = make_rl_augment(ckpt.meta.get("config", {}).get("augment", {}), image_size)
        self.deterministic = deterministic
        self.num_envs = num_envs
        self.hidden = self.agent.initial_state(num_envs)
        self.goal = torch.zeros(num_envs, self.agent.goal_dim)
        self.needs_goal = np.ones(num_envs, bool)
        self.start = torch.ones(num_envs, dtype=torch.bool)
        self.steps = np.zeros(num_envs, np.int64)
        self.prev = torch.full((num_envs,), -1, dtype=torch.long)  # each env's last action (-1: episode start)
        self.aug_seeds = [0] * num_envs
        self.generators = [make_generator(i) for i in range(num_envs)]

    def reset(self, env_index: int, seed: int, augmentation_seed: int = 0) -> None:
        self.generators[env_index] = make_generator(int(seed))
        self.aug_seeds[env_index] = int(augmentation_seed)
        self.steps[env_index] = 0
        self.needs_goal[env_index] = True
        self.start[env_index] = True

    def executed(self, actions: np.ndarray) -> None:
        """What the envs did at the last step, when another policy chose (DAgger's mixture): the next step's
        previous action (``prev_action`` agents)."""
        self.prev = torch.as_tensor(np.asarray(actions), dtype=torch.long).reshape(self.num_envs).clone()

    @torch.no_grad()
    def act(self, obs: dict[str, np.ndarray], infos: list[dict[str, Any]]) -> PolicyOutput:
        rgb = images_to_tensor(obs["rgb"])  # (N, V, 3, H, W)
        for i in np.flatnonzero(self.needs_goal):
            goal = images_to_tensor(obs["goal"][i])
            goal = self.augment.apply(goal, self.augment.params_for_goal(self.aug_seeds[i]))
            self.goal[i] = self.agent.encode_goal(goal.unsqueeze(0))[0]
            self.needs_goal[i] = False
        params = self.augment.params_for_steps(self.aug_seeds, self.steps.tolist())
        images = self.augment.apply(rgb, params)
        # One forward for all worlds; each samples from its own episode's generator, so an episode depends on
        # its seeds alone, not on which sub-env or batch played it.
        out = self.agent.act(
            images,
            self.goal,
            self.hidden,
            self.start,
            generator=self.generators,
            deterministic=self.deterministic,
            prev_action=self.prev,
        )
        self.hidden = out.hidden
        self.prev = out.action.clone()
        self.start[:] = False
        self.steps += 1
        actions, log_probs, values = (t.numpy() for t in (out.action, out.log_prob, out.value))
        return PolicyOutput(actions.astype(np.int64), log_probs.astype(np.float32), values.astype(np.float32))


class IceMazeCheckpointPolicy:
    """Plays an IceMazeAgent checkpoint: per-env LSTM state and sampling generator, no augmentation (seed)."""

    def __init__(self, agent, ckpt, path: Path, num_envs: int, deterministic: bool = False):
        self.agent = agent
        self.name = str(path)
        self.version = ckpt.version
        self.deterministic = deterministic
        self.num_envs = num_envs
        self.hidden = agent.initial_state(num_envs)
        self.start = torch.ones(num_envs, dtype=torch.bool)
        self.generators = [make_generator(i) for i in range(num_envs)]

    def reset(self, env_index: int, seed: int, augmentation_seed: int = 0) -> None:
        self.generators[env_index] = make_generator(int(seed))
        self.start[env_index] = True

    @torch.no_grad()
    def act(self, obs: dict[str, np.ndarray], infos: list[dict[str, Any]]) -> PolicyOutput:
        # One forward for all envs; each samples from its own episode's generator (as ImageNav's policy does).
        out = self.agent.act(
            icemaze_inputs(obs),
            self.hidden,
            self.start,
            generator=self.generators,
            deterministic=self.deterministic,
        )
        self.hidden = out.hidden
        self.start[:] = False
        actions, log_probs, values = (t.numpy() for t in (out.action, out.log_prob, out.value))
        # The actions go out unclipped: the env clips, and the learner needs the sample.
        return PolicyOutput(actions.astype(np.float32), log_probs.astype(np.float32), values.astype(np.float32))


POLICIES = {"ImageNavAgent": ImageNavCheckpointPolicy, "IceMazeAgent": IceMazeCheckpointPolicy}


def load_policy(path: Path, observation_space: gymnasium.Space, action_space: gymnasium.Space, num_envs: int):
    """The actors' checkpoint hook (``pipeline.actors.policies.default_checkpoint_loader`` returns it)."""
    if multiprocessing.parent_process() is not None:
        # A spawned actor shares the cores with other actors and the renderer: with more than one intra-op
        # thread, torch's OpenMP workers spin-wait for descheduled peers (measured: 6x slower acting).
        torch.set_num_threads(1)
    agent, ckpt = load_agent(path)
    if ckpt.meta["agent"] == "RelPoseNet":  # a relative-pose network plays as the controller over its estimate
        from pipeline.relpose.controller import RelPosePolicy

        return RelPosePolicy(agent, ckpt, Path(path), num_envs)
    if ckpt.meta["agent"] == "RelPoseAgent":  # the learned policy over a frozen relative-pose network
        from pipeline.relpose.agent import RelPoseAgentPolicy

        return RelPoseAgentPolicy(agent, ckpt, Path(path), num_envs)
    cls = POLICIES.get(ckpt.meta["agent"])
    if cls is None:
        raise NavpipeError(f"{path}: no actor policy for agent {ckpt.meta['agent']!r}")
    return cls(agent, ckpt, Path(path), num_envs)
