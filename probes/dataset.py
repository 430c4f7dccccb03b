"""The probe dataset: single eye-height views of ImageNav apartments, labelled with the room type they look into.

The paper probes on the indoor classes of Places365 (section 5.5, appendices D and E); we have no photographs,
but our generator knows every room's type, so we render our own scene-classification set. A sample is one square
view at the agent's eye height, from a random navigable position inside a room and a random heading. It is kept
only if there is enough of the room in view to tell: the camera stands inside a room (not in a doorway), the
view's centre ray stays in that same room all the way to the wall it hits, and it travels at least
``min_inside`` metres through it. So a view is never labelled with a room seen through a doorway, and never a
close-up of a bare wall. The label follows ``Scene.view_room_types``: the room whose wall the centre ray hits.

Probe-train views come from ImageNav's training scenes, validation views from its held-out test scenes, so the
probe measures generalisation to unseen apartments as the paper's does (Places365 images are not Gibson scenes).

The set is stored as a dataset like any other (:mod:`pipeline.store`): a manifest and one LeRobot v3 shard per
split (shard ``train`` and shard ``val``), one episode per scene, with per-frame fields ``observation.image``,
``label``, ``scene_id``, ``split`` (0 train, 1 val) and ``observation.state`` (x, y, yaw, for analysis). The whole
folder is built under a temporary name and renamed into place, so a reader never sees half a probe set.
``probe.json`` next to the manifest records the config, the class names and the class balance.

``renderer`` picks MuJoCo's GL renderer (one view per call) or MuJoCo Warp's ray caster (each scene's views in
one launch, :mod:`pipeline.envs.warp_rendering`). The poses and labels do not depend on it, only the pixels do.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.config import ConfigError, from_dict
from pipeline.envs.imagenav.apartment import Apartment
from pipeline.envs.imagenav.env import ROOM_TYPES, Scene, load_apartment, ray_rooms, ray_steps
from pipeline.errors import NavpipeError
from pipeline.store import Episode, Feature, RolloutDataset, Schema, ShardInfo, StoreError
from probes.config import SCENE_SPLIT, ProbeDataConfig

# What the manifest names as the source of the frames: v1 renders ImageNav-v1's 90-degree view 0. A set of another
# version (v0: the 45-degree camera of ImageNav-v0) is refused on load, never mixed up with this one.
PROBE_ENV_ID = "navpipe/ImageNavProbe-v1"
PROBE_FORMAT = "navpipe-probe-v1"
PROBE_META = "probe.json"
SPLITS = ("train", "val")
SPLIT_CODES = {"train": 0, "val": 1}
TRIES_PER_ROOM = 60  # pose draws before giving up on a room and drawing another
WARP_BATCH = 256  # poses per Warp launch at most: bounds the per-world buffers of a scene with many views


@dataclass
class ProbeSplit:
    """One split in memory: images (N, H, W, 3) uint8, labels (N,), scene ids (N,), poses (N, 3)."""

    images: np.ndarray
    labels: np.ndarray
    scene_ids: np.ndarray
    poses: np.ndarray

    def __len__(self) -> int:
        return len(self.labels)


@dataclass
class ProbeDataset:
    """Both splits plus the class names and the folder they were read from."""

    root: Path
    train: ProbeSplit
    val: ProbeSplit
    classes: tuple[str, ...]
    meta: dict[str, Any]

    def split(self, name: str) -> ProbeSplit:
        return self.train if name == "train" else self.val


# ---- labels -----------------------------------------------------------------------------------------------


def centre_ray(apt: Apartment, x: float, y: float, yaw: float) -> tuple[int, float, bool]:
    """March the view's centre ray to the first wall cell (the env's :func:`ray_rooms`, for view 0 alone).

    Returns the room it looks into (the last room cell before the wall, as ``Scene.view_room_types`` has it;
    -1 if none), the metres travelled inside that room, and whether every room cell on the way belongs to that
    room (False when the ray crosses a doorway into another room).
    """
    steps = ray_steps(apt)
    ids = ray_rooms(apt, x, y, np.array([[math.cos(yaw), math.sin(yaw)]]), steps)[0]
    inside = ids[ids >= 0]
    if inside.size == 0:
        return -1, 0.0, False
    room = int(inside[-1])
    return room, float((inside == room).sum() * (apt.cell_size / 2)), bool((inside == room).all())


def view_label(apt: Apartment, x: float, y: float, yaw: float, min_inside: float) -> int | None:
    """Room type id of a view with enough of its room in view to tell, or None for an ambiguous view."""
    camera_room = apt.room_at(x, y)
    if camera_room < 0:  # in a doorway or a wall: the view straddles two rooms
        return None
    room, metres, single_room = centre_ray(apt, x, y, yaw)
    if room != camera_room or not single_room or metres < min_inside:
        return None
    return apt.rooms[room].type_id


# ---- rendering --------------------------------------------------------------------------------------------


class ProbeScene:
    """One apartment with a single eye-height camera: ``render(x, y, yaw) -> (H, W, 3)`` uint8. It is the env's
    :class:`Scene` rendering view 0 (which looks along the heading) alone, with ``cfg.renderer``."""

    def __init__(self, scene_id: int, cfg: ProbeDataConfig) -> None:
        self.id = scene_id
        self.cfg = cfg
        self.scene = Scene(scene_id, load_apartment(cfg.scene_seed, scene_id, cfg.layout), cfg.imagenav(), views=1)
        self.apartment = self.scene.apartment
        self.navigable = self.scene.navigable

    def render(self, x: float, y: float, yaw: float) -> np.ndarray:
        return self.scene.render(x, y, yaw, self.cfg.eye_height)[0]

    def render_poses(self, poses: np.ndarray) -> np.ndarray:
        """Views (k, H, W, 3) of the (x, y, yaw) rows of ``poses``: one GL call each, or one Warp launch per
        :data:`WARP_BATCH` poses (Warp gives a pose the same bytes alone or in any batch)."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        chunks = [poses[i : i + WARP_BATCH] for i in range(0, len(poses), WARP_BATCH)]
        return np.concatenate([self.scene.render_poses(c, self.cfg.eye_height)[:, 0] for c in chunks])

    def close(self) -> None:
        self.scene.close()


def scene_rng(seed: int, split: str, scene_id: int) -> np.random.Generator:
    """Each scene's draws depend only on (seed, split, scene): a scene's views do not change with the counts
    of other scenes, and nothing is seeded from ``hash()``."""
    return np.random.default_rng(np.random.SeedSequence([seed, SPLIT_CODES[split], scene_id]))


def sample_poses(scene: ProbeScene, count: int, rng: np.random.Generator) -> list[tuple[float, float, float, int]]:
    """``count`` accepted (x, y, yaw, type id) poses: a room type drawn uniformly among the scene's types (for
    class balance), a room of that type, then navigable positions and headings until a view passes."""
    apt = scene.apartment
    by_type: dict[int, list[int]] = {}
    for room in apt.rooms:
        by_type.setdefault(room.type_id, []).append(room.id)
    types = sorted(by_type)
    cells = {room.id: np.argwhere(scene.navigable & (apt.room_grid == room.id)) for room in apt.rooms}
    poses: list[tuple[float, float, float, int]] = []
    failures = 0
    while len(poses) < count:
        type_id = types[int(rng.integers(len(types)))]
        room_id = by_type[type_id][int(rng.integers(len(by_type[type_id])))]
        pose = _pose_in_room(apt, cells[room_id], rng, scene.cfg.min_inside)
        if pose is None:
            failures += 1
            if failures > 50 * max(count, 1):
                raise NavpipeError(f"scene {scene.id}: no view passes min_inside={scene.cfg.min_inside} m; lower it")
            continue
        poses.append(pose)
    return poses


def _pose_in_room(
    apt: Apartment, cells: np.ndarray, rng: np.random.Generator, min_inside: float
) -> tuple[float, float, float, int] | None:
    if len(cells) == 0:
        return None
    for _ in range(TRIES_PER_ROOM):
        row, col = cells[int(rng.integers(len(cells)))]
        x = (col + rng.uniform(0.05, 0.95)) * apt.cell_size
        y = (row + rng.uniform(0.05, 0.95)) * apt.cell_size
        yaw = float(rng.uniform(-math.pi, math.pi))
        label = view_label(apt, x, y, yaw, min_inside)
        if label is not None:
            return (float(x), float(y), yaw, label)
    return None


def per_scene_counts(total: int, scenes: int) -> list[int]:
    """Split ``total`` images as evenly as possible over ``scenes`` (the first ones get the remainder)."""
    base, extra = divmod(total, scenes)
    return [base + (i < extra) for i in range(scenes)]


def render_scene(scene: ProbeScene, count: int, rng: np.random.Generator) -> ProbeSplit:
    """``count`` views of one scene: the poses first (they depend on the rng only), then their renders."""
    poses = sample_poses(scene, count, rng)
    xy_yaw = np.array([p[:3] for p in poses], np.float64).reshape(count, 3)
    return ProbeSplit(
        images=scene.render_poses(xy_yaw),
        labels=np.array([p[3] for p in poses], np.int64),
        scene_ids=np.full(count, scene.id, np.int64),
        poses=np.array([p[:3] for p in poses], np.float32).reshape(count, 3),
    )


def render_split(cfg: ProbeDataConfig, split: str, progress: bool = True) -> list[ProbeSplit]:
    """The views of one split, one :class:`ProbeSplit` per scene (scenes with no images are skipped)."""
    from tqdm import tqdm

    scene_ids = cfg.scene_ids(split)
    counts = per_scene_counts(cfg.images(split), len(scene_ids))
    out = []
    with tqdm(total=cfg.images(split), desc=f"probe {split}", unit="img", disable=not progress) as bar:
        for scene_id, count in zip(scene_ids, counts, strict=True):
            if count == 0:
                continue
            scene = ProbeScene(scene_id, cfg)
            try:
                out.append(render_scene(scene, count, scene_rng(cfg.seed, split, scene_id)))
            finally:
                scene.close()
            bar.update(count)
    return out


# ---- storage ----------------------------------------------------------------------------------------------


def probe_schema(resolution: int) -> Schema:
    features = (
        Feature("observation.image", "uint8", (resolution, resolution, 3), "image", "obs:image"),
        Feature("label", "int64", (1,), "array", "info:label"),
        Feature("scene_id", "int64", (1,), "array", "info:scene_id"),
        Feature("split", "int64", (1,), "array", "info:split"),
        Feature("observation.state", "float32", (3,), "array", "info:pose"),
    )
    return Schema(
        env_id=PROBE_ENV_ID,
        fps=1,  # LeRobot wants an integer rate; probe frames are independent views, not a time series
        task="Name the type of the room this view looks into.",
        features=features,
        episode_info=("scene_id", "split"),
        outcome_info=(),
    )


def _episode(part: ProbeSplit, split: str) -> Episode:
    n = len(part)
    scene_id = int(part.scene_ids[0])
    data = {
        "observation.image": part.images,
        "label": part.labels.reshape(n, 1),
        "scene_id": part.scene_ids.reshape(n, 1),
        "split": np.full((n, 1), SPLIT_CODES[split], np.int64),
        "observation.state": part.poses.astype(np.float32),
    }
    meta = {"episode_id": f"{split}-{scene_id:03d}", "scene_id": scene_id, "split": split, "steps": n}
    return Episode(data=data, meta=meta)


def class_balance(labels: np.ndarray) -> dict[str, int]:
    """Images per room type, every type listed (zero if absent)."""
    counts = np.bincount(np.asarray(labels, np.int64), minlength=len(ROOM_TYPES))
    return {name: int(counts[i]) for i, name in enumerate(ROOM_TYPES)}


def _write(root: Path, cfg: ProbeDataConfig, parts: dict[str, list[ProbeSplit]]) -> None:
    config = cfg.stored()
    ds = RolloutDataset.open_for_append(root, PROBE_ENV_ID, config, probe_schema(cfg.resolution))
    for split in SPLITS:
        info = ShardInfo(split, PROBE_ENV_ID, ds.manifest.compat_hash, split, "render", 0, cfg.seed, 0)
        shard = ds.new_shard("lerobot", info)
        try:
            for part in parts[split]:
                shard.add_episode(_episode(part, split))
            shard.commit()
        except BaseException:
            shard.abort()
            raise
    meta = {
        "format": PROBE_FORMAT,
        "classes": list(ROOM_TYPES),
        "splits": {
            split: {
                "images": int(sum(len(p) for p in parts[split])),
                "scene_split": SCENE_SPLIT[split],
                "scene_ids": [int(p.scene_ids[0]) for p in parts[split]],
                "class_balance": class_balance(np.concatenate([p.labels for p in parts[split]])),
            }
            for split in SPLITS
        },
        "config": config,
    }
    (root / PROBE_META).write_text(json.dumps(meta, indent=1) + "\n")


def build_probe_dataset(cfg: ProbeDataConfig, progress: bool = True) -> Path:
    """Render both splits and store them at ``cfg.path()``, atomically; refuses to overwrite a folder."""
    final = cfg.path()
    if final.exists():
        raise StoreError(f"{final} already exists; pick another data.name or delete it to rebuild")
    parts = {split: render_split(cfg, split, progress) for split in SPLITS}
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.with_name(f".tmp.{os.getpid()}.{final.name}")
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        _write(tmp, cfg, parts)
        os.rename(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return final


def read_probe_meta(root: Path) -> dict[str, Any]:
    path = Path(root) / PROBE_META
    if not path.is_file():
        raise StoreError(f"{root} is not a probe dataset (no {PROBE_META}); build one with `navpipe probe`")
    meta = json.loads(path.read_text())
    if meta.get("format") != PROBE_FORMAT:
        raise StoreError(f"{path}: format {meta.get('format')!r} is not {PROBE_FORMAT!r}; rebuild the probe set")
    return meta


def load_probe_dataset(root: str | Path) -> ProbeDataset:
    """Read both splits into memory through the store's reader (a default set is ~60 MB of pixels)."""
    root = Path(root)
    meta = read_probe_meta(root)
    ds = RolloutDataset.open(root)
    if ds.manifest.env_id != PROBE_ENV_ID:
        raise StoreError(
            f"{root} holds {ds.manifest.env_id} views, not {PROBE_ENV_ID}'s (rendered by another camera); delete it "
            "to rebuild, or pass --data NEW_NAME"
        )
    splits = {}
    for split in SPLITS:
        episodes = list(ds.episodes(split=split))
        if not episodes:
            raise StoreError(f"{root} has no {split} shard; rebuild the probe set")
        splits[split] = ProbeSplit(
            images=np.concatenate([e.data["observation.image"] for e in episodes]),
            labels=np.concatenate([e.data["label"][:, 0] for e in episodes]),
            scene_ids=np.concatenate([e.data["scene_id"][:, 0] for e in episodes]),
            poses=np.concatenate([e.data["observation.state"] for e in episodes]),
        )
    return ProbeDataset(root, splits["train"], splits["val"], tuple(meta["classes"]), meta)


def ensure_probe_dataset(cfg: ProbeDataConfig, must_match: bool = False, progress: bool = True) -> ProbeDataset:
    """Load the probe set at ``cfg.path()``, building it first if it does not exist.

    An existing set is used as it is, unless ``must_match`` (the caller asked for specific data settings) and it
    was built with other settings: then the error names the differences and the fix.
    """
    root = cfg.path()
    if not root.exists():
        build_probe_dataset(cfg, progress=progress)
    elif must_match:
        stored = from_dict(ProbeDataConfig, read_probe_meta(root)["config"])
        diff = [
            f"{f.name}: stored {getattr(stored, f.name)!r}, asked {getattr(cfg, f.name)!r}"
            for f in dataclasses.fields(cfg)
            if f.name not in ("name", "root") and getattr(stored, f.name) != getattr(cfg, f.name)
        ]
        if diff:
            raise ConfigError(
                f"{root} was built with other data settings ({'; '.join(diff)}); pass --data NEW_NAME to build a "
                "new probe set, or drop the data.* overrides to use this one"
            )
    return load_probe_dataset(root)
