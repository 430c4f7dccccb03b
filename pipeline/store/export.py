"""Merge a dataset's shards into one LeRobot v3 dataset to share, with a Hugging Face dataset card.

Merging is lerobot's own ``aggregate_datasets``, so the result is exactly what lerobot would produce from the
same shards. Shards that exist only as MCAP, and every shard of a ``video`` export, are first rewritten as
LeRobot shards through our LeRobot writer. The export's repo id is the user's (``OWNER/NAME``) when they mean to
push it; without one it is ``local/<dataset name>``, which names no one's account on the Hub.
The per-episode metadata (``meta/navpipe_episodes.jsonl``) is concatenated with the episode indices the
aggregation assigned. The export is built in a temporary folder next to ``out`` and renamed at the end, so an
interrupted export leaves no half dataset under ``out``. ``out`` may not lie inside a dataset, whose ``shards/``
the store owns (validate calls a stranger there a leftover and the next collect deletes it).
"""

from __future__ import annotations

import dataclasses
import errno
import json
import re
import shutil
import tempfile
from pathlib import Path

import yaml

from pipeline.config import ConfigError
from pipeline.store.dataset import RolloutDataset
from pipeline.store.lerobot_writer import EPISODES_JSONL, LeRobotShardWriter
from pipeline.store.manifest import ShardRecord, StoreError, is_dataset
from pipeline.store.readers import read_record, verified_shard

LICENSE = "apache-2.0"
LOCAL_OWNER = "local"  # the owner of the default repo id: an export for this machine, not for the Hub
# The Hub's repo id rules: owner and name of letters, digits, '-', '_', '.' (huggingface_hub checks the rest).
REPO_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*/[A-Za-z0-9][A-Za-z0-9._-]*")


def check_repo_id(repo_id: str) -> str:
    """``repo_id`` when it is one the Hub accepts as OWNER/NAME, so a push later does not fail on it."""
    from huggingface_hub.utils import HFValidationError, validate_repo_id

    valid = REPO_ID.fullmatch(repo_id) is not None
    try:
        validate_repo_id(repo_id)
    except HFValidationError:
        valid = False
    if not valid:
        raise ConfigError(
            f"repo id {repo_id!r} is not a Hugging Face repo id; give OWNER/NAME, your user or organisation and "
            "the dataset's name (letters, digits, '-', '_', '.'; no '--' or '..'; at most 96 characters)"
        )
    return repo_id


# lerobot's default video codec, SVT-AV1, kills the process (SIGFPE) on frames narrower than about 26 pixels;
# 32x32 and up encode (checked down to 32 wide, 16 high).
MIN_VIDEO_SIDE = 32


def _check_video_size(ds: RolloutDataset) -> None:
    """Refuse, before anything is written, camera images too small for lerobot's video encoder."""
    small = [
        f"{f.name} {f.shape[1]}x{f.shape[0]}" for f in ds.schema.of_kind("image") if min(f.shape[:2]) < MIN_VIDEO_SIDE
    ]
    if small:
        raise ConfigError(
            f"--video needs camera images of at least {MIN_VIDEO_SIDE}x{MIN_VIDEO_SIDE} pixels (lerobot's default "
            f"codec crashes on smaller ones); {small[0]} is smaller: export without --video (lossless PNG)"
        )


def _convert(ds: RolloutDataset, record: ShardRecord, out: Path) -> Path:
    """Rewrite one committed shard as a LeRobot shard at ``out`` through our writer."""
    writer = LeRobotShardWriter(out, ds.schema, repo_id=f"{LOCAL_OWNER}/{record.shard_id}")
    for episode in read_record(ds.root, record, ds.schema, verify=False):
        writer.add_episode(episode)
    writer.close()
    return out


def _with_names(path: Path, features: dict, view: Path) -> Path:
    """``path`` itself when its info.json names every dimension as ``features`` does, else a view of it at
    ``view`` (links to its files and an info.json with those names). lerobot merges only shards whose features
    are equal, and a shard collected before the names were filled in declares none."""
    info = json.loads((path / "meta" / "info.json").read_text())
    renamed = {
        key: {**spec, "names": features[key]["names"]} if key in features else spec
        for key, spec in info["features"].items()
    }
    if renamed == info["features"]:
        return path
    (view / "meta").mkdir(parents=True)
    for entry in path.iterdir():
        if entry.name != "meta":
            (view / entry.name).symlink_to(entry.resolve())
    for entry in (path / "meta").iterdir():
        if entry.name != "info.json":
            (view / "meta" / entry.name).symlink_to(entry.resolve())
    (view / "meta" / "info.json").write_text(json.dumps({**info, "features": renamed}, indent=4))
    return view


def _encoded_as_now(path: Path, features: dict) -> bool:
    """Whether a stored LeRobot shard holds every field in the dtype and shape our writer gives it now; one
    written before depth fields were depth-map images holds float arrays, and lerobot merges only equal
    features."""
    stored = json.loads((path / "meta" / "info.json").read_text())["features"]
    return all(
        key in stored and (stored[key]["dtype"], list(stored[key]["shape"])) == (spec["dtype"], list(spec["shape"]))
        for key, spec in features.items()
    )


def _lerobot_sources(ds: RolloutDataset, records: list[ShardRecord], scratch: Path) -> list[tuple[ShardRecord, Path]]:
    """A LeRobot folder per shard id: the stored one (or a view naming its dimensions), or one our writer makes
    from the MCAP shard or from a LeRobot shard written in an earlier encoding."""
    features = ds.schema.lerobot_features()
    sources = []
    for record in records:
        path = verified_shard(ds.root, record)
        if record.format != "lerobot" or not _encoded_as_now(path, features):
            path = _convert(ds, record, scratch / "converted" / f"{record.shard_id}.lerobot")
        else:
            path = _with_names(path, features, scratch / "views" / f"{record.shard_id}.lerobot")
        sources.append((record, path))
    return sources


def _has_arrays_2d(ds: RolloutDataset) -> bool:
    """Whether a field stored as an array is 2-D or more (IceMaze's occupancy). ``datasets`` reads such a
    column into pandas as its ``PandasArrayExtensionDtype``, which declares ``_metadata`` a string, not a
    tuple, so lerobot's ``pd.concat`` of two shards' frames raises ``AttributeError: ... no attribute 'v'``."""
    return any(len(f.shape) >= 2 for f in ds.schema.features if f.kind not in ("image", "depth"))


def _aggregates(ds: RolloutDataset, video: bool) -> bool:
    """Whether the export merges the stored shards with lerobot's ``aggregate_datasets`` (PNG exports), or
    writes every episode again into one dataset through our writer (video exports, which re-encode the cameras
    anyway). Without image columns lerobot's aggregation writes 2-D array columns through plain pandas, which
    pyarrow refuses (``ArrowTypeError: Did not pass numpy.dtype object``), so such a dataset is rewritten too."""
    return not video and (bool(ds.schema.of_kind("image")) or not _has_arrays_2d(ds))


def _rewrite(ds: RolloutDataset, records: list[ShardRecord], out: Path, repo_id: str, video: bool) -> None:
    """Every committed episode, in shard order, into one LeRobot dataset at ``out`` through our writer; each
    episode's metadata names the shard it came from, as an aggregated export's do."""
    writer = LeRobotShardWriter(out, ds.schema, repo_id=repo_id, video=video)
    for record in records:
        for episode in read_record(ds.root, record, ds.schema):
            writer.add_episode(dataclasses.replace(episode, meta={**episode.meta, "shard": record.shard_id}))
    writer.close()


def _merge_episode_meta(sources: list[tuple[ShardRecord, Path]], out: Path) -> None:
    """Concatenate per-shard episode metadata in aggregation order, renumbering ``episode_index``."""
    lines, offset = [], 0
    for record, path in sources:
        metas = [json.loads(line) for line in (path / EPISODES_JSONL).read_text().splitlines() if line.strip()]
        for meta in metas:
            meta.update(episode_index=offset + int(meta["episode_index"]), shard=record.shard_id)
            lines.append(json.dumps(meta, sort_keys=True))
        offset += len(metas)
    (out / EPISODES_JSONL).write_text("\n".join(lines) + "\n")


def is_local(repo_id: str) -> bool:
    """Whether ``repo_id`` is the default one, made for this machine rather than for the Hub."""
    return repo_id.split("/")[0] == LOCAL_OWNER


def _loading(repo_id: str) -> str:
    """The card's line on loading the export: from its folder, and from the Hub once pushed there."""
    local = f"`LeRobotDataset({repo_id!r}, root=<this folder>)`"
    if is_local(repo_id):
        return (
            f"Load it with {local}. Its repo id names no Hub account: to share it, export again with "
            "`navpipe export ... --repo-id OWNER/NAME` and push that folder."
        )
    return f"Load it with {local}, or from the Hub once pushed with `LeRobotDataset({repo_id!r})`."


def _card_text(ds: RolloutDataset, repo_id: str, records: list[ShardRecord], video: bool, merged: bool) -> str:
    m = ds.manifest
    policies = sorted({f"{r.policy} (version {r.policy_version})" for r in records})
    splits = sorted({r.split for r in records})
    seeds = sorted({r.seed for r in records})
    how = "with lerobot's `aggregate_datasets`" if merged else "rewritten into one dataset by navpipe's writer"
    fields = "\n".join(f"- `{f.name}`: {f.dtype} {list(f.shape)}" for f in ds.schema.features)
    cameras = "video, lerobot's default codec (lossy)" if video else "PNG images (lossless)"
    return (
        f"Rollouts of the `{m.env_id}` environment collected with navpipe (`navpipe collect`), exported with "
        f"`navpipe export`.\n\n"
        f"- **Repo id:** `{repo_id}`\n"
        f"- **Episodes / frames:** {sum(r.episodes for r in records)} / {sum(r.frames for r in records)}\n"
        f"- **Shards merged:** {len(records)} ({how})\n"
        f"- **Camera streams:** {cameras}\n"
        f"- **Behaviour policies:** {', '.join(policies)}\n"
        f"- **Splits:** {', '.join(splits)}; **collection seeds:** {', '.join(map(str, seeds))}\n"
        f"- **Per-episode metadata** (scene, split, difficulty, start/goal pose, seeds, outcome): "
        f"`{EPISODES_JSONL}`, keyed by `episode_index`.\n\n"
        f"{_loading(repo_id)} Frame `t` holds the observation the policy acted on and the outcome of its action "
        f"under `next.*`; the goal panorama is the same in every frame of an episode.\n\n"
        f"Env config:\n\n```yaml\n{yaml.safe_dump(m.env_config, sort_keys=True)}```\n\n"
        f"Fields:\n\n{fields}\n"
    )


def _enclosing_dataset(out: Path) -> Path | None:
    """The dataset folder ``out`` would lie in (itself included), if any."""
    for folder in [out, *out.parents]:
        if is_dataset(folder):
            return folder
    return None


def _check_target(out: Path) -> None:
    """Refuse, before anything is written, an ``out`` that cannot become a new export of its own."""
    if out.exists() or out.is_symlink():
        raise StoreError(f"{out} already exists; export into a new folder")
    inside = _enclosing_dataset(out.resolve())
    if inside is not None:
        raise StoreError(
            f"{out} lies inside the dataset {inside}, whose folders the store owns (a later collect would delete "
            "the export); export to a folder outside any dataset"
        )
    parent = next((p for p in out.parents if p.exists()), None)
    if parent is not None and not parent.is_dir():
        raise StoreError(f"{parent} is a file, so {out} cannot be created in it; export to a folder path")


def _write_error(out: Path, exc: OSError) -> StoreError:
    """An OSError of the export's writes as one line naming the problem and the fix."""
    fix = {
        errno.ENOSPC: "free space on that disk or export to another one",
        errno.EDQUOT: "free space on that disk or export to another one",
        errno.EACCES: "export to a folder you may write",
        errno.EPERM: "export to a folder you may write",
        errno.EROFS: "export to a folder on a writable disk",
        errno.ENAMETOOLONG: "pick a shorter export path",
    }.get(exc.errno, "check the export path and rerun")
    where = f" ({exc.filename})" if exc.filename else ""
    return StoreError(f"cannot write the export {out}: {exc.strerror or exc}{where}; {fix} (nothing was exported)")


def exported_counts(out: str | Path) -> dict[str, int]:
    """Episodes and frames an export holds (its own LeRobot info.json, not the source's count, which a
    collect may have grown during the export)."""
    info = json.loads((Path(out) / "meta" / "info.json").read_text())
    return {"episodes": int(info["total_episodes"]), "frames": int(info["total_frames"])}


def export_lerobot(root: str | Path, out: str | Path, repo_id: str | None = None, video: bool = False) -> Path:
    """Write ``out``: one LeRobot v3 dataset holding every committed episode of ``root``, plus README.md.

    ``repo_id`` is the Hub repo the user will push ``out`` to (default ``local/<name>``); ``video`` stores the
    camera streams as lerobot's video features instead of lossless PNG images."""
    repo_id = check_repo_id(repo_id) if repo_id is not None else f"{LOCAL_OWNER}/{Path(root).resolve().name}"
    ds = RolloutDataset.open(root)
    out = Path(out)
    if not ds.shards():
        raise StoreError(f"{root} has no committed shards to export; collect some first")
    if video:
        _check_video_size(ds)
    try:
        _check_target(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        # A short prefix: the scratch folder's name must stay within NAME_MAX however long out's name is.
        scratch = Path(tempfile.mkdtemp(prefix=f".{out.name[:64]}.export-", dir=out.parent))
    except OSError as exc:
        raise _write_error(out, exc) from None
    try:
        _build_export(ds, scratch, out, repo_id, video)
    except OSError as exc:
        raise _write_error(out, exc) from None
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return out


def _build_export(ds: RolloutDataset, scratch: Path, out: Path, repo_id: str, video: bool) -> None:
    """Merge (or rewrite, :func:`_aggregates`) ``ds``'s shards into ``scratch`` and rename the result to ``out``."""
    from lerobot.datasets.aggregate import aggregate_datasets
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.utils import create_lerobot_dataset_card

    staged, records = scratch / "dataset", ds.shards()  # the shards committed now; a collect may add more
    merged = _aggregates(ds, video)
    if merged:
        sources = _lerobot_sources(ds, records, scratch)
        aggregate_datasets(
            repo_ids=[f"{LOCAL_OWNER}/{r.shard_id}" for r, _ in sources],
            aggr_repo_id=repo_id,
            roots=[p for _, p in sources],
            aggr_root=staged,
            # lerobot's pd.concat cannot append 2-D array columns (_has_arrays_2d): one data file per shard
            concatenate_data=not _has_arrays_2d(ds),
        )
        _merge_episode_meta(sources, staged)
    else:
        _rewrite(ds, records, staged, repo_id, video)
    info = LeRobotDatasetMetadata(repo_id, root=staged).info
    card = create_lerobot_dataset_card(
        tags=["navpipe", "navigation", ds.manifest.env_id.split("/")[-1]],
        dataset_info=info,
        license=LICENSE,
        repo_id=None if is_local(repo_id) else repo_id,  # the card's Hub viewer link, for a pushed export only
        dataset_description=_card_text(ds, repo_id, records, video, merged),
    )
    card.save(str(staged / "README.md"))
    staged.rename(out)
