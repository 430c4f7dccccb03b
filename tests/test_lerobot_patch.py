"""The one patch of lerobot (``pipeline/store/lerobot_writer.py:batched_image_embedding``) is pinned.

It must still replace the function lerobot's ``save_episode`` calls, give the same table as lerobot's own
``embed_images``, and never outlive the ``save_episode`` call it wraps. Fails when a lerobot upgrade moves or
renames ``embed_images``, so the patch cannot silently turn into a no-op or a leak.
"""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.actors.collect import _probe_schema
from pipeline.actors.envs import env_entry, resolve_env_config
from pipeline.store import lerobot_writer
from pipeline.store.episode import Episode
from pipeline.store.lerobot_writer import (
    PATCHED_NAME,
    LeRobotShardWriter,
    batched_image_embedding,
    embed_images_batched,
    write_png,
)

dataset_writer = pytest.importorskip(lerobot_writer.PATCHED_MODULE)


def lerobots_own():
    from lerobot.datasets import io_utils

    return io_utils.embed_images


def test_the_patched_name_is_what_save_episode_calls():
    """``dataset_writer.embed_images`` is lerobot's function, looked up as a module global when an episode is saved."""
    assert getattr(dataset_writer, PATCHED_NAME) is lerobots_own()
    save_data = dataset_writer.DatasetWriter._save_episode_data
    assert save_data.__globals__ is vars(dataset_writer)
    assert PATCHED_NAME in save_data.__code__.co_names


def test_the_patch_lasts_exactly_the_block():
    with batched_image_embedding():
        assert getattr(dataset_writer, PATCHED_NAME) is embed_images_batched
    assert getattr(dataset_writer, PATCHED_NAME) is lerobots_own()
    with pytest.raises(KeyError), batched_image_embedding():
        raise KeyError("a failing save_episode")
    assert getattr(dataset_writer, PATCHED_NAME) is lerobots_own()


def test_a_missing_target_is_an_error_not_a_silent_patch(monkeypatch):
    monkeypatch.delattr(dataset_writer, PATCHED_NAME)
    with pytest.raises(RuntimeError, match="batched_image_embedding"), batched_image_embedding():
        pass
    assert not hasattr(dataset_writer, PATCHED_NAME)


def test_batched_embedding_gives_lerobots_table(tmp_path):
    import datasets

    rng = np.random.default_rng(0)
    paths = [write_png(tmp_path / f"{i}.png", rng.integers(0, 256, (8, 8, 3), dtype=np.uint8)) for i in range(5)]
    features = datasets.Features({"img": datasets.Image(), "x": datasets.Value("float32")})
    ds = datasets.Dataset.from_dict({"img": paths, "x": np.arange(5, dtype=np.float32)}, features=features)
    ours, theirs = embed_images_batched(ds), lerobots_own()(ds)
    assert ours.format == theirs.format
    assert ours.data.table.equals(theirs.data.table)
    with open(paths[0], "rb") as f:
        assert ours.data.table.column("img")[0].as_py()["bytes"] == f.read()  # embedded, not a path


def test_the_writer_uses_the_patch_and_leaves_lerobot_as_it_was(tmp_path, monkeypatch):
    entry = env_entry("synthetic")
    schema = _probe_schema(entry, resolve_env_config(entry, {"resolution": 16, "max_steps": 5}, None))
    steps = 3
    data = {f.name: np.zeros((steps, *f.shape), dtype=f.dtype) for f in schema.features}
    calls = []

    def counting(dataset):
        calls.append(len(dataset))
        assert getattr(dataset_writer, PATCHED_NAME) is counting  # called through lerobot, inside the block
        return embed_images_batched(dataset)

    monkeypatch.setattr(lerobot_writer, "embed_images_batched", counting)
    writer = LeRobotShardWriter(tmp_path / "shard", schema, repo_id="navpipe/patch-test")
    writer.add_episode(Episode(data=data, meta={"episode_id": "e0", "steps": steps}))
    assert calls == [steps]
    assert getattr(dataset_writer, PATCHED_NAME) is lerobots_own()
    writer.close()
    assert getattr(dataset_writer, PATCHED_NAME) is lerobots_own()
