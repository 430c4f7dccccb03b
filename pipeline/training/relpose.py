"""The relative-pose training stage (``navpipe relpose``): all-pairs batches from stored frames, held-out metrics.

A run folder holds ``config.yaml``, ``logs.jsonl`` (one line per evaluation: pairs seen, wall time, pairs/s and
every ``relpose/*`` figure) and ``checkpoints/ckpt_<step>/`` (the network, loadable without pickle). Training
stops at ``minutes`` of wall time (or ``max_steps``), so fusions compare at equal wall time.

Held-out figures come from fixed pairs of the evaluation dataset (test scenes) in ``eval_band``:

- ``relpose/bearing_median_deg``, ``relpose/bearing_within20``, ``relpose/bearing_within45``;
- ``relpose/distance_median_m`` (absolute error), and ``relpose/near_distance_median_m`` for pairs under 1.5 m
  (what stopping needs);
- ``relpose/yaw_median_deg``;
- controls: ``relpose/shuffled_bearing_median_deg`` (each pair's B taken from another scene: what the model gets
  from A alone, a prior for where open floor lies) and the constant guesses ``relpose/constant_bearing_median_deg``
  and ``relpose/constant_distance_median_m`` (the training pairs' circular median bearing and median distance).
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from tqdm import tqdm

from pipeline.allocator import keep_freed_blocks
from pipeline.checkpoints.files import load_checkpoint, save_checkpoint
from pipeline.checkpoints.folders import latest_checkpoint, read_meta
from pipeline.checkpoints.run_folder import (
    append_log,
    check_new_run,
    check_resumable,
    exact_state,
    held_run,
    restore_state,
    tensorboard,
    unlogged_record,
)
from pipeline.config import ConfigError, from_dict, read_yaml_mapping, save_config, to_dict
from pipeline.envs.angles import wrap_angle
from pipeline.errors import NavpipeError
from pipeline.models.relpose import FUSIONS, RelPoseNet
from pipeline.relpose.confidence import confidence
from pipeline.relpose.controller import ControllerConfig
from pipeline.relpose.geometry import relative_pose, shift_to_yaw
from pipeline.relpose.loss import circular_peak, relpose_loss
from pipeline.relpose.pairs import (
    FrameBank,
    band_pairs,
    check_frame_datasets,
    goal_pairs,
    load_frames,
    pair_targets,
    quarter_turn,
    scene_batch,
    shuffled_partners,
    turned_bank,
)
from pipeline.relpose.readout import read_out
from pipeline.store.manifest import enclosing_dataset

# The CPU-scale ImageNav task (configs/train/imagenav_cpu_bc.yaml's): 2-3 rooms, EASY, 100 steps, 64 px.
CPU_TASK = {
    "resolution": 64, "difficulty": "easy", "max_steps": 100, "layout": {"min_rooms": 2, "max_rooms": 3},
    "scene_split": "v2",
}  # fmt: skip


@dataclass(frozen=True)
class RelPoseConfig:
    """One relative-pose training run."""

    RENAMED_FIELDS: ClassVar[dict[str, str]] = {"image_size": "resolution"}  # the name until the one image size

    datasets: tuple[str, ...] = ("datasets/imagenav_oracle_v2",)  # training frames (training scenes)
    eval_dataset: str = "datasets/imagenav_oracle_test"  # held-out frames (test scenes)
    fusion: str = "correlation"  # late | mid | correlation (pipeline/models/relpose.py)
    resolution: int = 64  # pixels per side of each view, as the env's and the datasets' resolution
    dim: int = 64  # feature channels per strip column
    width: int = 32  # encoder conv width
    hidden: int = 48  # channels of the fusion trunk
    local_shifts: int = 3  # correlation: local shifts each side, in feature columns
    distance_bins: int = 32
    max_distance: float = 5.0  # metres covered by the distance bins
    frame_stride: int = 2  # keep every k-th stored frame of each episode
    max_episodes: int = 0  # per training dataset; 0: all
    eval_max_episodes: int = 0
    eval_frame_stride: int = 1  # held-out frames: all of them (the held-out set is small)
    scenes_per_batch: int = 12
    frames_per_scene: int = 16  # encoded frames per scene; every in-band pair among them is scored
    band: tuple[float, float] = (0.0, 4.0)  # training pairs' distance band, metres
    eval_band: tuple[float, float] = (1.0, 3.5)  # EASY range
    eval_pairs: int = 3000
    minutes: float = 30.0  # wall-clock budget of the run
    max_steps: int = 0  # 0: until ``minutes``
    eval_every: int = 100  # gradient steps between evaluations (and checkpoints)
    learning_rate: float = 1e-3
    weight_decay: float = 1e-4
    yaw_weight: float = 0.5
    brightness: float = 0.2  # per-frame brightness jitter (+-) in training; 0: none
    seed: int = 0
    threads: int = 2
    # What a checkpoint plays as a policy (``navpipe eval --checkpoint <run>``): the controller over the estimate,
    # on this ImageNav task (the one the training frames came from).
    env: str = "imagenav"
    env_config: dict[str, Any] = field(default_factory=lambda: dict(CPU_TASK))
    controller: ControllerConfig = field(default_factory=ControllerConfig)

    def __post_init__(self) -> None:
        checks = [
            (self.fusion in FUSIONS, f"fusion={self.fusion!r}: use one of {list(FUSIONS)}"),
            (len(self.datasets) > 0, "datasets is empty: name at least one ImageNav dataset with panoramas and poses"),
            (0 <= self.band[0] < self.band[1], f"band={self.band} must be (low, high) metres with 0 <= low < high"),
            (0 <= self.eval_band[0] < self.eval_band[1], f"eval_band={self.eval_band} must be (low, high) metres"),
            (self.frames_per_scene >= 2, f"frames_per_scene={self.frames_per_scene} must be at least 2 (a pair)"),
            (self.scenes_per_batch >= 1, f"scenes_per_batch={self.scenes_per_batch} must be at least 1"),
            (self.minutes > 0 or self.max_steps > 0, "set minutes > 0 or max_steps > 0, or the run never trains"),
            (self.frame_stride >= 1, f"frame_stride={self.frame_stride} must be at least 1"),
            (self.resolution % 8 == 0, f"resolution={self.resolution} must be a multiple of 8 (the encoder stride)"),
            (self.eval_every >= 1, f"eval_every={self.eval_every} must be at least 1"),
            (self.eval_pairs >= 3, f"eval_pairs={self.eval_pairs} must be at least 3 (a third are near pairs)"),
            (self.distance_bins >= 2, f"distance_bins={self.distance_bins} must be at least 2"),
            (self.max_distance > 0, f"max_distance={self.max_distance} must be positive metres (default 5.0)"),
            (self.threads >= 1, f"threads={self.threads} must be at least 1"),
            (self.local_shifts >= 0, f"local_shifts={self.local_shifts} must be >= 0 (0: no local shifts)"),
            (
                self.dim >= 1 and self.width >= 1 and self.hidden >= 1,
                f"dim={self.dim}, width={self.width} and hidden={self.hidden} must each be at least 1",
            ),
            (self.learning_rate > 0, f"learning_rate={self.learning_rate} must be positive (default 1e-3)"),
            (self.weight_decay >= 0, f"weight_decay={self.weight_decay} must be >= 0"),
            (self.yaw_weight >= 0, f"yaw_weight={self.yaw_weight} must be >= 0"),
            (0 <= self.brightness < 1, f"brightness={self.brightness} must lie in [0, 1)"),
            (
                self.max_episodes >= 0 and self.eval_max_episodes >= 0,
                f"max_episodes={self.max_episodes}, eval_max_episodes={self.eval_max_episodes}: use >= 0 (0: all)",
            ),
            (self.eval_frame_stride >= 1, f"eval_frame_stride={self.eval_frame_stride} must be at least 1"),
            (self.minutes >= 0 and self.max_steps >= 0, "minutes and max_steps must be >= 0 (0: no such limit)"),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(message)

    def network(self) -> RelPoseNet:
        """A fresh network of this config's shape: every constructor argument is the field of its name (the
        network's input size is ``resolution``)."""
        names = {"image_size": "resolution"}
        args = inspect.signature(RelPoseNet).parameters
        return RelPoseNet(**{arg: getattr(self, names.get(arg, arg)) for arg in args})


def degrees(x: np.ndarray) -> np.ndarray:
    return np.degrees(np.abs(wrap_angle(x)))


@torch.no_grad()
def predict(
    net: RelPoseNet, bank: FrameBank, pairs: list[tuple[np.ndarray, np.ndarray]], chunk: int = 256
) -> list[dict[str, np.ndarray]]:
    """Bearing, yaw (radians) and distance (metres) predicted for each list of pairs (a[i], b[i]) of ``bank``
    frames, with the estimate's confidence (the bearing's resultant length, the distance's spread in metres:
    :func:`pipeline.relpose.confidence.confidence`); each frame is encoded once for all the lists."""
    net.eval()
    frames, inverse = np.unique(np.concatenate([x for ab in pairs for x in ab]), return_inverse=True)
    prepared = net.prepare(
        torch.cat(
            [net.encode(torch.from_numpy(bank.strips[frames[i : i + chunk]])) for i in range(0, len(frames), chunk)]
        )
    )  # each frame prepared once, however many pairs it is in
    results, offset = [], 0
    for a, _ in pairs:
        ia = torch.from_numpy(inverse[offset : offset + len(a)])
        ib = torch.from_numpy(inverse[offset + len(a) : offset + 2 * len(a)])
        offset += 2 * len(a)
        out: dict[str, list[np.ndarray]] = {"bearing": [], "yaw": [], "distance": [], "resultant": [], "spread": []}
        for i in range(0, len(a), chunk):
            logits = net.score(prepared.take(ia[i : i + chunk]), prepared.take(ib[i : i + chunk]))
            readout = read_out(net, logits)  # the read-out every policy acts on
            out["bearing"].append(readout.bearing)
            out["yaw"].append(shift_to_yaw(circular_peak(logits.yaw).numpy(), net.columns))
            out["distance"].append(readout.distance)
            resultant, spread = confidence(readout, net.max_distance)
            out["resultant"].append(resultant)
            out["spread"].append(spread)
        results.append({k: np.concatenate(v) for k, v in out.items()})
    return results


@dataclass
class HeldOut:
    """The fixed held-out pairs, their shuffled control, the near pairs, and the constant guesses."""

    bank: FrameBank
    a: np.ndarray
    b: np.ndarray
    b_shuffled: np.ndarray
    near_a: np.ndarray
    near_b: np.ndarray
    constant_bearing: float
    constant_distance: float


def held_out(cfg: RelPoseConfig, evaluation: FrameBank, train: FrameBank) -> HeldOut:
    """Held-out pairs: frames of the evaluation episodes and their goals, each frame turned by random quarters
    (so the bearings cover the circle as an agent's do), and the constant guesses from training pairs."""
    bank = turned_bank(evaluation, cfg.seed + 1)
    a, b = goal_pairs(bank, cfg.eval_pairs, cfg.eval_band, cfg.seed + 1)  # fails early if too few
    near_a, near_b = goal_pairs(bank, cfg.eval_pairs // 3, (0.0, 1.5), cfg.seed + 2)
    ta, tb = goal_pairs(
        train, cfg.eval_pairs, cfg.eval_band, cfg.seed + 3, at_most=True
    )  # constants from training pairs
    bearing, distance, _ = relative_pose(train.poses[ta], train.poses[tb])
    bearing = wrap_angle(
        bearing - np.random.default_rng(cfg.seed + 3).integers(4, size=len(ta)) * math.pi / 2
    )  # turned A
    grid = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    constant = grid[np.argmin([np.median(degrees(bearing - g)) for g in grid])]
    return HeldOut(bank, a, b, shuffled_partners(bank, a, b, cfg.seed + 4), near_a, near_b, float(constant),
                   float(np.median(distance)))  # fmt: skip


def evaluate(net: RelPoseNet, h: HeldOut) -> dict[str, float]:
    """The ``relpose/*`` figures of ``net`` on the held-out pairs."""
    bearing, distance, yaw = relative_pose(h.bank.poses[h.a], h.bank.poses[h.b])
    pred, shuffled, near = predict(net, h.bank, [(h.a, h.b), (h.a, h.b_shuffled), (h.near_a, h.near_b)])
    near_distance = relative_pose(h.bank.poses[h.near_a], h.bank.poses[h.near_b])[1]
    err = degrees(pred["bearing"] - bearing)
    return {
        "relpose/bearing_median_deg": float(np.median(err)),
        "relpose/bearing_within20": float(np.mean(err <= 20)),
        "relpose/bearing_within45": float(np.mean(err <= 45)),
        "relpose/distance_median_m": float(np.median(np.abs(pred["distance"] - distance))),
        "relpose/near_distance_median_m": float(np.median(np.abs(near["distance"] - near_distance))),
        "relpose/yaw_median_deg": float(np.median(degrees(pred["yaw"] - yaw))),
        "relpose/shuffled_bearing_median_deg": float(np.median(degrees(shuffled["bearing"] - bearing))),
        "relpose/constant_bearing_median_deg": float(np.median(degrees(h.constant_bearing - bearing))),
        "relpose/constant_distance_median_m": float(np.median(np.abs(h.constant_distance - distance))),
    }


def batch_loss(
    net: RelPoseNet, bank: FrameBank, index: np.ndarray, cfg: RelPoseConfig, rng: np.random.Generator
) -> tuple[torch.Tensor, int, dict[str, float]]:
    """The loss of every in-band pair among the frames ``index``, each frame encoded once."""
    i, j = band_pairs(bank, index, cfg.band)
    strips, poses = quarter_turn(bank.strips[index], bank.poses[index], rng.integers(4, size=len(index)))
    strips = torch.from_numpy(strips)
    if cfg.brightness > 0:  # the same jitter for a frame in every pair it is in
        scale = torch.from_numpy(rng.uniform(1 - cfg.brightness, 1 + cfg.brightness, len(index)).astype(np.float32))
        strips = (strips.float() * scale[:, None, None, None]).clamp_(0, 255).to(torch.uint8)
    feats = net.encode(strips)
    logits = net.indexed_pair_logits(feats, torch.from_numpy(i), torch.from_numpy(j))
    targets = pair_targets(poses[i], poses[j], net.columns)
    loss, parts = relpose_loss(logits, targets, net.max_distance, cfg.yaw_weight)
    return loss, len(i), parts


STAGE = "relpose"


@dataclass
class TrainState:
    """Where a run stands after a checkpoint: what ``--resume`` restores to go on exactly as if never killed."""

    step: int = 0
    pairs_seen: int = 0
    train_seconds: float = 0.0  # gradient-step time only (pairs/s)
    wall_s: float = 0.0  # the run's wall time so far, across resumes: the ``minutes`` budget counts it

    def trainer_state(self, opt: torch.optim.Optimizer, rng: np.random.Generator) -> dict[str, Any]:
        return {**exact_state(opt, rng), "progress": dataclasses.asdict(self)}


def finished(cfg: RelPoseConfig, meta: dict[str, Any]) -> bool:
    """Whether a checkpoint ends its run: written as the last, or its run's ``minutes`` were spent by then."""
    wall = float(meta.get("log", {}).get("wall_s", 0.0))
    return bool(meta.get("finished")) or (cfg.minutes > 0 and not cfg.max_steps and wall >= cfg.minutes * 60)


def load_run_config(run: Path) -> RelPoseConfig:
    """The config a run was started with (``--resume`` goes on with it)."""
    check_resumable(run, STAGE)
    return from_dict(RelPoseConfig, read_yaml_mapping(Path(run) / "config.yaml"))


def check_inputs(cfg: RelPoseConfig) -> None:
    """Every input that can be checked from the manifests and the config, before anything is written: the
    datasets' views are the network's size, and the env config its checkpoints play is one the env accepts, at
    that size."""
    from pipeline.config import from_dict
    from pipeline.envs.imagenav.config import ImageNavConfig

    check_frame_datasets([*cfg.datasets, cfg.eval_dataset], cfg.resolution)
    played = from_dict(ImageNavConfig, dict(cfg.env_config), prefix="env_config.")
    if played.resolution != cfg.resolution:
        raise NavpipeError(
            f"env_config.resolution={played.resolution} but resolution={cfg.resolution}: a checkpoint plays the "
            f"env at the size it reads; set env_config.resolution={cfg.resolution}"
        )


def train_relpose(cfg: RelPoseConfig, run: Path, show_progress: bool = True, resume: bool = False) -> Path:
    """Train until the budget is spent; returns the last checkpoint's folder. With ``resume``, go on from the
    run's latest checkpoint: the same checkpoints, logs and result as a run never killed (with a ``minutes``
    budget, the wall time spent before the kill counts against it)."""
    run = Path(run)
    (check_resumable if resume else check_new_run)(run, STAGE)
    check_inputs(cfg)
    with held_run(run, STAGE):  # makes the folder, and takes it back if nothing is written
        (check_resumable if resume else check_new_run)(run, STAGE)  # again, now that no one else can write
        last = latest_checkpoint(run)
        if last is not None and finished(cfg, read_meta(last)):
            print(f"{run} is complete (checkpoint {last.name}); nothing to do")
            return last
        torch.set_num_threads(cfg.threads)
        keep_freed_blocks()  # each step's tensors are tens of MB: reuse them instead of mapping fresh pages
        # The frames are read and the held-out pairs drawn (which fails early on too few) before the config is.
        evaluation = load_frames([cfg.eval_dataset], cfg.eval_frame_stride, cfg.eval_max_episodes)
        train = load_frames(cfg.datasets, cfg.frame_stride, cfg.max_episodes)
        h = held_out(cfg, evaluation, train)
        if not resume:
            save_config(cfg, run / "config.yaml")
        return _train(cfg, run, train, h, show_progress)


def _start(cfg: RelPoseConfig, run: Path) -> tuple[RelPoseNet, torch.optim.Optimizer, np.random.Generator, TrainState]:
    """A new network, optimizer and generator, or those of the run's latest checkpoint."""
    torch.manual_seed(cfg.seed)
    net = cfg.network()
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.learning_rate, weight_decay=cfg.weight_decay)
    rng = np.random.default_rng(cfg.seed)
    last = latest_checkpoint(run)
    if last is None:
        return net, opt, rng, TrainState()
    saved = restore_state(last, net, opt, rng)
    return net, opt, rng, TrainState(**saved["progress"])


def _train(cfg: RelPoseConfig, run: Path, train: FrameBank, h: HeldOut, show_progress: bool) -> Path:
    """The training loop proper, from a fresh start or the latest checkpoint. A checkpoint carries its log line
    and is written before it (pipeline/checkpoints/run_folder.py); a line a kill left unwritten is written first."""
    net, opt, rng, state = _start(cfg, run)
    writer = tensorboard(run)
    recorded = unlogged_record(run, key="step")
    if recorded is not None:
        append_log(run, recorded, writer, step_key="step")
    budget = cfg.minutes * 60 if cfg.minutes > 0 else math.inf
    started = time.monotonic() - state.wall_s
    bar = tqdm(total=cfg.max_steps or None, initial=state.step, desc="relpose", unit="step", disable=not show_progress)
    last = latest_checkpoint(run)
    fresh = last is None  # checkpoint `state.step` still to write (a resume starts from a written one)
    while True:
        state.wall_s = time.monotonic() - started
        done = bool(cfg.max_steps and state.step >= cfg.max_steps) or state.wall_s >= budget
        if fresh and (state.step % cfg.eval_every == 0 or done):
            line = _log_line(net, h, state, len(train))
            last = save_checkpoint(run, state.step, net, config=to_dict(cfg), frames=state.pairs_seen,
                                   trainer_state=state.trainer_state(opt, rng),
                                   extra={"metrics": line, "log": line, "finished": done})  # fmt: skip
            append_log(run, line, writer, step_key="step")
            bar.set_postfix(
                bearing=f"{line['relpose/bearing_median_deg']:.1f}deg", pairs_s=f"{line['pairs_per_s']:.0f}"
            )
            if show_progress:
                tqdm.write(_summary(line))
        if done:
            break
        fresh = True
        t0 = time.monotonic()
        net.train()
        index = scene_batch(train, cfg.scenes_per_batch, cfg.frames_per_scene, rng)
        loss, pairs, _ = batch_loss(net, train, index, cfg, rng)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        state.train_seconds += time.monotonic() - t0
        state.pairs_seen += pairs
        state.step += 1
        bar.update(1)
    bar.close()
    if writer is not None:
        writer.close()
    return last


def _log_line(net: RelPoseNet, h: HeldOut, state: TrainState, frames: int) -> dict[str, Any]:
    return {
        "step": state.step,
        "pairs_seen": state.pairs_seen,
        "wall_s": round(state.wall_s, 1),
        "pairs_per_s": round(state.pairs_seen / state.train_seconds, 1) if state.train_seconds else 0.0,
        "train_frames": frames,
        **evaluate(net, h),
    }


def _summary(line: dict[str, Any]) -> str:
    m = {k.removeprefix("relpose/"): v for k, v in line.items()}
    return (
        f"step {m['step']} pairs {m['pairs_seen']} ({m['pairs_per_s']:.0f}/s): bearing "
        f"{m['bearing_median_deg']:.1f} deg (shuffled {m['shuffled_bearing_median_deg']:.1f}, "
        f"constant {m['constant_bearing_median_deg']:.1f}), within20 {m['bearing_within20']:.2f}, "
        f"distance {m['distance_median_m']:.2f} m (constant {m['constant_distance_median_m']:.2f}), "
        f"near {m['near_distance_median_m']:.2f} m, yaw {m['yaw_median_deg']:.1f} deg"
    )


def package_controller(checkpoint: str | Path, out: str | Path, controller: ControllerConfig) -> Path:
    """Copy a relpose checkpoint to ``out`` (e.g. ``models/imagenav_relpose``) as a policy that plays ``controller``:
    the weights unchanged (their recorded sha256 still holds), the meta's ``config.controller`` replaced. ``out``
    must be new: packaging over another run's checkpoint or a shipped model would break what reads it."""
    ckpt = load_checkpoint(checkpoint)  # verifies the weights against their sha256
    if ckpt.meta.get("agent") != "RelPoseNet":
        raise NavpipeError(f"{ckpt.path} holds a {ckpt.meta.get('agent')}, not a relative-pose network")
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise NavpipeError(
            f"--out {out} already exists; package into a new folder (an existing model or checkpoint stays as it is)"
        )
    inside = enclosing_dataset(out)
    if inside is not None:
        raise NavpipeError(
            f"--out {out} lies inside the dataset {inside}, whose folders the store owns; pass a "
            "folder outside any dataset"
        )
    out.mkdir(parents=True, exist_ok=True)
    meta = {**ckpt.meta, "config": {**ckpt.meta.get("config", {}), "controller": dataclasses.asdict(controller)}}
    shutil.copyfile(ckpt.path / "model.safetensors", out / "model.safetensors")
    (out / "meta.json").write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
    return out
