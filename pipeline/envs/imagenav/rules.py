"""ImageNav's rules, once, as functions over arrays of N worlds (their grids in a :class:`.WorldGrids`).

Movement and collision, the success / stop rule, the reward (paper section 4.2, eq. 2 and 3), the geodesic
follower's action (the oracle label every step stores) and the goal's distance and bearing. The single env calls
them with N = 1 on its own grids, the native vector env (:mod:`.vector`) with all its worlds, and the learner
recomputes rewards from stored info with :func:`rewards` (``pipeline/algos/rewards.py``), so all of them play by
the same rules. Row i of ``pose`` (x, y, yaw) is world i.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from pipeline.envs.angles import wrap_angle
from pipeline.envs.imagenav.actions import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from pipeline.envs.imagenav.config import ImageNavConfig
from pipeline.envs.imagenav.world_grids import WorldGrids

NO_ACTION = -1  # a world that does not act this step (the vector env's world that restarts instead)


def _elementwise(fn: Callable[[float, float], float], a: ArrayLike, b: ArrayLike) -> np.ndarray:
    """``fn`` (math.hypot, math.atan2) over arrays. Python's, not numpy's: numpy's SIMD versions differ from them
    in the last bit now and then, and with the CPU they dispatch on, but these values set sample counts and are
    stored as labels, so they must not change with the machine (nor from what stored datasets hold)."""
    a, b = np.broadcast_arrays(np.asarray(a, np.float64), np.asarray(b, np.float64))
    return np.fromiter(map(fn, a.ravel().tolist(), b.ravel().tolist()), np.float64, a.size).reshape(a.shape)


# ---- collision ---------------------------------------------------------------------------------------------
def is_free(grids: WorldGrids, x: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Whether the agent's centre may stand at (x, y) of world ``w``: inside the apartment, on a navigable cell."""
    inside = (x >= 0) & (x < grids.width[w]) & (y >= 0) & (y < grids.height[w])
    rows, cols = grids.cells(x, y, w)
    return inside & grids.navigable[w, rows, cols]


def segment_free(
    grids: WorldGrids, x0: np.ndarray, y0: np.ndarray, x1: np.ndarray, y1: np.ndarray, w: np.ndarray
) -> np.ndarray:
    """Whether each straight move (flat arrays) is free at points every half cell, so no step tunnels through a
    thin wall; the move's start is not checked (the agent stands there)."""
    dx, dy = x1 - x0, y1 - y0
    counts = np.maximum(2, (_elementwise(math.hypot, dx, dy) / (grids.cell_size / 2)).astype(np.int64) + 1)
    free = np.empty(len(x0), bool)
    for n in np.unique(counts):
        sel = np.flatnonzero(counts == n)
        t = np.linspace(0.0, 1.0, int(n))[1:]
        px, py = x0[sel, None] + dx[sel, None] * t, y0[sel, None] + dy[sel, None] * t
        free[sel] = is_free(grids, px, py, w[sel, None]).all(axis=1)
    return free


# ---- movement ----------------------------------------------------------------------------------------------
def move_forward(
    grids: WorldGrids, pose: np.ndarray, moving: np.ndarray, forward_step: float, slide: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Step the ``moving`` worlds' poses (in place) ``forward_step`` along their heading where the way is free.

    With ``slide``, a blocked step keeps the larger free component of the move (habitat's sliding), which still
    counts as a collision. Returns the distance each world moved and whether it collided.
    """
    moved, collided = np.zeros(len(pose)), np.zeros(len(pose), bool)
    idx = np.flatnonzero(moving)
    if idx.size == 0:
        return moved, collided
    x, y, yaw = pose[idx, 0], pose[idx, 1], pose[idx, 2]
    dx, dy = forward_step * np.cos(yaw), forward_step * np.sin(yaw)
    candidates = [(dx, dy)]
    if slide:
        zero, first_x = np.zeros_like(dx), np.abs(dx) >= np.abs(dy)
        candidates.append((np.where(first_x, dx, zero), np.where(first_x, zero, dy)))
        candidates.append((np.where(first_x, zero, dx), np.where(first_x, dy, zero)))
    pending = np.ones(idx.size, bool)
    for rank, (mx, my) in enumerate(candidates):
        t = np.flatnonzero(pending & ((mx != 0) | (my != 0)))
        nx, ny = x[t] + mx[t], y[t] + my[t]
        ok = segment_free(grids, x[t], y[t], nx, ny, idx[t])
        done = t[ok]
        pose[idx[done], 0], pose[idx[done], 1] = nx[ok], ny[ok]
        moved[idx[done]] = _elementwise(math.hypot, mx[done], my[done])
        collided[idx[done]] = rank > 0
        pending[done] = False
    collided[idx[pending]] = True
    return moved, collided


def apply_actions(
    grids: WorldGrids, pose: np.ndarray, actions: np.ndarray, cfg: ImageNavConfig
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each world's pose after its action (paper section 3: forward ``cfg.forward_step`` m, turns of
    ``cfg.turn_degrees``), the distance it moved and whether it collided; STOP and NO_ACTION keep the pose."""
    pose = np.array(pose, dtype=np.float64)
    moved, collided = move_forward(grids, pose, actions == MOVE_FORWARD, cfg.forward_step, cfg.slide)
    sign = np.where(actions == TURN_LEFT, 1.0, np.where(actions == TURN_RIGHT, -1.0, 0.0))
    turning = sign != 0
    pose[turning, 2] = wrap_angle(pose[turning, 2] + sign[turning] * math.radians(cfg.turn_degrees))
    return pose, moved, collided


# ---- success, the end of an episode, reward -----------------------------------------------------------------
class Outcome(NamedTuple):
    """How a step ends each world's episode, (N,) bools."""

    terminated: np.ndarray  # the world chose STOP
    truncated: np.ndarray  # it acted, did not stop, and has used its ``max_steps``
    success: np.ndarray  # STOP within ``success_distance`` of the goal (geodesic)


def outcome(actions: np.ndarray, distance: np.ndarray, steps: np.ndarray, cfg: ImageNavConfig) -> Outcome:
    """How each world's step ends its episode (paper section 3); ``distance`` and ``steps`` are after the step."""
    terminated = actions == STOP
    success = terminated & (distance <= cfg.success_distance)
    truncated = (actions != NO_ACTION) & ~terminated & (steps >= cfg.max_steps)
    return Outcome(terminated, truncated, success)


def rewards(
    cfg: ImageNavConfig, success: np.ndarray, before: np.ndarray, after: np.ndarray, kind: str | None = None
) -> np.ndarray:
    """Paper eq. 2 (``dense``: success_reward * success - (d_after - d_before) + slack) or eq. 3 (``sparse``:
    success_reward * success + slack), with d the geodesic distance; constants and, unless ``kind`` names
    another, the variant come from ``cfg``."""
    reward = cfg.success_reward * np.asarray(success) + cfg.slack_reward
    if (kind or cfg.reward) == "dense":
        reward = reward - (np.asarray(after) - np.asarray(before))
    return reward


class Step(NamedTuple):
    """What one step did to each world, (N, ...) arrays."""

    pose: np.ndarray
    moved: np.ndarray  # metres moved, for the path length
    collided: np.ndarray
    distance: np.ndarray  # geodesic distance to the goal after the step
    reward: np.ndarray
    outcome: Outcome


def step(
    grids: WorldGrids, pose: np.ndarray, distance: np.ndarray, steps: np.ndarray, actions: np.ndarray,
    cfg: ImageNavConfig,
) -> Step:  # fmt: skip
    """One step of every world: ``distance`` is before it, ``steps`` counts it. A NO_ACTION world earns 0."""
    pose, moved, collided = apply_actions(grids, pose, actions, cfg)
    after = grids.geodesic_at(pose[:, 0], pose[:, 1], np.arange(len(pose)))
    end = outcome(actions, after, steps, cfg)
    reward = np.where(actions == NO_ACTION, 0.0, rewards(cfg, end.success, distance, after))
    return Step(pose, moved, collided, after, reward, end)


# ---- labels --------------------------------------------------------------------------------------------------
def follower_actions(
    grids: WorldGrids, pose: np.ndarray, cfg: ImageNavConfig, stop_distance: float | None = None
) -> np.ndarray:
    """The geodesic follower's action in every world, (N,): greedy, like habitat's ShortestPathFollower.

    Among the headings whole turns reach, take the one whose forward step lowers the geodesic distance most;
    move if it is the current heading, else turn towards it (ties go to the smallest turn, left first). STOP
    within ``stop_distance`` (default: one forward step inside the success radius, so rounding never turns a
    success into a failure), or when no step gets closer and the agent already counts as arrived.
    """
    if stop_distance is None:
        stop_distance = cfg.success_distance - cfg.forward_step
    n, w = len(pose), np.arange(len(pose))
    x, y, yaw = pose[:, 0], pose[:, 1], pose[:, 2]
    here = grids.geodesic_at(x, y, w)
    turn = math.radians(cfg.turn_degrees)
    n_turns = int(round(math.pi / turn))
    ks = np.array(sorted(range(-n_turns + 1, n_turns + 1), key=lambda k: (abs(k), -k)))
    heading = wrap_angle(yaw[:, None] + ks[None, :] * turn)
    nx = x[:, None] + cfg.forward_step * np.cos(heading)
    ny = y[:, None] + cfg.forward_step * np.sin(heading)
    wk = np.broadcast_to(w[:, None], nx.shape)
    x0, y0 = (np.broadcast_to(v[:, None], nx.shape).ravel() for v in (x, y))
    free = segment_free(grids, x0, y0, nx.ravel(), ny.ravel(), wk.ravel()).reshape(nx.shape)
    value = grids.geodesic_at(nx, ny, wk)
    best_k, best_value = np.zeros(n, np.int64), np.full(n, np.inf)
    for j, k in enumerate(ks):
        better = free[:, j] & (value[:, j] < best_value - 1e-9)
        best_k = np.where(better, k, best_k)
        best_value = np.where(better, value[:, j], best_value)
    move = np.where(best_k == 0, MOVE_FORWARD, np.where(best_k > 0, TURN_LEFT, TURN_RIGHT))
    arrived = (best_value >= here) & (here <= cfg.success_distance)
    return np.where((here <= stop_distance) | arrived, STOP, move).astype(np.int64)


def goal_in_agent_frame(pose: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(distance, bearing) of each goal position (N, >=2) from each pose (N, 3): bearing in radians,
    counter-clockwise from the heading, in [-pi, pi)."""
    dx, dy = goal[:, 0] - pose[:, 0], goal[:, 1] - pose[:, 1]
    return _elementwise(math.hypot, dx, dy), wrap_angle(_elementwise(math.atan2, dy, dx) - pose[:, 2])


def spl(success: np.ndarray, start_distance: np.ndarray, path_length: np.ndarray) -> np.ndarray:
    """Success weighted by path length (Anderson et al. 2018, habitat's definition)."""
    return success * start_distance / np.maximum(start_distance, path_length)
