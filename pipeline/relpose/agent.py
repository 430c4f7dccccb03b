"""The learned ImageNav agent over the frozen relative-pose network: its inputs, its labelled steps, its policy.

The agent (:class:`pipeline.models.relpose_agent.RelPoseAgent`) sees, each step, the frozen network's column
features of the current panorama and a context vector (:func:`context_vector`): the network's bearing and
distance distributions for the goal panorama, their point estimates, the goal fused over the episode by dead
reckoning (:class:`pipeline.relpose.memory.GoalMemory`, the controller's memory), the previous action and
whether it was blocked, and for an agent trained with ``trail=true`` its :class:`pipeline.relpose.memory.Trail`
(where it has been around it, how often it was blocked, what it did lately). It learns the oracle's action from
them: behaviour cloning on stored oracle episodes, then DAgger (:mod:`pipeline.training.relpose_agent`).

The network is frozen, so the inputs of every stored step can be computed once (:func:`labelled_steps`), and the
same code computes them live (:class:`RelPoseAgentPolicy`): a stored episode replays the memory exactly as the
policy ran it, since the stored action is the one executed and ``info.collided`` says whether it was blocked.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.envs.imagenav.actions import NUM_ACTIONS
from pipeline.models.relpose import RelPoseLogits, RelPoseNet
from pipeline.models.relpose_agent import RelPoseAgent
from pipeline.policy import PolicyOutput
from pipeline.relpose.confidence import ErrorModel, confidence
from pipeline.relpose.controller import blocked_steps
from pipeline.relpose.geometry import to_strip
from pipeline.relpose.memory import TRAIL_DIM, ConfidentGoalMemory, GoalMemory, Motion, Trail, replay_trail
from pipeline.relpose.pairs import GOAL_VIEWS, VIEWS
from pipeline.relpose.readout import GoalReader, GoalReadout, read_out, true_readout
from pipeline.store import Episode

LABEL = "info.oracle_action"  # the oracle's action at every stored step, whoever acted
COLLIDED = "info.collided"  # whether the step before this one was blocked


CONFIDENCE_DIM = 3  # the confident memory's inputs: the estimate's resultant length and spread, the fused spread


@dataclass(frozen=True)
class ConfidentMemory:
    """The settings of an agent's confidence-weighted goal memory (:class:`ConfidentGoalMemory`): the error model
    its estimates are weighed by, and the filter's drift and gate. An agent given one also reads how sure it is
    (:data:`CONFIDENCE_DIM` more context numbers); one without keeps the fixed-rate :class:`GoalMemory`."""

    error_model: ErrorModel
    drift: float = 0.05
    gate: float = 13.8

    def to_dict(self) -> dict:
        return {"error_model": self.error_model.to_dict(), "drift": self.drift, "gate": self.gate}

    @classmethod
    def from_dict(cls, data: dict) -> ConfidentMemory:
        return cls(ErrorModel.from_dict(data["error_model"]), float(data["drift"]), float(data["gate"]))


Memory = float | ConfidentMemory  # a fixed-rate memory's rate, or a confident memory's settings


def memory_rate(memory: Memory) -> float:
    """What :meth:`Motion.for_memory` asks of a memory: a positive number when it dead-reckons (a confident one
    always does)."""
    return 1.0 if isinstance(memory, ConfidentMemory) else float(memory)


def new_memory(memory: Memory, motion: Motion | None = None) -> GoalMemory | ConfidentGoalMemory:
    """One sub-env's goal memory."""
    if isinstance(memory, ConfidentMemory):
        return ConfidentGoalMemory(memory.drift, memory.gate, motion)
    return GoalMemory(float(memory), motion)


@dataclass
class GoalInputs:
    """What a memory gives the agent over P steps: the fused goal's (bearing, distance) (P, 2), and for a
    confident memory its :data:`CONFIDENCE_DIM` confidence numbers (P, 3), else None."""

    fused: np.ndarray
    confidence: np.ndarray | None = field(default=None)


def estimate_errors(model: ErrorModel | None, readout: GoalReadout, scale: float) -> np.ndarray | None:
    """(P, 4) for a confident memory (``model``): each estimate's resultant length, distance spread (m), and the
    bearing (radians) and distance (m) errors the model expects of it; None for a fixed-rate memory."""
    if model is None:
        return None
    resultant, spread = confidence(readout, scale)
    return np.stack([resultant, spread, *model.errors(resultant, readout.distance)], axis=1)


def memory_step(
    memory: GoalMemory | ConfidentGoalMemory, action: int, hit: bool, readout: GoalReadout, t: int,
    errors: np.ndarray | None, scale: float,
) -> tuple[float, float, np.ndarray | None]:  # fmt: skip
    """Step ``memory`` with row ``t`` of ``readout`` (and of :func:`estimate_errors`): the fused (bearing,
    distance), and for a confident memory its confidence inputs (the estimate's resultant length, its spread and
    the fused spread, both over ``scale``)."""
    bearing, distance = float(readout.bearing[t]), float(readout.distance[t])
    if errors is None:
        return (*memory.step(action, hit, bearing, distance), None)
    resultant, spread, sigma_b, sigma_d = errors[t]
    fused = memory.step(action, hit, bearing, distance, float(sigma_b), float(sigma_d))
    extra = np.array([resultant, spread / scale, min(memory.spread(), scale) / scale], np.float32)
    return (*fused, extra)


def previous_slot(net: RelPoseNet) -> int:
    """Where the previous action's one-hot begins in :func:`context_vector`'s layout (after the two distributions
    and the six numbers of the estimate and the fused goal); the blocked flag follows it."""
    return net.columns + net.distance_bins + 6


def context_dim(net: RelPoseNet, trail: bool = False, confident: bool = False) -> int:
    """The context vector's length for ``net``'s bins, with the confident memory's and the trail's features after
    it or not."""
    extra = (CONFIDENCE_DIM if confident else 0) + (TRAIL_DIM if trail else 0)
    return previous_slot(net) + (NUM_ACTIONS + 1) + 1 + extra


def context_vector(
    net: RelPoseNet, readout: GoalReadout, goal: GoalInputs, prev_action: np.ndarray, collided: np.ndarray
) -> np.ndarray:
    """(P, context_dim) float32: the bearing and distance distributions, the estimate and the fused goal
    (cos, sin of the bearing, distance over the network's range), the previous action one-hot (first slot: none,
    at an episode's first step), the blocked flag, and a confident memory's confidence numbers."""
    fused = goal.fused
    scale = net.max_distance
    estimate = [np.cos(readout.bearing), np.sin(readout.bearing), readout.distance / scale]
    memory = [np.cos(fused[:, 0]), np.sin(fused[:, 0]), np.minimum(fused[:, 1], scale) / scale]
    previous = np.eye(NUM_ACTIONS + 1, dtype=np.float32)[np.asarray(prev_action) + 1]
    extra = [] if goal.confidence is None else [goal.confidence]
    return np.concatenate(
        [readout.bearing_probs, readout.distance_probs, np.stack(estimate + memory, axis=1), previous,
         np.asarray(collided, np.float32)[:, None], *extra], axis=1,
    ).astype(np.float32)  # fmt: skip


def previous_and_blocked(net: RelPoseNet, context: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The previous action (-1: none) and the blocked flag that :func:`context_vector` wrote into ``context``."""
    first = previous_slot(net)
    previous = np.argmax(context[:, first : first + NUM_ACTIONS + 1], axis=1) - 1
    return previous.astype(np.int64), context[:, first + NUM_ACTIONS + 1] > 0.5


def with_trail(net: RelPoseNet, steps: LabelledSteps, motion: Motion | None = None) -> LabelledSteps:
    """``steps`` with each step's :class:`Trail` features after its context, replayed per episode from the
    previous actions and blocked flags the context holds: what the policy computes live from the same two."""
    trail, parts = Trail(motion), []
    bounds = np.flatnonzero(np.diff(steps.episode)) + 1
    for rows in np.split(np.arange(len(steps)), bounds):
        parts.append(replay_trail(trail, *previous_and_blocked(net, steps.context[rows])))
    context = np.concatenate([steps.context, np.concatenate(parts)], axis=1).astype(np.float32)
    return LabelledSteps(steps.columns, context, steps.labels, steps.episode)


def replay_memory(
    memory: GoalMemory | ConfidentGoalMemory, model: ErrorModel | None, readout: GoalReadout,
    prev_action: np.ndarray, collided: np.ndarray, scale: float,
) -> GoalInputs:  # fmt: skip
    """The memory's inputs over one episode's steps, from its start (``model``: a confident memory's)."""
    memory.reset()
    fused, extra = np.empty((len(prev_action), 2)), []
    errors = estimate_errors(model, readout, scale)
    for t, (action, hit) in enumerate(zip(prev_action, collided, strict=True)):
        bearing, distance, more = memory_step(memory, int(action), bool(hit), readout, t, errors, scale)
        fused[t] = bearing, distance
        extra.append(more)
    return GoalInputs(fused, None if model is None else np.stack(extra).reshape(len(fused), CONFIDENCE_DIM))


@dataclass
class LabelledSteps:
    """The agent's inputs at stored steps and the oracle's action there: columns (F, dim, N) float16, context
    (F, C) float32, labels (F,) int64, and the position of each step's episode among those labelled together
    (F,): steps of one episode are contiguous, in order."""

    columns: torch.Tensor
    context: np.ndarray
    labels: np.ndarray
    episode: np.ndarray

    def __len__(self) -> int:
        return len(self.labels)

    @staticmethod
    def join(parts: list[LabelledSteps]) -> LabelledSteps:
        return LabelledSteps(
            torch.cat([p.columns for p in parts]), np.concatenate([p.context for p in parts]),
            np.concatenate([p.labels for p in parts]), np.concatenate([p.episode for p in parts]),
        )  # fmt: skip


FIELDS = [*VIEWS, *GOAL_VIEWS, "action", LABEL, COLLIDED]
FRAMES_AT_ONCE = 512  # panoramas encoded and scored per forward pass when labelling stored steps
# The privileged agent's goal, read from the env's info instead of estimated (GOALS: which the agent reads).
TRUE_GOAL = ("info.goal_bearing", "info.goal_distance")
GOALS = ("estimate", "true")


def fields_for(goal: str) -> list[str]:
    """The stored fields the agent's inputs need, for its goal source."""
    return [*FIELDS, *TRUE_GOAL] if goal == "true" else list(FIELDS)


@torch.no_grad()
def labelled_steps(
    net: RelPoseNet,
    episodes: Iterable[Episode],
    memory: Memory,
    chunk: int = 16,
    goal: str = "estimate",
    motion: Motion | None = None,
    trail: bool = False,
) -> LabelledSteps:
    """The agent's inputs and labels at every step of ``episodes`` (read with ``fields_for(goal)``), ``chunk``
    episodes encoded at a time. ``memory``: a fixed-rate memory's rate or a :class:`ConfidentMemory`.
    ``goal="true"``: the goal's read-out is the true one (:func:`true_readout`).
    ``motion``: that of the env that played them (its config's), which the memory dead-reckons with.
    ``trail``: the :class:`Trail` features after the context (:func:`with_trail`)."""
    net.eval()
    parts, batch, count = [], [], 0
    gm = new_memory(memory, motion)
    model = memory.error_model if isinstance(memory, ConfidentMemory) else None

    def flush() -> None:
        strips = np.concatenate([to_strip(np.stack([ep.data[v] for v in VIEWS], axis=1)) for ep in batch])
        goals = to_strip(np.stack([np.stack([ep.data[v][0] for v in GOAL_VIEWS]) for ep in batch]))
        lengths = [len(ep) for ep in batch]
        # In slices of FRAMES_AT_ONCE: 16 time-outs of 500 steps are 8,000 panoramas, whose activations at once
        # took 11 GB.
        columns = torch.cat([net.encode(torch.from_numpy(strips[i : i + FRAMES_AT_ONCE]))
                             for i in range(0, len(strips), FRAMES_AT_ONCE)])  # fmt: skip
        goal_of = len(columns) + torch.repeat_interleave(torch.arange(len(batch)), torch.tensor(lengths))
        prepared = net.prepare(torch.cat([columns, net.encode(torch.from_numpy(goals))]))  # each goal once
        scored = [
            net.score(prepared.take(torch.arange(i, min(i + FRAMES_AT_ONCE, len(columns)))),
                      prepared.take(goal_of[i : i + FRAMES_AT_ONCE]))
            for i in range(0, len(columns), FRAMES_AT_ONCE)
        ]  # fmt: skip
        joined = (torch.cat([getattr(x, name) for x in scored]) for name in ("bearing", "yaw", "distance"))
        readout = read_out(net, RelPoseLogits(*joined))
        offset = 0
        for k, ep in enumerate(batch):
            rows = slice(offset, offset + lengths[k])
            acted = ep.data["action"].reshape(-1).astype(np.int64)
            prev = np.concatenate([[-1], acted[:-1]])
            hit = ep.data[COLLIDED].reshape(-1).astype(bool)
            one = GoalReadout(*(x[rows] for x in vars(readout).values()))
            if goal == "true":
                one = true_readout(net, ep.data[TRUE_GOAL[0]], ep.data[TRUE_GOAL[1]])
            inputs = replay_memory(gm, model, one, prev, hit, net.max_distance)
            parts.append(LabelledSteps(
                columns[rows].half(), context_vector(net, one, inputs, prev, hit),
                ep.data[LABEL].reshape(-1).astype(np.int64), np.full(lengths[k], count + k),
            ))  # fmt: skip
            offset += lengths[k]
        batch.clear()

    for ep in episodes:
        batch.append(ep)
        if len(batch) == chunk:
            flush()
            count += chunk
    if batch:
        flush()
    steps = LabelledSteps.join(parts)
    return with_trail(net, steps, motion) if trail else steps


class RelPoseAgentPolicy:
    """Plays a RelPoseAgent checkpoint: the frozen network's read-out, the goal memory, and the action of highest
    probability, or with ``sample_actions`` in its config (PPO's behaviour policy) an action sampled from each
    sub-env's generator, seeded by the episode's policy seed: either way the same episode plays the same way."""

    def __init__(self, agent: RelPoseAgent, ckpt, path: Path, num_envs: int):
        self.agent = agent.eval()
        self.name = str(path)
        self.version = ckpt.version
        # The agent's own memory settings (a confident memory's), else the run's fixed rate.
        memory: Memory = float(ckpt.meta.get("config", {}).get("memory", 0.9))
        if agent.memory is not None:
            memory = ConfidentMemory.from_dict(agent.memory)
        self.goal = str(ckpt.meta.get("config", {}).get("goal", "estimate"))  # "true": the privileged agent
        self.sample = bool(ckpt.meta.get("config", {}).get("sample_actions", False))
        self.trail = bool(ckpt.meta.get("config", {}).get("trail", False))  # the Trail's features as inputs
        self.trails = [Trail() for _ in range(num_envs)]
        self.generators = [torch.Generator().manual_seed(k) for k in range(num_envs)]
        self.memory = memory
        self.model = memory.error_model if isinstance(memory, ConfidentMemory) else None
        self.memories = [new_memory(memory) for _ in range(num_envs)]
        self.reader = GoalReader(agent.relpose, num_envs)
        self.prev = np.full(num_envs, -1, np.int64)

    def bind_env(self, env_config: dict[str, Any]) -> None:
        """Dead-reckon with the motion of the env played (the actors call this before the first episode)."""
        motion = Motion.for_memory(env_config, memory_rate(self.memory), f"the agent of {self.name}")
        self.memories = [new_memory(self.memory, motion) for _ in self.memories]
        self.trails = [Trail(motion) for _ in self.trails]

    def reset(self, env_index: int, seed: int, augmentation_seed: int = 0) -> None:
        self.memories[env_index].reset()
        self.trails[env_index].reset()
        self.reader.reset(env_index)
        self.prev[env_index] = -1
        self.generators[env_index].manual_seed(int(seed))

    def executed(self, actions: np.ndarray) -> None:
        """The actions the envs took (DAgger's mixture may take the oracle's): the memory moves by those."""
        self.prev = np.asarray(actions, np.int64).reshape(len(self.prev)).copy()

    @torch.no_grad()
    def act(self, obs: dict[str, np.ndarray], infos: list[dict[str, Any]]) -> PolicyOutput:
        n = len(self.memories)
        columns, readout = self.reader.read(obs)
        if self.agent.top is not None:  # its own column features, over the frozen trunk's
            columns = self.agent.top(self.agent.trunk(torch.from_numpy(to_strip(np.asarray(obs["rgb"])))))
        if self.goal == "true":
            bearing = [float(info["goal_bearing"]) for info in infos]
            readout = true_readout(
                self.agent.relpose, np.array(bearing), np.array([info["goal_distance"] for info in infos])
            )
        hit = np.array(blocked_steps(infos, n))
        scale = self.agent.relpose.max_distance
        errors = estimate_errors(self.model, readout, scale)
        steps = [memory_step(m, int(self.prev[i]), bool(hit[i]), readout, i, errors, scale)
                 for i, m in enumerate(self.memories)]  # fmt: skip
        goal = GoalInputs(np.array([s[:2] for s in steps]).reshape(n, 2))
        if self.model is not None:
            goal.confidence = np.stack([s[2] for s in steps])
        context = context_vector(self.agent.relpose, readout, goal, self.prev, hit)
        if self.trail:
            trail = np.stack([t.step(int(self.prev[i]), bool(hit[i])) for i, t in enumerate(self.trails)])
            context = np.concatenate([context, trail], axis=1)
        columns, context = columns.half(), torch.from_numpy(context)
        logits = self.agent(columns, context)
        if self.sample:
            probs = torch.softmax(logits, -1)
            actions = np.array(
                [int(torch.multinomial(probs[i], 1, generator=g)) for i, g in enumerate(self.generators)]
            )
        else:
            actions = logits.argmax(-1).numpy().astype(np.int64)
        log_probs = torch.log_softmax(logits, -1).gather(1, torch.from_numpy(actions)[:, None])[:, 0].numpy()
        values = self.agent.value(columns, context).numpy() if self.agent.critic is not None else np.zeros(n)
        self.prev = actions.copy()
        return PolicyOutput(actions.astype(np.int64), log_probs.astype(np.float32), values.astype(np.float32))
