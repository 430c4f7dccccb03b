"""Write one shard as a LeRobot v3 dataset through lerobot's own ``LeRobotDataset`` API.

``create`` -> ``save_episode`` per episode -> ``finalize`` (which writes the parquet footers), so the shard is
exactly what any lerobot user loads with ``LeRobotDataset(repo_id, root=...)``. Images are lossless PNG image
features; a depth field (IceMaze's) is lerobot's depth-map image feature, a float32 TIFF per frame in metres,
also lossless. Two deliberate departures from the ``add_frame`` loop, both through ``save_episode(episode_data=...)``,
lerobot's documented way to hand over a pre-built episode:

- We encode the PNGs ourselves (OpenCV, zlib level 1, once per frame and view) instead of ``add_frame``'s
  per-frame PIL encode at level 6, which manages ~80 frames/s here (docs/ARCHITECTURE.md section 6), and
  ``save_episode`` embeds them into the table in one batch, not row by row: the one patch of lerobot we make,
  scoped to that call (:func:`batched_image_embedding`).
- The goal panorama is constant within an episode, so its 4 PNGs are encoded once and every frame points at the
  same file. The parquet column then holds one distinct value per episode, which parquet's dictionary encoding
  stores once, while every frame still carries the goal for a plain lerobot user.

With ``video=True`` (``navpipe export --video``, never on the hot path) camera fields are lerobot's video
features instead: the PNG frames go where lerobot's own encoder looks for them (``images/<key>/episode-.../``)
and ``save_episode`` encodes each stream with lerobot's default codec, which is lossy but far smaller.

Per-episode metadata lerobot has no column for (scene, difficulty, poses, seeds, outcome) goes to
``meta/navpipe_episodes.jsonl`` in the shard, one line per episode, next to lerobot's own files.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from pipeline.store.episode import Episode
from pipeline.store.schema import Schema

EPISODES_JSONL = "meta/navpipe_episodes.jsonl"
PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, 1]


# The one patch of lerobot we make: ``save_episode`` -> ``_save_episode_data`` calls the module global
# ``embed_images`` of this module (imported from ``lerobot.datasets.io_utils``); ``batched_image_embedding`` swaps
# it for the duration of one call. tests/test_lerobot_patch.py fails if lerobot moves or renames it, or if the
# swap outlives the call.
PATCHED_MODULE = "lerobot.datasets.dataset_writer"
PATCHED_NAME = "embed_images"


def embed_images_batched(dataset):
    """What lerobot's ``io_utils.embed_images`` does (PNG bytes into the table), in one batch, not per row.

    lerobot maps ``embed_table_storage`` row by row (~10 ms a row here, most of ``save_episode``); ``datasets``
    itself embeds in batches when it pushes to the hub. Same function, same bytes, one call per episode.
    """
    from datasets.table import embed_table_storage

    fmt = dataset.format
    embedded = dataset.with_format("arrow").map(embed_table_storage, batched=True, batch_size=None)
    return embedded.with_format(**fmt)


@contextlib.contextmanager
def batched_image_embedding() -> Iterator[None]:
    """Within the block, lerobot's ``save_episode`` embeds an episode's PNGs with :func:`embed_images_batched`.

    It replaces ``lerobot.datasets.dataset_writer.embed_images`` (the name ``save_episode`` looks up when it
    runs) and puts lerobot's own function back on the way out, whether or not the block raised. Nothing outside
    the block sees the swap: ``LeRobotShardWriter.add_episode`` wraps only its ``save_episode`` call, and actors
    are single-threaded (a second thread saving at the same time would see it too). If lerobot no longer has the
    function there, this raises rather than patch a name nothing calls.
    """
    import importlib

    module = importlib.import_module(PATCHED_MODULE)
    original = getattr(module, PATCHED_NAME, None)
    if not callable(original):
        raise RuntimeError(
            f"{PATCHED_MODULE}.{PATCHED_NAME} is gone (lerobot changed); "
            "pipeline/store/lerobot_writer.py:batched_image_embedding must follow it"
        )
    setattr(module, PATCHED_NAME, embed_images_batched)
    try:
        yield
    finally:
        setattr(module, PATCHED_NAME, original)


def write_png(path: Path, rgb: np.ndarray) -> str:
    """Lossless PNG of an RGB uint8 image (OpenCV wants BGR, so the channels are swapped on the way)."""
    if not cv2.imwrite(str(path), np.ascontiguousarray(rgb[..., ::-1]), PNG_PARAMS):
        raise OSError(f"could not write {path}")
    return str(path)


def write_depth_tiff(path: Path, depth: np.ndarray) -> str:
    """A float32 depth map as lerobot writes its own (``image_writer.write_image``: PIL, uncompressed TIFF), so
    lerobot's statistics and loader take it as a depth map; lossless, and the same bytes for the same values."""
    from PIL import Image

    Image.fromarray(np.ascontiguousarray(depth, dtype=np.float32)).save(path, format="TIFF", compression="raw")
    return str(path)


class LeRobotShardWriter:
    """Writes complete episodes into a LeRobot v3 dataset at ``root`` (a temporary shard folder)."""

    format = "lerobot"

    def __init__(self, root: Path, schema: Schema, repo_id: str, video: bool = False) -> None:
        # Imported here: lerobot pulls in torch and datasets (~6 s of CPU), which readers and MCAP never need.
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        import datasets

        datasets.disable_progress_bars()  # save_episode's per-episode "Map:" bars would bury collect's own bar

        self.root = Path(root)
        self.schema = schema
        features = schema.lerobot_features(video=video)
        # A depth field goes as TIFF files where its feature is lerobot's depth-map image, else as an array.
        self._depth_images = [f for f in schema.of_kind("depth") if features[f.name]["dtype"] == "image"]
        self._dataset = LeRobotDataset.create(
            repo_id=repo_id,
            fps=schema.fps,
            features=features,
            root=self.root,
            robot_type=schema.env_id,
            use_videos=video,
            video_backend="pyav",  # skips probing torchcodec, which needs FFmpeg's shared libraries
        )
        self.video = video
        # lerobot's encoder reads a video's frames from its own images/ folder (and removes each when encoded)
        self._staging = self.root / ("images" if video else ".staging")
        self._frame_name = "frame-{:06d}.png" if video else "frame_{:06d}.png"  # video: the name lerobot globs
        self._episodes_meta: list[dict] = []
        self.episodes = 0
        self.frames = 0

    def _image_paths(self, episode: Episode, index: int) -> dict[str, list[str]]:
        """Encode every image field to PNG files, every depth field to TIFF files (lerobot tells a depth map by
        its ``.tiff`` name); a constant image field is encoded once and shared by all frames."""
        steps = len(episode)
        paths: dict[str, list[str]] = {}
        for feature in self._depth_images:
            folder = self._frame_folder(feature.name, index)
            folder.mkdir(parents=True, exist_ok=True)
            frames = episode.data[feature.name]
            paths[feature.name] = [write_depth_tiff(folder / f"frame_{t:06d}.tiff", frames[t]) for t in range(steps)]
        for feature in self.schema.of_kind("image"):
            folder = self._frame_folder(feature.name, index)
            folder.mkdir(parents=True, exist_ok=True)
            frames, files = episode.data[feature.name], [folder / self._frame_name.format(t) for t in range(steps)]
            if not feature.constant:
                paths[feature.name] = [write_png(files[t], frames[t]) for t in range(steps)]
            elif self.video:  # the encoder wants a file per frame: hard links to the one PNG
                first = write_png(files[0], frames[0])
                for file in files[1:]:
                    os.link(first, file)
                paths[feature.name] = [str(file) for file in files]
            else:
                paths[feature.name] = [write_png(files[0], frames[0])] * steps
        return paths

    def _frame_folder(self, key: str, index: int) -> Path:
        """Where an episode's image files of one field go: lerobot's own frame folder for a camera it encodes to
        video."""
        if self.video and self.schema[key].kind == "image":
            from lerobot.datasets.utils import DEFAULT_IMAGE_PATH

            return (self.root / DEFAULT_IMAGE_PATH.format(image_key=key, episode_index=index, frame_index=0)).parent
        return self._staging / f"episode_{index:06d}" / key

    def add_episode(self, episode: Episode) -> None:
        """Hand one finished episode to ``LeRobotDataset.save_episode`` as a pre-built episode buffer."""
        steps = len(episode)
        index = self._dataset.meta.total_episodes
        buffer: dict = {
            "size": steps,
            "task": [self.schema.task] * steps,
            "episode_index": index,
            "frame_index": np.arange(steps, dtype=np.int64),
            "timestamp": np.arange(steps, dtype=np.float32) / np.float32(self.schema.fps),
            "index": [],
            "task_index": [],
        }
        buffer.update(self._image_paths(episode, index))
        for feature in self.schema.features:
            if feature.name not in buffer:
                buffer[feature.name] = np.ascontiguousarray(episode.data[feature.name])
        with batched_image_embedding():
            # One camera at a time: lerobot's parallel encoding forks a process per camera, too many for 2 cores.
            self._dataset.save_episode(episode_data=buffer, parallel_encoding=False)
        shutil.rmtree(self._staging, ignore_errors=True)
        self._episodes_meta.append({"episode_index": index, **episode.meta})
        self.episodes += 1
        self.frames += steps

    def close(self) -> None:
        """Finalize (parquet footers, metadata flush) and write the per-episode metadata next to it."""
        self._dataset.finalize()
        path = self.root / EPISODES_JSONL
        with open(path, "w") as f:
            for meta in self._episodes_meta:
                f.write(json.dumps(meta, sort_keys=True) + "\n")

    def abort(self) -> None:
        """Drop the unfinished shard; nothing of it was ever visible."""
        self._dataset.finalize()
        shutil.rmtree(self.root, ignore_errors=True)
