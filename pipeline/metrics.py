"""Episode metrics and results tables: SR, SPL and action statistics of stored episodes, Table 1's layout.

Shared by the training loop's logs, ``navpipe eval`` and ``navpipe report``; it needs numpy and stored episodes
only, so the report can format tables without importing the learner (torch, kornia).
"""

from __future__ import annotations

from collections import defaultdict
from typing import Any

import numpy as np

from pipeline.envs.imagenav.actions import ACTION_NAMES, MOVE_FORWARD

DIFFICULTY_ORDER = ("easy", "medium", "hard", "overall")
# Log keys of the ImageNav actions, in action-index order: actions/stop, actions/forward, ...
ACTION_LOG_NAMES = tuple(n.lower().removeprefix("move_") for n in ACTION_NAMES)


def episode_summary(episodes: list) -> dict[str, float]:
    """SR / SPL overall and by difficulty (ImageNav) or icy hallway (IceMaze), plus episode length."""
    by: dict[str, list[tuple[float, float]]] = defaultdict(list)
    steps = []
    for ep in episodes:
        success = ep.meta.get("success", ep.meta.get("termination") == "goal")
        row = (float(success), float(ep.meta.get("spl", 0.0)))
        group = ep.meta.get("difficulty", f"icy_{ep.meta['icy_hallway']}" if "icy_hallway" in ep.meta else "all")
        by[str(group)].append(row)
        by["overall"].append(row)
        steps.append(len(ep))
    out: dict[str, float] = {"episode_length": float(np.mean(steps)) if steps else 0.0}
    for name, rows in by.items():
        arr = np.asarray(rows)
        out[f"sr/{name}"], out[f"spl/{name}"] = float(arr[:, 0].mean()), float(arr[:, 1].mean())
        out[f"episodes/{name}"] = float(len(arr))
        out[f"sr_low/{name}"], out[f"sr_high/{name}"] = wilson_interval(int(arr[:, 0].sum()), len(arr))
        out[f"spl_low/{name}"], out[f"spl_high/{name}"] = mean_interval(arr[:, 1])
    if episodes and "info.geodesic_distance" in episodes[0].data:
        out.update(imagenav_action_stats(episodes))
    return out


Z95 = 1.959963984540054  # the standard normal's 97.5% quantile: two-sided 95% intervals


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a success rate (scipy's): unlike the normal approximation it stays inside
    [0, 1] and does not shrink to a point at SR 0 or 1, which small per-difficulty samples often reach."""
    if n == 0:
        return 0.0, 1.0
    from scipy.stats import binomtest, norm  # imported here: the report and the CLI import this module lightly

    ci = binomtest(int(successes), int(n)).proportion_ci(confidence_level=float(2 * norm.cdf(z) - 1), method="wilson")
    return float(ci.low), float(ci.high)


def mean_interval(values: np.ndarray, confidence: float = 0.95) -> tuple[float, float]:
    """An interval of a mean of values in [0, 1] (SPL) that stays honest for small sets: Student's t interval of
    the values with one pseudo-episode added at each end of the range, SPL 0 and SPL 1.

    A normal interval rests on the sample's spread alone, which is 0 when a few episodes agree (every SPL 0, one
    episode) and would make a point of it. The two pseudo-episodes, like the pseudo-trials of Agresti and Coull's
    interval for a proportion, floor the standard error by what a value bounded to [0, 1] could still be; t's
    quantile widens it further for few episodes. They move the centre by at most 1 / (n + 2), less than the
    half-width, so the interval always holds the mean; over 420 varied episodes its ends lie within about 0.001
    of the normal interval's. Clipped to [0, 1]."""
    from scipy.stats import t

    padded = np.concatenate([np.asarray(values, dtype=np.float64).reshape(-1), [0.0, 1.0]])
    n = len(padded)
    half = float(t.ppf((1 + confidence) / 2, n - 1)) * padded.std(ddof=1) / np.sqrt(n)
    return float(max(0.0, padded.mean() - half)), float(min(1.0, padded.mean() + half))


OUTCOMES = ("success", "stopped_too_far", "timed_out")


def episode_outcome(ep: Any) -> str:
    """How an episode ended: ``success``, ``stopped_too_far`` (it ended itself, away from the goal: ImageNav's
    STOP beyond the success distance, IceMaze's fall or other end) or ``timed_out`` (the step limit)."""
    if ep.meta.get("success", ep.meta.get("termination") == "goal"):
        return "success"
    return "timed_out" if ep.meta.get("truncated") else "stopped_too_far"


def episode_row(ep: Any) -> dict[str, Any]:
    """One row of an evaluation's per-episode table: which episode, how it ended, and how it moved."""
    row: dict[str, Any] = {
        "seed_index": ep.meta.get("seed_index"),
        "episode_id": ep.meta.get("episode_id"),
        "scene_id": ep.meta.get("scene_id"),
        "difficulty": ep.meta.get("difficulty", ep.meta.get("icy_hallway")),
        "success": episode_outcome(ep) == "success",
        "spl": float(ep.meta.get("spl", 0.0)),
        "steps": len(ep),
        "outcome": episode_outcome(ep),
    }
    if "info.collided" in ep.data:
        row["blocked_share"] = float(ep.next_info("collided").astype(bool).mean())
    if "info.geodesic_distance" in ep.data:
        row["start_distance"] = float(
            ep.meta.get("geodesic_start_distance", ep.data["info.geodesic_distance"].reshape(-1)[0])
        )
        row["final_distance"] = float(ep.next_info("geodesic_distance").reshape(-1)[-1])
    return row


def imagenav_action_stats(episodes: list) -> dict[str, float]:
    """How the policy acts, which moves before SR does: the share of each action, the share of forward steps
    that hit a wall, and the mean geodesic change per forward step (-0.25 m: always straight at the goal)."""
    actions = np.concatenate([ep.data["action"].reshape(-1) for ep in episodes]).astype(int)
    change = np.concatenate(
        [(ep.next_info("geodesic_distance") - ep.data["info.geodesic_distance"]).reshape(-1) for ep in episodes]
    )
    collided = np.concatenate([ep.next_info("collided").reshape(-1) for ep in episodes]).astype(bool)
    out = {f"actions/{name}": float(np.mean(actions == k)) for k, name in enumerate(ACTION_LOG_NAMES)}
    forward = actions == MOVE_FORWARD
    if forward.any():
        out["forward/collided"] = float(collided[forward].mean())
        out["forward/geodesic_change"] = float(change[forward].mean())
    return out


def result_groups(rows: dict[str, dict[str, float]]) -> tuple[str, ...]:
    """The columns a results table needs: the paper's difficulties for ImageNav, else every group the summaries
    hold (IceMaze: ``icy_left``, ``icy_right``), then overall."""
    found = {key.split("/", 1)[1] for s in rows.values() for key in s if key.startswith("sr/")}
    if found & set(DIFFICULTY_ORDER[:-1]) or not found - {"overall"}:
        return DIFFICULTY_ORDER
    return (*sorted(found - {"overall"}), "overall")


def _cell(summary: dict[str, float], metric: str, group: str) -> str:
    """``0.81 (0.72-0.88)``: the value and its 95% interval where the summary has one; ``-`` where it has none."""
    value = summary.get(f"{metric}/{group}")
    if value is None:
        return "-"
    low, high = summary.get(f"{metric}_low/{group}"), summary.get(f"{metric}_high/{group}")
    return f"{value:.2f}" if low is None or high is None else f"{value:.2f} ({low:.2f}-{high:.2f})"


def table1_markdown(rows: dict[str, dict[str, float]]) -> str:
    """Rows of {"sr/easy": .., "spl/easy": ..} as the paper's Table 1: SR and SPL per difficulty, then overall
    (IceMaze summaries get a column pair per icy hallway instead), each with its 95% interval where the summary
    holds one (``sr_low/easy``, ``sr_high/easy``: :func:`episode_summary`)."""
    groups = result_groups(rows)
    header = "| run | " + " | ".join(f"{d.upper()} SR | {d.upper()} SPL" for d in groups) + " |"
    lines = [header, "|---|" + "---|---|" * len(groups)]
    for name, s in rows.items():
        cells = []
        for d in groups:
            cells += [_cell(s, "sr", d), _cell(s, "spl", d)]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
