"""The README's table of MCAP topics is what a collect writes, for both envs (topic names and schema names).

A tiny collect of each real env writes MCAP shards; their channels, read with the plain ``mcap`` reader, must
be exactly the README's rows marked for that env (``name_0..3`` stands for ``name_0`` ... ``name_3``, and
``name_0..3/camera_info`` for ``name_0/camera_info`` ... ``name_3/camera_info``).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from mcap.reader import make_reader

from pipeline.actors.actor import ActorTask, play
from pipeline.actors.collect import _probe_schema
from pipeline.actors.envs import env_entry, resolve_env_config
from pipeline.store import RolloutDataset
from pipeline.store.manifest import config_hash

ROOT = Path(__file__).resolve().parents[1]
TINY = {
    "imagenav": {"resolution": 16, "max_steps": 3},
    "icemaze": {"max_steps": 2, "rgb_height": 8, "rgb_width": 8, "depth_height": 8, "depth_width": 8,
                "occupancy_size": 10, "lidar_channels": 4, "lidar_azimuths": 30},
}  # fmt: skip
COLUMNS = {"imagenav": 2, "icemaze": 3}  # the table's column that marks each env's topics
ROW = re.compile(r"^\s*\|\s*`([^`]+)`\s*\|\s*`([^`]+)`[^|]*\|([^|]*)\|([^|]*)\|\s*$")


def readme_topics(env: str) -> dict[str, str]:
    """Topic -> schema name of every README table row marked ``yes`` for ``env``."""
    topics = {}
    for line in (ROOT / "README.md").read_text().splitlines():
        match = ROW.match(line)
        if not match or match.group(COLUMNS[env] + 1).strip() != "yes":
            continue
        topic, schema = match.group(1), match.group(2)
        views = re.fullmatch(r"(.*_)(\d+)\.\.(\d+)(/.*)?", topic)
        span = range(int(views[2]), int(views[3]) + 1) if views else ()
        names = [f"{views[1]}{i}{views[4] or ''}" for i in span] if views else [topic]
        topics.update(dict.fromkeys(names, schema))
    return topics


def collected_topics(root: Path, env: str) -> dict[str, str]:
    """Topic -> schema name of the MCAP shard one tiny collect of ``env`` writes."""
    entry = env_entry(env)
    config = resolve_env_config(entry, TINY[env], None)
    ds = RolloutDataset.open_for_append(root, entry.gym_id, config, _probe_schema(entry, config))
    play(ActorTask(0, env, config, config_hash(config), "oracle", str(root), ("mcap",), 0, 0, 1, 1, 1))
    (record,) = ds.refresh().shards(format="mcap")
    with open(ds.shard_path(record), "rb") as f:
        summary = make_reader(f).get_summary()
    return {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}


@pytest.mark.parametrize("env", ["imagenav", "icemaze"])
def test_readme_names_the_topics_a_collect_writes(tmp_path, env):
    documented = readme_topics(env)
    assert len(documented) >= 5, "the README's MCAP topic table is missing or unparsed"
    assert documented == collected_topics(tmp_path / env, env)
