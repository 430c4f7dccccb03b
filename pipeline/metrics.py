"""Episode metrics and results tables: SR, SPL and action statistics of stored episodes, Table 1's layout.

Shared by the training loop's logs, ``navpipe eval`` and ``navpipe report``; it needs numpy and stored episodes
only, so the report can format tables without importing the learner (torch, kornia).
"""

from __future__ import annotations

from collections import defaultdict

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
    if episodes and "info.geodesic_distance" in episodes[0].data:
        out.update(imagenav_action_stats(episodes))
    return out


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


def table1_markdown(rows: dict[str, dict[str, float]]) -> str:
    """Rows of {"sr/easy": .., "spl/easy": ..} as the paper's Table 1: SR and SPL per difficulty, then overall
    (IceMaze summaries get a column pair per icy hallway instead)."""
    groups = result_groups(rows)
    header = "| run | " + " | ".join(f"{d.upper()} SR | {d.upper()} SPL" for d in groups) + " |"
    lines = [header, "|---|" + "---|---|" * len(groups)]
    for name, s in rows.items():
        cells = []
        for d in groups:
            sr, spl = s.get(f"sr/{d}"), s.get(f"spl/{d}")
            cells.append("-" if sr is None else f"{sr:.2f}")
            cells.append("-" if spl is None else f"{spl:.2f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
