"""``navpipe eval``: play a checkpoint on held-out test episodes into an eval dataset and tabulate SR and SPL
by difficulty in the paper's Table 1 layout (markdown and JSON)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pipeline.actors.collect import CollectConfig, collect
from pipeline.checkpoints.files import resolve_checkpoint
from pipeline.metrics import episode_summary, table1_markdown
from pipeline.store import RolloutDataset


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
