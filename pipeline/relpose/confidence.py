"""How sure the relative-pose network is of one estimate, and how large its error is likely to be.

Two numbers read off the network's own distributions say how sure it is (:func:`confidence`): the bearing
distribution's resultant length (1: all mass on one column; 0: spread around the circle) and the distance
distribution's spread in metres. Neither is an error in metres or radians, so an :class:`ErrorModel`, a table
fitted on held-out pairs of training scenes, turns them into one: the bearing's and distance's typical error
(their 68th percentile, one sigma were the errors normal) in each cell of (resultant length, estimated distance).
The estimated distance is in the table because the network's distance error grows with distance, and a far goal
seen through a doorway is a biased one; the goal memory (:class:`pipeline.relpose.memory.ConfidentGoalMemory`)
weighs each estimate by these errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.relpose.geometry import column_to_angle
from pipeline.relpose.readout import GoalReadout

QUANTILE = 0.68  # the error a cell of the model reports: one sigma were the errors normal
MIN_PAIRS = 20  # a cell with fewer fitted pairs takes its resultant-length row's error over every distance


def resultant_length(bearing_probs: np.ndarray) -> np.ndarray:
    """(P,) the length of the bearing distribution's mean unit vector over the strip's columns, in [0, 1]."""
    columns = bearing_probs.shape[-1]
    angles = column_to_angle(np.arange(columns), columns)
    x, y = bearing_probs @ np.cos(angles), bearing_probs @ np.sin(angles)
    return np.hypot(x, y)


def distance_spread(distance_probs: np.ndarray, max_distance: float) -> np.ndarray:
    """(P,) the distance distribution's standard deviation in metres, over the centres of its bins."""
    bins = distance_probs.shape[-1]
    centres = (np.arange(bins) + 0.5) * max_distance / bins
    mean = distance_probs @ centres
    return np.sqrt(np.maximum(distance_probs @ centres**2 - mean**2, 0.0))


def confidence(readout: GoalReadout, max_distance: float) -> tuple[np.ndarray, np.ndarray]:
    """The two confidence signals of each pair: resultant length of the bearing, spread of the distance (m)."""
    return resultant_length(readout.bearing_probs), distance_spread(readout.distance_probs, max_distance)


@dataclass(frozen=True)
class ErrorModel:
    """Typical bearing error (radians) and distance error (metres) by resultant-length bin (rows) and estimated
    distance bin (columns); ``r_edges`` and ``d_edges`` are the inner edges of the bins."""

    r_edges: tuple[float, ...]
    d_edges: tuple[float, ...]
    bearing_error: tuple[tuple[float, ...], ...]
    distance_error: tuple[tuple[float, ...], ...]

    def errors(self, resultant: np.ndarray, distance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(P,) each the bearing error (radians) and distance error (metres) the model expects for estimates of
        these resultant lengths and estimated distances."""
        row = np.searchsorted(self.r_edges, np.asarray(resultant, np.float64), side="right")
        col = np.searchsorted(self.d_edges, np.asarray(distance, np.float64), side="right")
        return np.asarray(self.bearing_error)[row, col], np.asarray(self.distance_error)[row, col]

    def to_dict(self) -> dict:
        return {k: [list(x) if isinstance(x, tuple) else x for x in v] for k, v in vars(self).items()}

    @classmethod
    def from_dict(cls, data: dict) -> ErrorModel:
        return cls(
            tuple(float(x) for x in data["r_edges"]), tuple(float(x) for x in data["d_edges"]),
            tuple(tuple(float(x) for x in row) for row in data["bearing_error"]),
            tuple(tuple(float(x) for x in row) for row in data["distance_error"]),
        )  # fmt: skip


def fit_error_model(
    resultant: np.ndarray,
    distance: np.ndarray,
    bearing_error: np.ndarray,
    distance_error: np.ndarray,
    r_bins: int = 5,
    d_edges: tuple[float, ...] = (1.5, 3.0),
) -> ErrorModel:
    """The table of :data:`QUANTILE` errors over held-out pairs: resultant length in ``r_bins`` bins of equal
    count, estimated distance cut at ``d_edges`` (metres; the network's range ends at its max distance). Errors
    are absolute: bearing in radians, distance in metres. A cell of too few pairs takes its row's error."""
    resultant, distance = np.asarray(resultant, np.float64), np.asarray(distance, np.float64)
    bearing_error, distance_error = np.abs(bearing_error), np.abs(distance_error)
    if len(resultant) < r_bins * MIN_PAIRS:
        raise ValueError(f"{len(resultant)} pairs are too few to fit {r_bins} confidence bins; give more pairs")
    r_edges = tuple(float(x) for x in np.quantile(resultant, np.arange(1, r_bins) / r_bins))
    row = np.searchsorted(r_edges, resultant, side="right")
    col = np.searchsorted(d_edges, distance, side="right")
    tables = []
    for error in (bearing_error, distance_error):
        table = []
        for r in range(r_bins):
            in_row = row == r
            overall = float(np.quantile(error[in_row], QUANTILE))
            cells = [error[in_row & (col == c)] for c in range(len(d_edges) + 1)]
            table.append(tuple(float(np.quantile(x, QUANTILE)) if len(x) >= MIN_PAIRS else overall for x in cells))
        tables.append(tuple(table))
    return ErrorModel(r_edges, tuple(float(x) for x in d_edges), *tables)


def uninformed_model(max_distance: float) -> ErrorModel:
    """The model of an estimate that says nothing: every bearing a quarter turn off, every distance off by the
    network's range. What a memory uses before a fitted model is given (and the ablation without confidence:
    every estimate weighs the same)."""
    return ErrorModel((), (), ((math.pi / 2,),), ((float(max_distance),),))
