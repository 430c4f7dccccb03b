"""``navpipe eval``: play a checkpoint on held-out test episodes into an eval dataset and tabulate SR and SPL
by difficulty in the paper's Table 1 layout (markdown and JSON)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pipeline.actors.collect import CollectConfig, collect
from pipeline.learn.checkpoint import resolve_checkpoint
from pipeline.store import RolloutDataset

DIFFICULTY_ORDER = ("easy", "medium", "hard", "overall")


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


def evaluate_checkpoint(
    checkpoint: str | Path,
    out: str | Path,
    *,
    episodes: int,
    env: str = "imagenav",
    actors: int = 2,
    env_config: dict[str, Any] | None = None,
    seed: int = 0,
    split: str | None = "test",
    show_progress: bool = False,
) -> dict[str, Any]:
    """Play ``episodes`` episodes of ``split`` with the checkpoint; the same seed gives the same episodes."""
    from pipeline.learn.loop import episode_summary

    checkpoint = resolve_checkpoint(checkpoint)
    out = Path(out)
    dataset = out / "dataset"
    collect(
        CollectConfig(
            env=env,
            policy=str(checkpoint),
            episodes=episodes,
            actors=max(1, min(actors, episodes)),
            envs_per_actor=1,
            formats=("mcap",),
            out=str(dataset),
            split=split,
            seed=seed,
            episodes_per_shard=max(1, episodes),
            env_config=dict(env_config or {}),
        ),
        show_progress=show_progress,
    )
    played = list(RolloutDataset.open(dataset).episodes(fields=["action"]))
    summary = episode_summary(played)
    result = {"checkpoint": str(checkpoint), "split": split, "episodes": len(played), "summary": summary}
    (out / "results.json").write_text(json.dumps(result, indent=2))
    (out / "table.md").write_text(table1_markdown({checkpoint.parent.parent.name or str(checkpoint): summary}))
    return result
