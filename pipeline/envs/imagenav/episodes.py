"""ImageNav episodes: a start and a goal whose geodesic distance falls in a difficulty bin (paper section 5.1).

Training episodes are drawn on the fly from a seed. Evaluation episode sets are generated once and written to a
versioned JSON file (like habitat's episode datasets), so test episodes are identical on every machine.
"""

from __future__ import annotations

import gzip
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from pipeline.envs.imagenav.apartment import GENERATOR_VERSION
from pipeline.envs.imagenav.geodesic import GeodesicField

# Geodesic start distance bins in metres (paper section 5.1: EASY 1.5-3, MEDIUM 3-5, HARD 5-10).
DIFFICULTIES: dict[str, tuple[float, float]] = {"easy": (1.5, 3.0), "medium": (3.0, 5.0), "hard": (5.0, 10.0)}
EPISODE_SET_FORMAT = "navpipe-imagenav-episodes-v1"


@dataclass(frozen=True)
class EpisodeSpec:
    """Everything needed to replay an episode exactly: scene, poses, difficulty and seeds."""

    episode_id: str
    scene_id: int
    split: str
    difficulty: str
    start: tuple[float, float, float]  # x, y, yaw (radians)
    goal: tuple[float, float, float]  # goal panorama pose; its yaw is random, the task ignores it
    geodesic_distance: float
    seed: int

    @classmethod
    def from_dict(cls, data: dict) -> EpisodeSpec:
        return cls(**{**data, "start": tuple(data["start"]), "goal": tuple(data["goal"])})


def difficulty_of(distance: float) -> str:
    """The paper's bin of a geodesic start distance; ``"near"`` below EASY's 1.5 m."""
    for name, (lo, hi) in DIFFICULTIES.items():
        if lo <= distance <= hi:
            return name
    return "near" if distance < DIFFICULTIES["easy"][0] else "hard"


class NoEpisodeError(RuntimeError):
    """A scene has no start/goal pair in the requested bin (e.g. HARD in a tiny apartment)."""


def sample_episode(
    navigable: np.ndarray,
    cell_size: float,
    rng: np.random.Generator,
    difficulty: str,
    *,
    episode_id: str,
    scene_id: int,
    split: str,
    seed: int,
    max_tries: int = 40,
    band: tuple[float, float] | None = None,
) -> tuple[EpisodeSpec, GeodesicField]:
    """Draw a goal, march its field once, then draw a start in the difficulty's distance band.

    ``band`` replaces the difficulty's band (a training distribution of start distances); such episodes are
    labelled with the difficulty bin their distance falls in, or ``"near"`` below EASY, so SR by difficulty
    still means what the paper's bins mean.
    """
    lo, hi = band if band is not None else DIFFICULTIES[difficulty]
    rows, cols = np.nonzero(navigable)
    if rows.size == 0:
        raise NoEpisodeError(f"scene {scene_id} has no navigable cells")
    for _ in range(max_tries):
        k = int(rng.integers(rows.size))
        goal_xy = ((cols[k] + 0.5) * cell_size, (rows[k] + 0.5) * cell_size)
        field = GeodesicField(navigable, goal_xy, cell_size)
        band_rows, band_cols = np.nonzero((field.distance >= lo) & (field.distance <= hi))
        if band_rows.size == 0:
            continue
        j = int(rng.integers(band_rows.size))
        start_xy = ((band_cols[j] + 0.5) * cell_size, (band_rows[j] + 0.5) * cell_size)
        start = (
            round(float(start_xy[0]), 4),
            round(float(start_xy[1]), 4),
            round(float(rng.uniform(-math.pi, math.pi)), 6),
        )
        goal = (
            round(float(goal_xy[0]), 4),
            round(float(goal_xy[1]), 4),
            round(float(rng.uniform(-math.pi, math.pi)), 6),
        )
        distance = round(field(start[0], start[1]), 4)
        episode = EpisodeSpec(
            episode_id=episode_id,
            scene_id=scene_id,
            split=split,
            difficulty=difficulty if band is None else difficulty_of(distance),
            start=start,
            goal=goal,
            geodesic_distance=distance,
            seed=seed,
        )
        return episode, field
    raise NoEpisodeError(f"scene {scene_id}: no {difficulty} start/goal pair ({lo}-{hi} m) in {max_tries} tries")


def write_episode_set(path: str | Path, episodes: list[EpisodeSpec], meta: dict) -> Path:
    """Write an episode set (gzipped JSON when the name ends in .gz) with its format and generator version."""
    path = Path(path)
    payload = {
        "format": EPISODE_SET_FORMAT,
        "generator_version": GENERATOR_VERSION,
        **meta,
        "episodes": [asdict(e) for e in episodes],
    }
    blob = json.dumps(payload, indent=None, separators=(",", ":")).encode()
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(gzip.compress(blob, mtime=0) if path.suffix == ".gz" else blob)
    return path


def read_episode_set(path: str | Path) -> tuple[list[EpisodeSpec], dict]:
    """Read an episode set, refusing one written by another generator version (its scenes would differ)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"episode set {path} does not exist; generate it with `navpipe episodes`")
    raw = path.read_bytes()
    data = json.loads(gzip.decompress(raw) if path.suffix == ".gz" else raw)
    if data.get("format") != EPISODE_SET_FORMAT:
        raise ValueError(f"{path} is not a navpipe ImageNav episode set (format {data.get('format')!r})")
    if data.get("generator_version") != GENERATOR_VERSION:
        raise ValueError(
            f"{path} was generated by {data.get('generator_version')!r} but this code builds scenes with "
            f"{GENERATOR_VERSION!r}; regenerate it with `navpipe episodes`"
        )
    episodes = [EpisodeSpec.from_dict(e) for e in data.pop("episodes")]
    return episodes, data
