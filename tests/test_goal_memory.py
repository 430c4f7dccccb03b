"""The confidence of an estimate and the goal memory that fuses by it (pipeline/relpose/confidence.py, memory.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.envs.imagenav.actions import MOVE_FORWARD, TURN_LEFT
from pipeline.relpose.confidence import (
    ErrorModel,
    distance_spread,
    fit_error_model,
    resultant_length,
    uninformed_model,
)
from pipeline.relpose.memory import ConfidentGoalMemory, GoalMemory


def test_a_confident_sighting_survives_ten_noisy_estimates():
    """The goal is 3 m straight ahead. One confident estimate says so; then ten vague ones scatter around it
    (up to 2 m off). The confident memory stays within 0.3 m of the goal; the fixed-rate average does not."""
    rng = np.random.default_rng(0)
    confident, fixed = ConfidentGoalMemory(), GoalMemory(0.9)
    confident.step(None, False, 0.0, 3.0, math.radians(3), 0.15)
    fixed.step(None, False, 0.0, 3.0)
    for _ in range(10):
        bearing, distance = rng.uniform(-0.6, 0.6), rng.uniform(1.5, 5.0)
        confident.step(None, False, bearing, distance, math.radians(60), 2.0)
        fixed.step(None, False, bearing, distance)
    assert np.linalg.norm(confident.goal - [3.0, 0.0]) < 0.3
    assert np.linalg.norm(fixed.goal - [3.0, 0.0]) > 0.3
    assert confident.spread() < 0.5


def test_the_fused_goal_follows_the_agent_by_dead_reckoning():
    """After a sighting 2 m ahead, the agent turns left 90 degrees and steps 1 m: the goal is then 2.24 m away,
    behind it to its right, and the vague estimates meanwhile do not move it."""
    memory = ConfidentGoalMemory()
    memory.step(None, False, 0.0, 2.0, math.radians(2), 0.1)
    for _ in range(9):
        memory.step(TURN_LEFT, False, 0.0, 4.0, 1.2, 3.0)  # vague estimates while turning
    for _ in range(4):
        bearing, distance = memory.step(MOVE_FORWARD, False, 1.0, 4.0, 1.2, 3.0)
    assert distance == pytest.approx(math.hypot(2.0, 1.0), abs=0.1)
    assert bearing == pytest.approx(math.atan2(-1.0, 2.0) - math.pi / 2, abs=0.1)  # behind, to its right


def test_a_surer_estimate_that_disagrees_takes_over():
    """A confident wrong belief (4 m ahead) is replaced by a surer estimate that disagrees (1 m to the left),
    and a vaguer one that disagrees is dropped instead."""
    memory = ConfidentGoalMemory()
    memory.step(None, False, 0.0, 4.0, math.radians(5), 0.3)
    memory.step(None, False, math.pi / 2, 1.0, math.radians(80), 3.0)  # vaguer than the belief
    assert np.linalg.norm(memory.goal - [4.0, 0.0]) < 0.5
    memory.step(None, False, math.pi / 2, 1.0, math.radians(2), 0.05)  # surer: takes over
    assert np.linalg.norm(memory.goal - [0.0, 1.0]) < 0.1


def test_confidence_signals_of_sharp_and_flat_distributions():
    sharp, flat = np.zeros((1, 32)), np.full((1, 32), 1 / 32)
    sharp[0, 5] = 1.0
    assert resultant_length(sharp)[0] == pytest.approx(1.0)
    assert resultant_length(flat)[0] == pytest.approx(0.0, abs=1e-9)
    assert distance_spread(sharp, 5.0)[0] == pytest.approx(0.0, abs=1e-9)
    assert distance_spread(flat, 5.0)[0] == pytest.approx(5.0 / math.sqrt(12), rel=0.01)


def test_the_fitted_error_model_ranks_errors_by_confidence():
    """Pairs whose error shrinks as the resultant length grows: the table's error falls row by row, and the
    model survives its JSON round trip."""
    rng = np.random.default_rng(1)
    resultant = rng.uniform(0, 1, 4000)
    distance = rng.uniform(0, 5, 4000)
    bearing_error = rng.normal(0, 1.0 - 0.9 * resultant)
    distance_error = rng.normal(0, 0.1 + 0.2 * distance)
    model = fit_error_model(resultant, distance, bearing_error, distance_error)
    rows = np.asarray(model.bearing_error)[:, 0]
    assert (np.diff(rows) < 0).all()
    columns = np.asarray(model.distance_error)[2]
    assert (np.diff(columns) > 0).all()
    assert ErrorModel.from_dict(model.to_dict()) == model
    b, d = model.errors(np.array([0.05, 0.95]), np.array([0.5, 4.0]))
    assert b[0] > b[1] and d[1] > d[0]
    with pytest.raises(ValueError, match="too few"):
        fit_error_model(resultant[:10], distance[:10], bearing_error[:10], distance_error[:10])


def test_the_uninformed_model_weighs_every_estimate_the_same():
    model = uninformed_model(5.0)
    b, d = model.errors(np.array([0.0, 0.5, 1.0]), np.array([0.1, 2.0, 9.0]))
    assert np.all(b == b[0]) and np.all(d == 5.0)
