"""Stored episodes drawn as the paper's Figure 6: which to show, loading them with poses and panoramas, and the
top-down map of one episode with the observations along its path."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.envs.imagenav.config import make_config
from pipeline.envs.imagenav.env import load_apartment
from pipeline.envs.imagenav.topdown import plot_topdown
from pipeline.report.backend import pyplot
from pipeline.store import RolloutDataset

PANORAMA_FIELDS = tuple(f"observation.images.rgb_{k}" for k in range(4))
GOAL_FIELDS = tuple(f"observation.images.goal_{k}" for k in range(4))


def pick_sample_episodes(dataset: str | Path, count: int = 2, **filters: Any) -> list[str]:
    """Episode ids to show: the longest success and the longest failure when both exist (the paper's Figure 6
    shows one of each), else the longest episodes. Only metadata and poses are decoded for the choice;
    ``filters`` are those of ``RolloutDataset.shards`` (e.g. ``policy_version``)."""

    metas = [ep.meta for ep in RolloutDataset.open(dataset).episodes(fields=["observation.state"], **filters)]
    by_length = sorted(metas, key=lambda m: -int(m.get("steps", 0)))
    wins = [m for m in by_length if m.get("success")]
    losses = [m for m in by_length if not m.get("success")]
    chosen = ([wins[0]] if wins else []) + ([losses[0]] if losses else [])
    for m in by_length:
        if len(chosen) >= count:
            break
        if m not in chosen:
            chosen.append(m)
    return [str(m["episode_id"]) for m in chosen[:count]]


def load_episodes(dataset: str | Path, episode_ids: list[str], **filters: Any) -> list:
    """The named episodes with poses and panoramas, in the order asked for."""

    fields = ["observation.state", *PANORAMA_FIELDS, *GOAL_FIELDS]
    wanted = set(episode_ids)
    found = {
        str(ep.meta["episode_id"]): ep
        for ep in RolloutDataset.open(dataset).episodes(fields=fields, **filters)
        if str(ep.meta["episode_id"]) in wanted
    }
    return [found[e] for e in episode_ids if e in found]


def episode_path(episode) -> np.ndarray:
    """(T + 1, 3) poses: the pose before every action, then the final pose."""
    poses = np.asarray(episode.data["observation.state"], dtype=float)
    final = (episode.meta.get("final_info") or {}).get("pose")
    return np.concatenate([poses, np.asarray(final, float).reshape(1, 3)]) if final is not None else poses


def panorama_steps(steps: int, count: int = 4) -> list[int]:
    """Evenly spaced frame indices from the first to the last observation."""
    return sorted({int(round(t)) for t in np.linspace(0, max(steps - 1, 0), count)})


def plot_episode_figure6(episode, env_config: dict[str, Any], path: str | Path | None = None, frames: int = 4):
    """Figure 6 layout for one ImageNav episode: the top-down map with the path, start, goal and the places the
    shown observations were taken (numbered) on the left; the goal panorama and the observations on the right."""
    plt = pyplot()
    set_fields = ("episode_set", "goal_swap", "episode_subset")  # the scenes and layout alone: no set to read
    cfg = make_config({k: v for k, v in env_config.items() if k not in set_fields})
    apartment = load_apartment(cfg.scene_seed, int(episode.meta["scene_id"]), cfg.layout)
    poses = episode_path(episode)
    steps = panorama_steps(len(episode), frames)
    meta = episode.meta
    rows = [("goal", np.stack([episode.data[f][0] for f in GOAL_FIELDS]))]
    rows += [(f"t={t}", np.stack([episode.data[f][t] for f in PANORAMA_FIELDS])) for t in steps]
    fig = plt.figure(figsize=(11, max(4.8, 1.3 * len(rows) + 0.6)))
    grid = fig.add_gridspec(len(rows), 2, width_ratios=[1.0, 1.15], wspace=0.35, hspace=0.25)
    ax = fig.add_subplot(grid[:, 0])
    outcome = "success" if meta.get("success") else "failure"
    title = (
        f"{meta['episode_id']} ({meta.get('difficulty', '?')}): {outcome}, SPL {meta.get('spl', 0):.2f}\n"
        f"{len(episode)} steps, start {meta.get('geodesic_start_distance', float('nan')):.2f} m away, path "
        f"{meta.get('path_length', 0):.2f} m, stopped {meta.get('geodesic_distance', float('nan')):.2f} m away"
    )
    plot_topdown(ax, apartment, poses[:, :2], start=meta.get("start_pose"), goal=meta.get("goal_pose"), title=title)
    rooms = ax.get_legend()  # plot_topdown's legend of room types; keep it beside the one of the markers
    ax.legend(loc="upper left", bbox_to_anchor=(0.0, -0.01), ncol=3, fontsize=7, frameon=False)
    if rooms is not None:
        ax.add_artist(rooms)
    for t in steps:
        ax.plot(*poses[t, :2], "s", color="navy", ms=4)
        ax.annotate(f"t={t}", poses[t, :2], xytext=(5, -10), textcoords="offset points", fontsize=7, color="navy")
    for k, (label, pano) in enumerate(rows):
        sub = fig.add_subplot(grid[k, 1])
        sub.imshow(np.concatenate(list(pano), axis=1))
        sub.set_xticks([])
        sub.set_yticks([])
        sub.set_ylabel(label, rotation=0, ha="right", va="center", fontsize=9)
    if path is not None:
        fig.savefig(path, dpi=100, bbox_inches="tight")
    return fig
