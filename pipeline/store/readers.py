"""Read one shard, in either format, as a stream of complete :class:`Episode` objects.

Both readers hold one episode at a time (bounded memory) and give identical arrays for the same episodes: that
is the round-trip contract the tests check. They read the files directly (pyarrow for LeRobot's parquet,
``mcap``'s seeking reader for MCAP) rather than going frame by frame through ``LeRobotDataset.__getitem__``
(~640 frames/s here), because the learner needs whole episodes at thousands of frames per second.
A constant field (the goal panorama) is decoded once per episode and returned as a broadcast view.
"""

from __future__ import annotations

import json
from collections.abc import Collection, Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from foxglove_schemas_protobuf.Grid_pb2 import Grid
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from mcap.reader import make_reader

from pipeline.store.episode import Episode
from pipeline.store.lerobot_writer import EPISODES_JSONL
from pipeline.store.manifest import ShardRecord, StoreError, checksums, shard_location
from pipeline.store.mcap_writer import EPISODE_TOPIC, STEP_TOPIC
from pipeline.store.schema import Feature, Schema


def _wanted(schema: Schema, fields: Collection[str] | None) -> list[Feature]:
    if fields is None:
        return list(schema.features)
    unknown = sorted(set(fields) - set(schema.names))
    if unknown:
        raise StoreError(f"unknown field(s) {unknown}; this dataset has {schema.names}")
    return [f for f in schema.features if f.name in fields]


def decode_png(data: bytes) -> np.ndarray:
    """RGB uint8 array of a PNG (OpenCV decodes to BGR; converted back)."""
    bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise StoreError("a stored PNG image does not decode; the shard is damaged (run `navpipe validate`)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


# ---------------------------------------------------------------- LeRobot


def _column_to_numpy(column: pa.ChunkedArray, feature: Feature) -> np.ndarray:
    """Fixed-shape numeric column (Value, Sequence, ArrayND) to a ``(rows, *shape)`` array."""
    array = column.combine_chunks()
    while pa.types.is_list(array.type) or pa.types.is_fixed_size_list(array.type) or pa.types.is_large_list(array.type):
        array = array.flatten()
    if isinstance(array, pa.ExtensionArray):
        array = array.storage
        while pa.types.is_list(array.type) or pa.types.is_fixed_size_list(array.type):
            array = array.flatten()
    values = array.to_numpy(zero_copy_only=False).astype(feature.dtype, copy=False)
    return values.reshape(len(column), *feature.shape)


def _images(column: pa.ChunkedArray, feature: Feature, start: int, stop: int) -> np.ndarray:
    blobs = column.combine_chunks().field("bytes")
    if feature.constant:
        frame = decode_png(blobs[start].as_py())
        return np.broadcast_to(frame, (stop - start, *frame.shape))
    out = np.empty((stop - start, *feature.shape), np.uint8)
    for t in range(start, stop):
        out[t - start] = decode_png(blobs[t].as_py())
    return out


def decode_depth_tiff(data: bytes) -> np.ndarray:
    """The float32 depth map of one of a LeRobot shard's TIFF depth images (metres)."""
    depth = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if depth is None or depth.dtype != np.float32:
        raise StoreError("a stored depth image does not decode; the shard is damaged (run `navpipe validate`)")
    return depth


def _depth(column: pa.ChunkedArray, feature: Feature, start: int, stop: int) -> np.ndarray:
    """A depth field's rows: TIFF depth images (lerobot's depth-map feature), or the float arrays of a shard
    written before depth was stored as images."""
    if not pa.types.is_struct(column.type):
        return _column_to_numpy(column.slice(start, stop - start), feature)
    blobs = column.combine_chunks().field("bytes")
    out = np.empty((stop - start, *feature.shape), np.float32)
    for t in range(start, stop):
        out[t - start] = decode_depth_tiff(blobs[t].as_py()).reshape(feature.shape)
    return out


def _lerobot_episode_meta(root: Path) -> dict[int, dict[str, Any]]:
    path = root / EPISODES_JSONL
    if not path.is_file():
        raise StoreError(f"LeRobot shard {root} has no {EPISODES_JSONL}; it is not a complete navpipe shard")
    metas = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    return {int(m["episode_index"]): m for m in metas}


def _split_runs(episode_index: np.ndarray) -> list[tuple[int, int, int]]:
    """(episode, start, stop) row ranges of consecutive equal episode indices."""
    if len(episode_index) == 0:
        return []
    cuts = np.flatnonzero(np.diff(episode_index)) + 1
    starts = np.concatenate([[0], cuts])
    stops = np.concatenate([cuts, [len(episode_index)]])
    return [(int(episode_index[a]), int(a), int(b)) for a, b in zip(starts, stops, strict=True)]


def read_lerobot_shard(root: Path, schema: Schema, fields: Collection[str] | None = None) -> Iterator[Episode]:
    """Episodes of a LeRobot shard folder, one parquet row group at a time."""
    root = Path(root)
    features = _wanted(schema, fields)
    metas = _lerobot_episode_meta(root)
    columns = ["episode_index", "frame_index", *(f.name for f in features)]
    pending: list[dict[str, np.ndarray]] = []
    pending_index: int | None = None
    emitted: set[int] = set()

    def emit(parts: list[dict[str, np.ndarray]], index: int) -> Episode:
        data = {k: np.concatenate([p[k] for p in parts]) if len(parts) > 1 else parts[0][k] for k in parts[0]}
        frame_index = data.pop("frame_index")
        if not np.array_equal(frame_index, np.arange(len(frame_index))):
            raise StoreError(f"episode {index} of {root} has frames out of order; the shard is damaged")
        if index not in metas:
            raise StoreError(f"episode {index} of {root} has no metadata line in {EPISODES_JSONL}")
        meta = {k: v for k, v in metas[index].items() if k != "episode_index"}
        return Episode(data=data, meta=meta, shard=root.name)

    for path in sorted((root / "data").glob("chunk-*/file-*.parquet")):
        parquet = pq.ParquetFile(path)
        for group in range(parquet.num_row_groups):
            table = parquet.read_row_group(group, columns=columns)
            episode_index = table.column("episode_index").to_numpy()
            frame_index = table.column("frame_index").to_numpy()
            for index, start, stop in _split_runs(episode_index):
                part = {"frame_index": frame_index[start:stop]}
                for f in features:
                    column = table.column(f.name)
                    if f.kind == "image":
                        part[f.name] = _images(column, f, start, stop)
                    elif f.kind == "depth":
                        part[f.name] = _depth(column, f, start, stop)
                    else:
                        part[f.name] = _column_to_numpy(column.slice(start, stop - start), f)
                if pending_index is not None and index != pending_index:
                    yield emit(pending, pending_index)
                    emitted.add(pending_index)
                    pending = []
                pending.append(part)
                pending_index = index
    if pending_index is not None:
        yield emit(pending, pending_index)
        emitted.add(pending_index)
    if emitted != set(metas):  # a parquet file gone missing: its episodes would vanish silently
        raise StoreError(f"{root}: episodes {sorted(set(metas) - emitted)} are in its metadata but not in its data")


# ---------------------------------------------------------------- MCAP


def _decode_image(data: bytes, feature: Feature) -> np.ndarray:
    msg = RawImage.FromString(data)
    dtype = np.float32 if feature.kind == "depth" else np.uint8
    return np.frombuffer(msg.data, dtype).reshape(feature.shape)


def _decode_grid(data: bytes, feature: Feature) -> np.ndarray:
    msg = Grid.FromString(data)
    return np.frombuffer(msg.data, feature.dtype).reshape(feature.shape)


def _mcap_episode(
    frames: dict[str, list], steps: list[dict], meta: dict[str, Any], features: list[Feature], shard: str
) -> Episode:
    index = meta.pop("episode_index")
    if [s["frame_index"] for s in steps] != list(range(len(steps))) or len(steps) != meta.get("steps"):
        raise StoreError(f"episode {index} of {shard} is not continuous; the shard is damaged")
    data: dict[str, np.ndarray] = {}
    for f in features:
        if f.kind == "array":
            data[f.name] = np.asarray([s[f.name] for s in steps], dtype=f.dtype).reshape(len(steps), *f.shape)
        elif f.constant:
            data[f.name] = np.broadcast_to(frames[f.name][0], (len(steps), *f.shape))
        else:
            data[f.name] = np.stack(frames[f.name])
    return Episode(data=data, meta=meta, shard=shard)


def read_mcap_shard(path: Path, schema: Schema, fields: Collection[str] | None = None) -> Iterator[Episode]:
    """Episodes of an MCAP shard in file order; an episode is complete when its ``episode`` message arrives."""
    path = Path(path)
    features = _wanted(schema, fields)
    by_topic = {f.name: f for f in features if f.kind != "array"}
    topics = [*by_topic, STEP_TOPIC, EPISODE_TOPIC]
    frames: dict[str, list] = {name: [] for name in by_topic}
    steps: list[dict] = []
    with open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)  # a flipped byte must fail, not decode as other pixels
        for _, channel, message in reader.iter_messages(topics=topics, log_time_order=False):
            topic = channel.topic
            if topic == STEP_TOPIC:
                steps.append(json.loads(message.data))
            elif topic == EPISODE_TOPIC:
                yield _mcap_episode(frames, steps, json.loads(message.data), features, path.name)
                frames, steps = {name: [] for name in by_topic}, []
            else:
                f = by_topic[topic]
                decode = _decode_grid if f.kind == "grid" else _decode_image
                frames[topic].append(decode(message.data, f))


def read_shard(path: Path, fmt: str, schema: Schema, fields: Collection[str] | None = None) -> Iterator[Episode]:
    """Episodes of one shard of either format."""
    if fmt == "lerobot":
        return read_lerobot_shard(path, schema, fields)
    if fmt == "mcap":
        return read_mcap_shard(path, schema, fields)
    raise StoreError(f"unknown shard format {fmt!r}; known formats: lerobot, mcap")


def _label(record: ShardRecord) -> str:
    """How every reader error names a shard."""
    return f"shard {record.shard_id} ({record.format})"


def verified_shard(root: Path, record: ShardRecord) -> Path:
    """The shard's path once its files match the manifest's checksums; else one StoreError naming it."""
    path = shard_location(root, record)
    where = _label(record)
    if not path.exists():
        raise StoreError(f"{where}: {record.path} is missing; restore it, or run `navpipe validate {root}`")
    if checksums(path) != record.files:
        raise StoreError(f"{where}: its files differ from their manifest checksums; run `navpipe validate {root}`")
    return path


def read_record(
    root: Path, record: ShardRecord, schema: Schema, fields: Collection[str] | None = None, verify: bool = True
) -> Iterator[Episode]:
    """Episodes of a committed shard, checked against its manifest record; any damage is one :class:`StoreError`.

    ``verify`` compares every file's sha256 with the record before the first episode is decoded (8-13% of a
    read of panoramas, docs/BENCHMARKS.md), so a learner never trains on an altered shard; the episode and
    frame counts are compared at the end, and a failure deep inside pyarrow or mcap is reported as the shard
    being damaged.
    """
    path = verified_shard(root, record) if verify else shard_location(root, record)
    where = _label(record)
    episodes = frames = 0
    try:
        for episode in read_shard(path, record.format, schema, fields):
            episodes, frames = episodes + 1, frames + len(episode)
            yield episode
    except StoreError as exc:
        raise StoreError(f"{where}: {exc}") from None
    except Exception as exc:  # truncated or altered bytes fail anywhere inside pyarrow, protobuf or mcap
        raise StoreError(f"{where} is damaged ({type(exc).__name__}: {exc}); run `navpipe validate {root}`") from None
    if (episodes, frames) != (record.episodes, record.frames):
        raise StoreError(
            f"{where}: holds {episodes} episodes / {frames} frames, "
            f"the manifest says {record.episodes} / {record.frames}"
        )
