"""The store against hostile and damaged datasets: every case is one clear StoreError or validate problem.

Each test builds a small intact dataset (synthetic env, both formats, 2 shards), damages a copy the way a careless
or malicious user could, and checks that ``validate``, the readers and ``export`` name the problem instead of
crashing, reading outside the dataset, or returning altered or partial data.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest
from test_store import make_dataset  # tests/ is on sys.path (rootdir conftest, no package)

from pipeline.cli import main
from pipeline.store import RolloutDataset, StoreError, export_lerobot, validate_dataset
from pipeline.store import dataset as dataset_module
from pipeline.store import manifest as manifest_module
from pipeline.store.readers import read_record


@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> Path:
    """4 episodes in 2 shards, each stored as LeRobot and as MCAP."""
    return make_dataset(tmp_path_factory.mktemp("hostile") / "ds", episodes=4).root


@pytest.fixture
def ds_root(pristine, tmp_path) -> Path:
    root = tmp_path / "ds"
    shutil.copytree(pristine, root)
    return root


def edit_manifest(root: Path, change) -> None:
    """Replace the manifest JSON with ``change(old)``."""
    path = root / "manifest.json"
    path.write_text(json.dumps(change(json.loads(path.read_text()))))


def edit_record(fmt: str, **changes):
    """A manifest change that updates the first record of format ``fmt``; a value of ``DROP`` removes the field."""

    def change(data):
        index = next(i for i, s in enumerate(data["shards"]) if s["format"] == fmt)
        record = {k: v for k, v in {**data["shards"][index], **changes}.items() if v is not DROP}
        data["shards"][index] = record
        return data

    return change


DROP = object()


def only_problem(root: Path) -> str:
    """validate must not crash, and must report exactly one problem: returned for matching."""
    report = validate_dataset(root)
    assert not report.ok and len(report.problems) == 1, report.problems
    assert main(["validate", str(root)]) == 1
    return report.problems[0]


def first_record(data: dict[str, Any], fmt: str) -> dict[str, Any]:
    return next(s for s in data["shards"] if s["format"] == fmt)


# ------------------------------------------------------------------ paths and ids (finding 4)


@pytest.mark.parametrize("where", ["relative", "absolute"])
def test_record_path_outside_the_dataset_is_refused(ds_root, tmp_path, where):
    outside = tmp_path / "elsewhere.mcap"
    shutil.copy(next((ds_root / "shards").glob("*.mcap")), outside)  # an intact shard: its checksum matches

    edit_manifest(ds_root, edit_record("mcap", path="../elsewhere.mcap" if where == "relative" else str(outside)))
    assert "is not 'shards/" in only_problem(ds_root)
    with pytest.raises(StoreError, match="damaged"):
        list(RolloutDataset.open(ds_root).episodes())


def test_symlink_out_of_the_dataset_is_not_followed(ds_root, tmp_path):
    shard = next((ds_root / "shards").glob("*.mcap"))
    moved = tmp_path / "moved.mcap"
    shard.rename(moved)
    shard.symlink_to(moved)
    assert "leads outside" in only_problem(ds_root)
    with pytest.raises(StoreError, match="leads outside"):
        list(RolloutDataset.open(ds_root).episodes(format="mcap"))


def test_symlinked_file_inside_a_lerobot_shard_is_refused(ds_root, tmp_path):
    parquet = next((ds_root / "shards").glob("*.lerobot/data/*/*.parquet"))
    outside = tmp_path / "outside.parquet"
    parquet.rename(outside)
    parquet.symlink_to(outside)
    assert "symlink" in only_problem(ds_root)


def test_directory_where_a_file_shard_belongs_is_not_walked(ds_root):
    shard = next((ds_root / "shards").glob("*.mcap"))
    shard.unlink()
    shard.mkdir()
    (shard / "x").write_text("not a shard")
    assert "is not a file" in only_problem(ds_root)


def test_shard_id_that_walks_cannot_make_export_write_outside(ds_root, tmp_path):
    edit_manifest(ds_root, edit_record("lerobot", shard_id="../../escaped", path="shards/../../escaped.lerobot"))
    assert "not a plain name" in only_problem(ds_root)
    with pytest.raises(StoreError, match="not a plain name"):
        export_lerobot(ds_root, tmp_path / "export" / "out")
    assert not list(tmp_path.rglob("escaped*"))


# ------------------------------------------------------------------ malformed manifests (finding 5)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: [d], "holds a list"),
        (lambda d: None, "holds a NoneType"),
        (lambda d: {**d, "shards": {"a": 1}}, "'shards'"),
        (lambda d: {**d, "version": "1"}, "'version'"),
        (edit_record("mcap", episodes="2"), "episodes is '2'"),
        (edit_record("mcap", frames=None), "frames is None"),
        (edit_record("mcap", format="hdf5"), "unknown format 'hdf5'"),
        (edit_record("mcap", seed=DROP), "missing fields ['seed']"),
        (lambda d: {**d, "shards": [*d["shards"], 7]}, "is a int"),
        (lambda d: {**d, "shards": [*d["shards"], d["shards"][0]]}, "recorded twice"),
        (edit_record("lerobot", files={"../x": "0" * 64}), "file list"),
    ],
)
def test_malformed_manifest_is_one_clear_message(ds_root, change, message):
    edit_manifest(ds_root, change)
    assert message in only_problem(ds_root).replace('"', "'")
    with pytest.raises(StoreError, match="manifest.json"):
        RolloutDataset.open(ds_root)


@pytest.mark.parametrize("schema", [{"features": 3}, {}, None])
def test_bad_schema_is_one_clear_message(ds_root, schema):
    edit_manifest(ds_root, lambda d: {**d, "schema": schema})
    assert "schema" in only_problem(ds_root)


def test_manifest_that_is_not_json_is_named(ds_root):
    (ds_root / "manifest.json").write_bytes(b"\xff\xfe{")
    assert "not valid JSON" in only_problem(ds_root)


# ------------------------------------------------------------------ integrity of what is read (finding 6)


def _flip_two_bytes(path: Path) -> None:
    data = bytearray(path.read_bytes())
    for at in (len(data) // 3, len(data) // 3 + 17):
        data[at] ^= 0x5A
    path.write_bytes(bytes(data))


def test_flipped_bytes_in_mcap_fail_the_chunk_crc_even_without_checksums(ds_root):
    ds = RolloutDataset.open(ds_root)
    record = ds.shards(format="mcap")[0]
    _flip_two_bytes(ds.shard_path(record))
    with pytest.raises(StoreError, match=f"shard {record.shard_id} \\(mcap\\)"):
        list(read_record(ds_root, record, ds.schema, verify=False))
    with pytest.raises(StoreError, match="checksums"):
        list(ds.episodes(format="mcap"))


def test_missing_parquet_file_is_not_silently_fewer_episodes(ds_root):
    ds = RolloutDataset.open(ds_root)
    record = ds.shards(format="lerobot")[0]
    next(ds.shard_path(record).glob("data/*/*.parquet")).unlink()
    with pytest.raises(StoreError, match="in its metadata but not in its data"):
        list(read_record(ds_root, record, ds.schema, verify=False))
    assert record.path in only_problem(ds_root)


@pytest.mark.parametrize("fmt", ["lerobot", "mcap"])
def test_truncated_shard_raises_store_error_before_any_episode(ds_root, fmt):
    ds = RolloutDataset.open(ds_root)
    records = ds.shards(format=fmt)
    path = ds.shard_path(records[-1])
    victim = path if path.is_file() else next(path.glob("data/*/*.parquet"))
    victim.write_bytes(victim.read_bytes()[: victim.stat().st_size // 2])
    with pytest.raises(StoreError, match=records[-1].shard_id):
        list(read_record(ds_root, records[-1], ds.schema, verify=False))
    # With checksums (the default, what the learner reads through) no episode of the damaged shard comes out.
    seen = []
    with pytest.raises(StoreError, match=records[-1].shard_id):
        for ep in ds.episodes(format=fmt):
            seen.append(ep.shard)
    assert records[-1].shard_id not in {Path(s).stem for s in seen}


def test_counts_differing_from_the_manifest_are_refused(ds_root):
    frames = first_record(json.loads((ds_root / "manifest.json").read_text()), "mcap")["frames"]
    edit_manifest(ds_root, edit_record("mcap", frames=frames + 1))
    problems = validate_dataset(ds_root).problems
    assert len(problems) == 2 and f"the manifest says 2 / {frames + 1}" in problems[0], problems
    assert "formats disagree" in problems[1]


# ------------------------------------------------------------------ duplicated episodes (finding 1)


def test_duplicate_seed_indices_and_episode_ids_are_reported(ds_root):
    shards = ds_root / "shards"
    original = next(shards.glob("*.mcap"))
    shutil.copy(original, shards / "copy.mcap")

    def add_copy(data):
        record = next(s for s in data["shards"] if s["path"] == f"shards/{original.name}")
        return {**data, "shards": [*data["shards"], {**record, "shard_id": "copy", "path": "shards/copy.mcap"}]}

    edit_manifest(ds_root, add_copy)
    problems = validate_dataset(ds_root).problems
    assert any("both hold seed 0 episode indices" in p for p in problems), problems
    assert any("is stored 2 times" in p and "copy" in p for p in problems), problems


# ------------------------------------------------------------------ minor findings (finding 9)


def test_validate_on_a_file_says_it_is_a_file(ds_root):
    assert "is a file" in only_problem(ds_root / "manifest.json")


def test_full_disk_leaves_no_temporary_manifest(ds_root, monkeypatch):
    before = (ds_root / "manifest.json").read_bytes()

    def disk_full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(manifest_module.json, "dump", disk_full)
    with pytest.raises(OSError, match="No space"):
        manifest_module.save_manifest(ds_root, manifest_module.load_manifest(ds_root))
    assert (ds_root / "manifest.json").read_bytes() == before
    assert not list(ds_root.glob(".manifest.json.tmp*"))


def test_loser_of_a_creation_race_opens_the_winners_dataset(pristine, tmp_path, monkeypatch):
    """The loser checked for a manifest just before the winner wrote one: it must open it, not call it foreign."""
    root = tmp_path / "race"
    winner = make_dataset(root, episodes=1)
    calls = iter([False])
    monkeypatch.setattr(dataset_module, "is_dataset", lambda r: next(calls, True))
    loser = RolloutDataset.open_for_append(root, winner.manifest.env_id, winner.manifest.env_config, winner.schema)
    assert loser.manifest.shards == winner.manifest.shards
    calls = iter([False])
    with pytest.raises(StoreError, match="another env config"):
        RolloutDataset.open_for_append(
            root, winner.manifest.env_id, {**winner.manifest.env_config, "max_steps": 3}, winner.schema
        )


def test_episodes_without_ids_are_not_duplicates(tmp_path):
    """IceMaze episodes carry no episode id: two of them are not "the same id stored twice"."""
    from pipeline.store.validate import _check_duplicates

    ds = RolloutDataset.open(make_dataset(tmp_path / "ds", episodes=4).root)
    records = ds.shards(format="mcap")
    metas = {(r.shard_id, "mcap"): [{"seed_index": i}, {"seed_index": i + 1}] for i, r in enumerate(records)}
    assert _check_duplicates(records, metas) == []
