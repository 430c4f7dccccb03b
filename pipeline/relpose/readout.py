"""What the relative-pose network says of each sub-env's goal, step by step: the shared front end of every policy
that acts on it (the controller, :mod:`pipeline.relpose.controller`; the learned agent, :mod:`pipeline.relpose.agent`).

The goal panorama is encoded once per episode and the current one every step; the pair's logits are read out as
the bearing's and distance's distributions and their point estimates (the bearing's strongest mode, the
distance's expectation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from pipeline.models.relpose import Prepared, RelPoseLogits, RelPoseNet
from pipeline.relpose.geometry import angle_to_column, column_to_angle, to_strip
from pipeline.relpose.loss import circular_peak, expected_distance


@dataclass
class GoalReadout:
    """P pairs' read-out: distributions over the bearing's columns (P, N) and the distance's bins (P, K), and the
    point estimates, bearing in radians (CCW from the heading) and distance in metres, (P,) each."""

    bearing_probs: np.ndarray
    distance_probs: np.ndarray
    bearing: np.ndarray
    distance: np.ndarray


def true_readout(net: RelPoseNet, bearing: np.ndarray, distance: np.ndarray) -> GoalReadout:
    """The read-out an exact estimator would give for the true goal (bearing in radians, straight-line distance in
    metres): one-hot distributions at the true column and distance bin. The privileged input (PointNav's GPS and
    compass), which separates estimating the goal from navigating to it."""
    bearing, distance = np.asarray(bearing, np.float64).reshape(-1), np.asarray(distance, np.float64).reshape(-1)
    columns = np.floor(angle_to_column(bearing, net.columns) + 0.5).astype(np.int64) % net.columns
    bins = np.clip((distance / net.max_distance * net.distance_bins).astype(np.int64), 0, net.distance_bins - 1)
    return GoalReadout(
        np.eye(net.columns, dtype=np.float32)[columns],
        np.eye(net.distance_bins, dtype=np.float32)[bins],
        bearing,
        distance,
    )


def read_out(net: RelPoseNet, logits: RelPoseLogits) -> GoalReadout:
    return GoalReadout(
        torch.softmax(logits.bearing, dim=-1).numpy(),
        torch.softmax(logits.distance, dim=-1).numpy(),
        column_to_angle(circular_peak(logits.bearing).numpy(), net.columns),
        expected_distance(logits.distance, net.max_distance).numpy(),
    )


class GoalReader:
    """Per sub-env: the goal panorama's features (encoded and prepared at the episode's first step), and each
    step's read-out of the current panorama against them."""

    def __init__(self, net: RelPoseNet, num_envs: int):
        self.net = net.eval()
        self.goal: torch.Tensor | None = None
        self.prepared_goal: Prepared | None = None
        self.needs_goal = np.ones(num_envs, bool)

    def reset(self, env_index: int) -> None:
        self.needs_goal[env_index] = True

    @torch.no_grad()
    def read(self, obs: dict[str, np.ndarray]) -> tuple[torch.Tensor, GoalReadout]:
        """The current panoramas' column features (N, dim, columns) and their goals' read-out."""
        current = self.net.encode(torch.from_numpy(to_strip(np.asarray(obs["rgb"]))))
        if self.goal is None or self.goal.shape != current.shape:
            self.goal, self.needs_goal[:] = torch.zeros_like(current), True
        todo = np.flatnonzero(self.needs_goal)
        if todo.size:
            self.goal[todo] = self.net.encode(torch.from_numpy(to_strip(np.asarray(obs["goal"])[todo])))
            self.needs_goal[todo] = False
            self.prepared_goal = self.net.prepare(self.goal)  # only when a goal changed: at episode starts
        return current, read_out(self.net, self.net.score(self.net.prepare(current), self.prepared_goal))
