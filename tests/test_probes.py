"""Probes: labels, split hygiene, determinism, the frozen encoder, the Table 2 rows, errors.

One small probe set (600 + 200 views at 64 px from 12 training and 4 test scenes) is built once per module and
shared; the whole file runs in about a minute and a half on 2 busy cores.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from torch import nn
from torchvision.transforms import RandomResizedCrop

from pipeline.checkpoints.files import load_encoder, save_checkpoint
from pipeline.cli import main
from pipeline.config import ConfigError
from pipeline.envs.imagenav.env import ROOM_TYPES, Scene
from pipeline.errors import NavpipeError
from pipeline.filenames import slug
from pipeline.jsonsafe import to_jsonable
from pipeline.models import ImageNavAgent, build_encoder
from pipeline.store import RolloutDataset, validate_dataset
from probes import ProbeConfig, ProbeDataConfig, ensure_probe_dataset, linear_probe, load_probe_dataset
from probes.dataset import ProbeScene, build_probe_dataset, centre_ray, per_scene_counts, view_label
from probes.linear import RandomResizedCropFlip, confusion_matrix, per_class_accuracy, topk_accuracy

SMALL = dict(train_images=600, val_images=200, num_train_scenes=12, num_test_scenes=4)
KITCHEN = ROOM_TYPES.index("kitchen")


@pytest.fixture(scope="module")
def small_cfg(tmp_path_factory) -> ProbeDataConfig:
    return ProbeDataConfig(name=str(tmp_path_factory.mktemp("probe") / "small"), **SMALL)


@pytest.fixture(scope="module")
def small_set(small_cfg):
    return ensure_probe_dataset(small_cfg, progress=False)  # builds it: the folder does not exist yet


def _tiny(data, n_train: int = 64, n_val: int = 32):
    """A slice of the small set for tests that only need training to happen, not to succeed."""
    from probes.dataset import ProbeDataset, ProbeSplit

    def cut(s, n):
        return ProbeSplit(s.images[:n], s.labels[:n], s.scene_ids[:n], s.poses[:n])

    return ProbeDataset(data.root, cut(data.train, n_train), cut(data.val, n_val), data.classes, data.meta)


# ---- labels -------------------------------------------------------------------------------------------------


def _kitchen_with_stove(cfg: ProbeDataConfig):
    for scene_id in cfg.scene_ids("train"):
        scene = ProbeScene(scene_id, cfg)
        stoves = [f for f in scene.apartment.furniture if f.name == "stove"]
        if stoves:
            return scene, stoves[0]
        scene.close()
    raise AssertionError("no training scene has a stove")


def _facing_pose(apt, item, distance: float):
    """Stand ``distance`` metres in front of a wall item (away from its wall), facing it."""
    room = apt.rooms[item.room]
    x0, y0, x1, y1 = item.footprint
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    gaps = {(1, 0): x0 - room.x0, (-1, 0): room.x1 - x1, (0, 1): y0 - room.y0, (0, -1): room.y1 - y1}
    dx, dy = min(gaps, key=gaps.get)  # away from the wall the item stands against
    half_depth = (x1 - x0) / 2 if dx else (y1 - y0) / 2
    x, y = cx + dx * (half_depth + distance), cy + dy * (half_depth + distance)
    return x, y, math.atan2(-dy, -dx)


def test_view_facing_the_stove_is_labelled_kitchen(small_cfg):
    scene, stove = _kitchen_with_stove(small_cfg)
    apt = scene.apartment
    assert apt.rooms[stove.room].type == "kitchen"
    x, y, yaw = _facing_pose(apt, stove, 1.5)
    assert apt.room_at(x, y) == stove.room, "the camera stands in the stove's kitchen"
    assert view_label(apt, x, y, yaw, min_inside=1.5) == KITCHEN
    # The env's own per-view label (view 0 looks along the heading) agrees, and so do the pixels of view 0.
    env_scene = Scene(scene.id, apt, small_cfg.imagenav())
    try:
        assert env_scene.view_room_types(x, y, yaw)[0] == KITCHEN
        panorama = env_scene.render(x, y, yaw, small_cfg.eye_height)
        single = scene.render(x, y, yaw)
        assert np.abs(panorama[0].astype(int) - single.astype(int)).max() <= 2
        assert single.std() > 5, "the view shows something, not a blank frame"
    finally:
        env_scene.close()
        scene.close()


def test_views_through_a_doorway_or_at_a_close_wall_are_rejected(small_cfg):
    scene = ProbeScene(small_cfg.scene_ids("train")[0], small_cfg)
    apt = scene.apartment
    scene.close()
    door = apt.doors[0]
    room = apt.rooms[door.rooms[0]]
    # Stand 1.5 m inside room A in front of the doorway, looking through it: the ray ends in room B.
    if door.horizontal:
        into = 1.0 if abs(door.coord - room.y0) < 1e-6 else -1.0
        x, y, yaw = door.at, door.coord + into * 1.5, math.atan2(-into, 0.0)
    else:
        into = 1.0 if abs(door.coord - room.x0) < 1e-6 else -1.0
        x, y, yaw = door.coord + into * 1.5, door.at, math.atan2(0.0, -into)
    assert apt.room_at(x, y) == room.id
    looked_into, _, single_room = centre_ray(apt, x, y, yaw)
    assert looked_into == door.rooms[1] and not single_room
    assert view_label(apt, x, y, yaw, min_inside=0.5) is None
    # Facing the wall behind, from 0.5 m: the right room, but too little of it in view.
    cx, cy = room.centre
    assert view_label(apt, cx, room.y0 + 0.5, -math.pi / 2, min_inside=1.5) is None
    assert view_label(apt, cx, room.y0 + 0.5, -math.pi / 2, min_inside=0.3) == room.type_id


def test_stored_labels_satisfy_the_rule(small_cfg, small_set):
    for split in ("train", "val"):
        part = small_set.split(split)
        for scene_id in np.unique(part.scene_ids)[:3]:
            from pipeline.envs.imagenav.env import load_apartment

            apt = load_apartment(small_cfg.scene_seed, int(scene_id), small_cfg.layout)
            for i in np.flatnonzero(part.scene_ids == scene_id)[:20]:
                x, y, yaw = (float(v) for v in part.poses[i])
                assert view_label(apt, x, y, yaw, small_cfg.min_inside) == part.labels[i]


# ---- the dataset --------------------------------------------------------------------------------------------


def test_train_and_validation_scenes_never_overlap(small_cfg, small_set):
    train, val = set(small_set.train.scene_ids.tolist()), set(small_set.val.scene_ids.tolist())
    assert train and val and not train & val
    assert train <= set(small_cfg.imagenav().scene_ids("train"))
    assert val <= set(small_cfg.imagenav().scene_ids("test"))
    default = ProbeDataConfig()
    assert not set(default.scene_ids("train")) & set(default.scene_ids("val"))
    assert len(default.scene_ids("train")) == 72 and len(default.scene_ids("val")) == 14  # the paper's split


def test_dataset_is_a_store_dataset_with_balance(small_cfg, small_set):
    assert len(small_set.train) == 600 and len(small_set.val) == 200
    assert small_set.train.images.shape == (600, 64, 64, 3) and small_set.train.images.dtype == np.uint8
    report = validate_dataset(small_set.root)
    assert report.ok, report.render()
    ds = RolloutDataset.open(small_set.root)
    assert {s.split for s in ds.shards()} == {"train", "val"} and ds.counts()["frames"] == 800
    info = json.loads((small_set.root / "shards" / "train.lerobot" / "meta" / "info.json").read_text())
    assert info["features"]["observation.image"]["dtype"] == "image" and "label" in info["features"]
    for split in ("train", "val"):
        balance = small_set.meta["splits"][split]["class_balance"]
        labels = small_set.split(split).labels
        assert sum(balance.values()) == len(labels)
        assert balance["kitchen"] == int((labels == KITCHEN).sum())
    # The four room types every apartment has are each at least 10% of probe-train.
    for name in ("kitchen", "bedroom", "bathroom", "living_room"):
        assert small_set.meta["splits"]["train"]["class_balance"][name] >= 60


def test_same_seed_same_dataset(tmp_path, small_cfg, small_set):
    again = build_probe_dataset(ProbeDataConfig(name=str(tmp_path / "again"), **SMALL), progress=False)
    first, second = RolloutDataset.open(small_set.root), RolloutDataset.open(again)
    for a, b in zip(first.shards(), second.shards(), strict=True):
        assert a.files.keys() == b.files.keys()
        for name in a.files:
            if a.files[name] == b.files[name]:
                continue
            # Parquet files carry Hugging Face datasets' random "fingerprint" in their schema metadata; the
            # content, PNG bytes included, must still be identical.
            assert name.endswith(".parquet"), name
            ta, tb = (pq.read_table(small_set.root / a.path / name), pq.read_table(again / b.path / name))
            assert ta.replace_schema_metadata(None).equals(tb.replace_schema_metadata(None)), name
    reread = load_probe_dataset(again)
    assert np.array_equal(reread.train.images, small_set.train.images)
    assert np.array_equal(reread.val.labels, small_set.val.labels)


def test_another_seed_gives_other_views(small_cfg):
    from probes.dataset import render_split

    cfg = ProbeDataConfig(name="unused", seed=1, train_images=24, val_images=8, num_train_scenes=2, num_test_scenes=1)
    same = ProbeDataConfig(name="unused", seed=1, train_images=24, val_images=8, num_train_scenes=2, num_test_scenes=1)
    other = ProbeDataConfig(name="unused", seed=2, train_images=24, val_images=8, num_train_scenes=2, num_test_scenes=1)
    a, b, c = (np.concatenate([p.images for p in render_split(x, "train", False)]) for x in (cfg, same, other))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_existing_set_is_reused_or_refused(small_cfg, small_set):
    assert per_scene_counts(10, 4) == [3, 3, 2, 2]
    reused = ensure_probe_dataset(small_cfg, must_match=True, progress=False)
    assert np.array_equal(reused.train.labels, small_set.train.labels)
    other = ProbeDataConfig(name=small_cfg.name, **{**SMALL, "train_images": 100})
    assert len(ensure_probe_dataset(other, must_match=False, progress=False).train) == 600  # used as it is
    with pytest.raises(ConfigError, match="train_images: stored 600, asked 100"):
        ensure_probe_dataset(other, must_match=True, progress=False)
    with pytest.raises(NavpipeError, match="already exists"):
        build_probe_dataset(small_cfg, progress=False)


# ---- training pieces ----------------------------------------------------------------------------------------


def test_crop_flip_matches_torchvision_semantics():
    images = torch.rand(6, 3, 16, 16)
    gen = torch.Generator().manual_seed(0)
    identity = RandomResizedCropFlip(16, (1.0, 1.0), (1.0, 1.0), flip_prob=0.0)
    assert torch.allclose(identity(images, gen), images, atol=1e-5)
    flip = RandomResizedCropFlip(16, (1.0, 1.0), (1.0, 1.0), flip_prob=1.0)
    assert torch.allclose(flip(images, gen), images.flip(-1), atol=1e-5)
    crop = RandomResizedCropFlip(8, (0.08, 1.0), (3 / 4, 4 / 3), 0.5)
    top, left, h, w = crop.boxes(4000, 64, 48, gen).unbind(1)
    assert (top >= 0).all() and (left >= 0).all() and (top + h <= 64).all() and (left + w <= 48).all()
    area = h * w / (64 * 48)
    assert area.min() >= 0.07 and area.max() <= 1.0
    # The same distribution of boxes as torchvision's own RandomResizedCrop.get_params.
    torch.manual_seed(0)
    frame = torch.empty(3, 64, 48)
    boxes = [RandomResizedCrop.get_params(frame, [0.08, 1.0], [3 / 4, 4 / 3]) for _ in range(4000)]
    reference = torch.tensor([b[2] * b[3] for b in boxes], dtype=torch.float64) / (64 * 48)
    assert abs(area.mean() - reference.mean()) < 0.02 and abs(area.std() - reference.std()) < 0.02
    assert crop(images, gen).shape == (6, 3, 8, 8)


def test_metrics_on_hand_made_numbers():
    logits = torch.tensor([[3.0, 2.0, 1.0], [1.0, 3.0, 2.0], [1.0, 2.0, 3.0], [3.0, 1.0, 2.0]])
    labels = torch.tensor([0, 2, 1, 1])
    assert topk_accuracy(logits, labels, 1) == 0.25
    assert topk_accuracy(logits, labels, 2) == 0.75
    assert topk_accuracy(logits, labels, 5) == 1.0  # k is capped at the number of classes
    conf = confusion_matrix(logits.argmax(1), labels, 3)
    assert conf.tolist() == [[1, 0, 0], [1, 0, 1], [0, 1, 0]]
    assert per_class_accuracy(conf, ("a", "b", "c")) == {"a": 1.0, "b": 0.0, "c": 0.0}
    assert per_class_accuracy(np.zeros((2, 2), int), ("a", "b")) == {"a": None, "b": None}


def test_frozen_encoder_weights_are_bit_identical(tmp_path, small_set):
    agent = ImageNavAgent(encoder="small_cnn", image_size=64, hidden_size=32)
    save_checkpoint(tmp_path / "run", 3, agent)
    encoder, spec = load_encoder(tmp_path / "run")
    assert spec["name"] == "small_cnn"
    before = {k: v.clone() for k, v in encoder.state_dict().items()}
    result = linear_probe(encoder, _tiny(small_set), ProbeConfig(epochs=2, batch_size=32), progress=False)
    after = encoder.state_dict()
    assert before.keys() == after.keys()
    assert all(torch.equal(before[k], after[k]) for k in before), "probing changed the frozen encoder"
    assert all(p.grad is None for p in encoder.parameters())
    assert result.epochs_run == 2 and len(result.history) == 2 and 0 <= result.top1 <= result.top5 <= 1


def test_probe_is_reproducible(small_set):
    data = _tiny(small_set)
    cfg = ProbeConfig(epochs=2, batch_size=32, seed=5)
    runs = []
    for _ in range(2):
        torch.manual_seed(0)  # the same random encoder twice; the probe seeds its own head and draws
        runs.append(linear_probe(build_encoder("small_cnn", 64), data, cfg, progress=False))
    assert runs[0].history == runs[1].history


# ---- the CLI and Table 2 ------------------------------------------------------------------------------------


def test_cli_supervised_beats_random_init_beats_chance(tmp_path, small_cfg, small_set, capsys):
    out = tmp_path / "report"
    argv = ["probe", "--random-init", "--supervised", "--data", small_cfg.name, "--out", str(out)]
    assert main([*argv, "--epochs", "10", "--no-progress", "probe.patience=0"]) == 0
    printed = capsys.readouterr().out
    assert "| randomly initialised | small_cnn |" in printed and "baseline" in printed
    record = json.loads((out / "results.json").read_text())
    rows = {r["kind"]: r["result"] for r in record["rows"]}
    chance = 1 / len(ROOM_TYPES)
    assert rows["random-init"]["top1"] > 1.5 * chance, rows["random-init"]["top1"]
    assert rows["supervised"]["top1"] > max(3 * chance, rows["random-init"]["top1"] + 0.05), rows
    assert rows["supervised"]["top5"] >= rows["supervised"]["top1"]
    assert record["baseline"] == "randomly initialised"
    gain = 100 * (rows["supervised"]["top1"] - rows["random-init"]["top1"])
    assert f"({gain:+.1f})" in (out / "table.md").read_text()
    assert (out / "confusion_randomly_initialised.png").stat().st_size > 5000
    assert (out / "config.yaml").is_file()
    assert sum(map(sum, rows["supervised"]["confusion"])) == 200


def test_cli_probes_a_checkpoint_row(tmp_path, small_cfg, small_set, capsys):
    save_checkpoint(tmp_path / "dense", 7, ImageNavAgent(encoder="small_cnn", image_size=64, hidden_size=32))
    out = tmp_path / "report"
    argv = ["probe", "--checkpoint", f"agent={tmp_path / 'dense'}", "--random-init", "--data", small_cfg.name]
    assert main([*argv, "--out", str(out), "--epochs", "1", "--no-progress"]) == 0
    record = json.loads((out / "results.json").read_text())
    assert [r["name"] for r in record["rows"]] == ["randomly initialised", "agent"]
    assert record["baseline"] == "agent"  # the first trained agent, like the paper's Row 4
    assert "| agent | small_cnn |" in capsys.readouterr().out
    # TensorBoard events per row, keyed by epoch, as train and relpose write theirs
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(out / "tb" / "agent")).Reload()
    assert [e.step for e in events.Scalars("probe/val_top1")] == [0]


def test_cli_clear_errors(tmp_path, small_cfg, small_set, capsys):
    save_checkpoint(tmp_path / "cnn", 0, ImageNavAgent(encoder="small_cnn", image_size=64, hidden_size=32))
    save_checkpoint(tmp_path / "blind", 0, nn.Linear(3, 2))  # a checkpoint with no visual encoder
    save_checkpoint(tmp_path / "small", 0, ImageNavAgent(encoder="small_cnn", image_size=128, hidden_size=32))
    base = ["probe", "--data", small_cfg.name, "--out", str(tmp_path / "o"), "--no-progress"]
    cases = [
        ([*base, "--checkpoint", str(tmp_path / "blind")], "has no visual encoder"),
        ([*base, "--checkpoint", str(tmp_path / "cnn"), "--encoder", "resnet18_half"], "encoder is 'small_cnn'"),
        ([*base, "--checkpoint", str(tmp_path / "nothing")], "nothing does not exist"),
        (base, "nothing to probe"),
        ([*base, "--random-init", "--baseline", "imagenet"], "baseline='imagenet' is not one of the rows"),
        ([*base, "--random-init", "data.train_images=7"], "stored 600, asked 7"),
        ([*base, "--random-init", "probe.epochs=0"], "probe.epochs=0 must be at least 1"),
        ([*base, "--checkpoint", str(tmp_path / "small")], "reads 128 px views but data.resolution=64"),
        ([*base, "--random-init", "image_size=32"], "image_size is not a field of ProbeJobConfig"),
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        assert message in capsys.readouterr().err, (argv, message)
    assert not (tmp_path / "o" / "results.json").exists()


def test_results_json_is_strict_and_file_names_are_safe():
    """The one JSON sanitiser and slug helper the probe report (and the run report) write with."""
    record = {"a": (np.float32(0.5), float("nan")), 3: np.arange(2), "b": {"c": np.inf, "d": np.int64(7)}}
    assert to_jsonable(record, nonfinite_as_none=True) == {"a": [0.5, None], "3": [0, 1], "b": {"c": None, "d": 7}}
    assert math.isnan(to_jsonable(record)["a"][1])  # numpy values converted exactly, nan kept unless asked
    json.loads(json.dumps(to_jsonable(record, nonfinite_as_none=True), allow_nan=False))
    assert slug("randomly initialised") == "randomly_initialised"
    assert slug("../a b//c.") == "a_b_c" and slug("..", "row") == "row" and slug("ep-0.5") == "ep-0.5"


def test_a_probe_set_rendered_by_another_camera_version_is_refused(tmp_path, monkeypatch):
    """A set built from ImageNav-v0's 45-degree camera must not be probed as if it were v1's 90-degree view."""
    import probes.dataset as probe_data

    cfg = ProbeDataConfig(name=str(tmp_path / "old"), train_images=16, val_images=8, num_train_scenes=2,
                          num_test_scenes=1)  # fmt: skip
    monkeypatch.setattr(probe_data, "PROBE_ENV_ID", "navpipe/ImageNavProbe-v0")
    build_probe_dataset(cfg, progress=False)
    monkeypatch.undo()
    with pytest.raises(NavpipeError, match="ImageNavProbe-v0 views, not navpipe/ImageNavProbe-v1"):
        probe_data.load_probe_dataset(cfg.path())
