"""ImageNav's privileged oracle as one function: the geodesic follower's action from a pose.

The env stores this action at every step (``info["oracle_action"]``), whatever policy acts, so any dataset
carries dense labels for imitation (BC, DAgger) for free; :class:`pipeline.envs.imagenav.scripted.GeodesicFollower`
plays it. It reads privileged state (the goal's geodesic field), so it is a label, never a policy input.
"""

from __future__ import annotations

import math
from typing import Protocol

from pipeline.envs.angles import wrap_angle
from pipeline.envs.imagenav.actions import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT


class _Navigable(Protocol):
    """What the follower needs of an env: the goal's geodesic field and the walls."""

    def geodesic(self, x: float, y: float) -> float: ...
    def segment_free(self, x0: float, y0: float, x1: float, y1: float) -> bool: ...


def follower_action(
    env: _Navigable, pose: tuple[float, float, float], forward_step: float, turn_degrees: float,
    success_distance: float, stop_distance: float,
) -> int:  # fmt: skip
    """Greedy geodesic following, like habitat's ShortestPathFollower on our grid.

    Among the headings reachable by whole turns, pick the one whose forward step lowers the geodesic distance
    most; move forward if it is the current heading, else turn towards it. Stop once within ``stop_distance``
    (a margin inside the success radius, so that rounding never turns a success into a failure).
    """
    x, y, yaw = pose
    here = env.geodesic(x, y)
    if here <= stop_distance:
        return STOP
    turn = math.radians(turn_degrees)
    n_turns = int(round(math.pi / turn))
    best_k, best_value = 0, math.inf
    # k = 0 first, then +-1, +-2, ...: ties go to the smallest turn.
    for k in sorted(range(-n_turns + 1, n_turns + 1), key=lambda k: (abs(k), -k)):
        heading = wrap_angle(yaw + k * turn)
        nx, ny = x + forward_step * math.cos(heading), y + forward_step * math.sin(heading)
        if not env.segment_free(x, y, nx, ny):
            continue
        value = env.geodesic(nx, ny)
        if value < best_value - 1e-9:
            best_k, best_value = k, value
    if best_value >= here and here <= success_distance:
        return STOP  # no step gets closer and we already count as arrived
    if best_k == 0:
        return MOVE_FORWARD
    return TURN_LEFT if best_k > 0 else TURN_RIGHT


def goal_in_agent_frame(pose, goal) -> tuple[float, float]:
    """(distance, bearing) of the goal position from the agent: bearing in radians, counter-clockwise from its
    heading, in [-pi, pi)."""
    dx, dy = goal[0] - pose[0], goal[1] - pose[1]
    return math.hypot(dx, dy), wrap_angle(math.atan2(dy, dx) - pose[2])
