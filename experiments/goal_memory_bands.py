"""Does the network know when it knows, and does a memory that fuses by it keep the goal? Two tables, on the
stored episodes of ``--dataset`` (the agent's own, played on val-v1 or test-v1), each beside its goal-shuffled
control (every episode shown the goal panorama of an episode in another scene, replayed the same way):

1. **Reliability**: the single-shot estimate's bearing error by confidence quarter (the bearing distribution's
   resultant length), by true distance band and whether the goal is in the agent's room; and the calibration of
   the :class:`ErrorModel` fitted on ``--fit`` (held-out pairs of training scenes): the error it predicts against
   the error seen, by predicted bin.
2. **Memory**: the bearing and distance error of the goal the agent would act on, by true distance band, for the
   single-shot estimate, the fixed-rate average (``GoalMemory``, memory 0.9, the shipped agent's), the
   confidence-weighted memory (``ConfidentGoalMemory`` over the fitted model) and the same memory without
   confidence (every estimate given the same error: the ablation).

  python experiments/goal_memory_bands.py --fit datasets/imagenav_oracle_full_low \\
      --dataset runs/eval/imagenav-validation-seed0/dataset --model-out runs/goal_memory/error_model.json
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from pipeline.checkpoints.files import load_agent
from pipeline.envs.imagenav.apartment import LayoutConfig
from pipeline.envs.imagenav.env import load_apartment
from pipeline.models.relpose import RelPoseNet
from pipeline.relpose.confidence import ErrorModel, confidence, fit_error_model, uninformed_model
from pipeline.relpose.geometry import relative_pose, to_strip
from pipeline.relpose.memory import ConfidentGoalMemory, GoalMemory, Motion
from pipeline.relpose.pairs import GOAL_VIEWS, POSE, VIEWS
from pipeline.relpose.readout import read_out
from pipeline.store import RolloutDataset, dataset_root
from pipeline.training.relpose import degrees

BANDS = ((0.0, 1.5), (1.5, 3.0), (3.0, 5.0), (5.0, 10.0))
FRAMES_AT_ONCE = 512


@dataclass
class Played:
    """One stored episode: its frames' strips, poses, actions taken before each step and blocked flags, its goal
    strip and pose, its scene, and for each frame whether the goal is in the agent's room."""

    strips: np.ndarray
    poses: np.ndarray
    previous: np.ndarray
    collided: np.ndarray
    goal: np.ndarray
    goal_pose: np.ndarray
    scene: int
    same_room: np.ndarray
    difficulty: str = ""
    success: bool = False


def load(root: str, max_episodes: int) -> tuple[list[Played], Motion]:
    ds = RolloutDataset.open(dataset_root(root))
    cfg = ds.manifest.env_config
    layout = LayoutConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg.get("layout", {}).items()})
    out = []
    for ep in ds.episodes(fields=[*VIEWS, *GOAL_VIEWS, POSE, "action", "info.collided"]):
        goal_pose = np.asarray(ep.meta["goal_pose"], np.float64)
        apt = load_apartment(int(cfg.get("scene_seed", 0)), int(ep.meta["scene_id"]), layout)
        goal_room = apt.room_at(goal_pose[0], goal_pose[1])
        poses = ep.data[POSE].astype(np.float64)
        acted = ep.data["action"].reshape(-1).astype(np.int64)
        goal = to_strip(np.stack([ep.data[v][0] for v in GOAL_VIEWS])[None])[0]
        out.append(Played(
            to_strip(np.stack([ep.data[v] for v in VIEWS], axis=1)), poses, np.concatenate([[-1], acted[:-1]]),
            ep.data["info.collided"].reshape(-1).astype(bool), goal, goal_pose, int(ep.meta["scene_id"]),
            np.array([apt.room_at(x, y) == goal_room for x, y, _ in poses]), str(ep.meta.get("difficulty", "")),
            bool(ep.meta.get("success", False)),
        ))  # fmt: skip
        if len(out) == max_episodes:
            break
    return out, Motion.of(cfg)


@torch.no_grad()
def estimates(net: RelPoseNet, played: list[Played], *goals: list[np.ndarray]) -> list[list[dict[str, np.ndarray]]]:
    """For each list of ``goals`` (each episode's own goal, or a shuffled one), each episode's read-out of every
    frame against ``goals[k]``: bearing, distance, resultant length and distance spread, (T,) each. Every frame is
    encoded once for all the lists."""
    out: list[list[dict[str, np.ndarray]]] = [[] for _ in goals]
    for k, p in enumerate(played):
        features = torch.cat([net.encode(torch.from_numpy(p.strips[i : i + FRAMES_AT_ONCE]))
                              for i in range(0, len(p.strips), FRAMES_AT_ONCE)])  # fmt: skip
        n = len(features)
        current = net.prepare(features)
        for results, goal_list in zip(out, goals, strict=True):
            goal = net.prepare(net.encode(torch.from_numpy(goal_list[k][None])))
            readout = read_out(net, net.score(current, goal.take(torch.zeros(n, dtype=torch.long))))
            resultant, spread = confidence(readout, net.max_distance)
            results.append({"bearing": readout.bearing, "distance": readout.distance, "resultant": resultant,
                            "spread": spread})  # fmt: skip
    return out


def shuffled_goals(played: list[Played], seed: int) -> list[np.ndarray]:
    """For each episode the goal strip of an episode in another scene."""
    rng = np.random.default_rng(seed)
    goals = []
    for p in played:
        others = [q for q in played if q.scene != p.scene]
        goals.append(others[int(rng.integers(len(others)))].goal)
    return goals


def truth(played: list[Played]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    goals = np.concatenate([np.broadcast_to(p.goal_pose, p.poses.shape) for p in played])
    bearing, distance, _ = relative_pose(np.concatenate([p.poses for p in played]), goals)
    return bearing, distance, np.concatenate([p.same_room for p in played])


def replay(kind: str, played: list[Played], est: list[dict], model: ErrorModel, motion: Motion) -> np.ndarray:
    """(F, 2) the (bearing, distance) the agent would act on at every frame, by memory ``kind``."""
    rows = []
    for p, e in zip(played, est, strict=True):
        if kind == "single":
            rows.append(np.stack([e["bearing"], e["distance"]], axis=1))
            continue
        sb, sd = model.errors(e["resultant"], e["distance"])
        memory = GoalMemory(0.9, motion) if kind == "fixed" else ConfidentGoalMemory(motion=motion)
        fused = np.empty((len(p.poses), 2))
        for t in range(len(p.poses)):
            if kind == "fixed":
                fused[t] = memory.step(int(p.previous[t]), p.collided[t], e["bearing"][t], e["distance"][t])
            else:
                fused[t] = memory.step(int(p.previous[t]), p.collided[t], e["bearing"][t], e["distance"][t],
                                       sb[t], sd[t])  # fmt: skip
        rows.append(fused)
    return np.concatenate(rows)


def fit(net: RelPoseNet, root: str, max_episodes: int) -> tuple[ErrorModel, int]:
    played, _ = load(root, max_episodes)
    (est,) = estimates(net, played, [p.goal for p in played])
    bearing, distance, _ = truth(played)
    joined = {k: np.concatenate([e[k] for e in est]) for k in est[0]}
    err_b = np.radians(degrees(joined["bearing"] - bearing))
    return fit_error_model(joined["resultant"], joined["distance"], err_b, joined["distance"] - distance), len(bearing)


def reliability_table(joined: dict, control: dict, bearing, distance, same_room) -> list[str]:
    err, ctl = degrees(joined["bearing"] - bearing), degrees(control["bearing"] - bearing)
    edges = np.quantile(joined["resultant"], [0.25, 0.5, 0.75])
    quarter = np.searchsorted(edges, joined["resultant"], side="right")
    c_quarter = np.searchsorted(edges, control["resultant"], side="right")
    lines = ["| true distance | goal in | pairs | share per quarter (low to high) | median bearing error (deg) by "
             "confidence quarter, low to high | shuffled control, same quarters |",
             "|---|---|---:|---|---|---|"]  # fmt: skip
    for low, high in BANDS:
        band = (distance >= low) & (distance < high)
        for name, where in (("same room", same_room), ("another room", ~same_room)):
            m = band & where
            if m.sum() < 20:
                continue
            share = " / ".join(f"{np.mean(quarter[m] == q):.2f}" for q in range(4))
            cells = [" / ".join(f"{np.median(x[m & (qs == q)]):.0f}" if (m & (qs == q)).sum() >= 5 else "-"
                                for q in range(4)) for x, qs in ((err, quarter), (ctl, c_quarter))]  # fmt: skip
            lines.append(f"| {low:g}-{high:g} m | {name} | {int(m.sum())} | {share} | {cells[0]} | {cells[1]} |")
    return lines


def calibration_table(model: ErrorModel, joined: dict, bearing, distance) -> list[str]:
    sb, sd = model.errors(joined["resultant"], joined["distance"])
    err_b, err_d = np.radians(degrees(joined["bearing"] - bearing)), np.abs(joined["distance"] - distance)
    lines = ["| predicted bearing error (deg) | pairs | seen: 68th pct (deg) | predicted distance error (m) | pairs | "
             "seen: 68th pct (m) |", "|---|---:|---:|---|---:|---:|"]  # fmt: skip
    rows = []
    for pred, seen, scale in ((sb, err_b, 180 / np.pi), (sd, err_d, 1.0)):
        edges = np.unique(np.quantile(pred, [0.2, 0.4, 0.6, 0.8]))
        binned = np.searchsorted(edges, pred, side="right")
        cells = []
        for k in range(len(edges) + 1):
            m = binned == k
            seen_error = np.quantile(seen[m], 0.68) * scale
            cells.append((f"{np.median(pred[m]) * scale:.2f}", int(m.sum()), f"{seen_error:.2f}"))
        rows.append(cells)
    for a, b in zip(*rows, strict=False):
        lines.append(f"| {a[0]} | {a[1]} | {a[2]} | {b[0]} | {b[1]} | {b[2]} |")
    return lines


def memory_table(fused: dict, control: dict, bearing, distance, same_room) -> list[str]:
    kinds = list(fused)
    lines = ["| true distance | goal in | frames | " + " | ".join(f"{k}: bearing (deg), distance (m)" for k in kinds)
             + " |", "|---|---|---:|" + "---|" * len(kinds)]  # fmt: skip
    groups = (("same room", same_room), ("another room", ~same_room), ("either", np.ones_like(same_room)))
    for low, high in BANDS:
        band = (distance >= low) & (distance < high)
        for name, where in groups:
            m = band & where
            if m.sum() < 20:
                continue
            cells = []
            for k in kinds:
                e = degrees(fused[k][m, 0] - bearing[m])
                c = degrees(control[k][m, 0] - bearing[m])
                d, dc = np.abs(fused[k][m, 1] - distance[m]), np.abs(control[k][m, 1] - distance[m])
                cells.append(f"{np.median(e):.0f} ({np.median(c):.0f}), {np.median(d):.2f} ({np.median(dc):.2f})")
            lines.append(f"| {low:g}-{high:g} m | {name} | {int(m.sum())} | " + " | ".join(cells) + " |")
    return lines


SIGHTED = 1.0  # metres: the confident memory's fused spread under which the goal counts as sighted


def sighting_table(played: list[Played], est: list[dict], model: ErrorModel, motion: Motion) -> list[str]:
    """By difficulty: how often the confident memory ever holds the goal to within :data:`SIGHTED` metres, how
    many steps that took, how far the goal then was, and the success rate with and without such a sighting."""
    rows = {}
    for p, e in zip(played, est, strict=True):
        sb, sd = model.errors(e["resultant"], e["distance"])
        memory, first = ConfidentGoalMemory(motion=motion), None
        for t in range(len(p.poses)):
            memory.step(int(p.previous[t]), p.collided[t], e["bearing"][t], e["distance"][t], sb[t], sd[t])
            if memory.spread() < SIGHTED:
                first = t
                break
        away = float(np.hypot(*(p.goal_pose[:2] - p.poses[first, :2]))) if first is not None else np.nan
        rows.setdefault(p.difficulty, []).append((first, away, p.success))
    lines = [f"| difficulty | episodes | sighted (fused spread < {SIGHTED:g} m) | median step of the first | goal "
             "then (m) | SR when sighted | SR when never sighted |", "|---|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for difficulty, r in sorted(rows.items()):
        seen = [x for x in r if x[0] is not None]
        never = [x for x in r if x[0] is None]
        sr = [f"{np.mean([x[2] for x in g]):.2f} ({len(g)})" if g else "-" for g in (seen, never)]
        step = f"{np.median([x[0] for x in seen]):.0f}" if seen else "-"
        away = f"{np.median([x[1] for x in seen]):.1f}" if seen else "-"
        lines.append(f"| {difficulty} | {len(r)} | {len(seen) / len(r):.2f} | {step} | {away} | {sr[0]} | {sr[1]} |")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", default="models/imagenav_relpose", help="the network (or an agent over it)")
    parser.add_argument("--fit", required=True, help="dataset of training-scene episodes the error model is fitted on")
    parser.add_argument("--dataset", help="the agent's own stored episodes (val-v1 or test-v1); none: fit only")
    parser.add_argument("--fit-episodes", type=int, default=150)
    parser.add_argument("--episodes", type=int, default=420)
    parser.add_argument("--model-out", help="write the fitted error model here (JSON)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    started = time.perf_counter()
    torch.set_num_threads(2)
    agent, _ = load_agent(args.checkpoint)
    net = getattr(agent, "relpose", agent).eval()
    model, fitted = fit(net, args.fit, args.fit_episodes)
    if args.model_out:
        Path(args.model_out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.model_out).write_text(json.dumps(model.to_dict(), indent=1) + "\n")
    if not args.dataset:
        print(json.dumps(model.to_dict(), indent=1))
        return
    played, motion = load(args.dataset, args.episodes)
    own, shuffled = estimates(net, played, [p.goal for p in played], shuffled_goals(played, args.seed))
    bearing, distance, same_room = truth(played)
    joined = {k: np.concatenate([e[k] for e in own]) for k in own[0]}
    control = {k: np.concatenate([e[k] for e in shuffled]) for k in shuffled[0]}
    frames = len(bearing)
    print(f"{args.checkpoint}: error model fitted on {fitted} pairs of {args.fit}; measured on {len(played)} episodes "
          f"({frames} frames) of {args.dataset}. Medians; goal-shuffled control in parentheses.\n")  # fmt: skip
    print("Reliability of the single-shot estimate:\n")
    print("\n".join(reliability_table(joined, control, bearing, distance, same_room)))
    print("\nCalibration of the fitted error model on these frames (bins of equal count by predicted error):\n")
    print("\n".join(calibration_table(model, joined, bearing, distance)))
    flat = uninformed_model(net.max_distance)
    kinds = {"single-shot": ("single", model), "fixed-rate (0.9)": ("fixed", model),
             "confident": ("confident", model), "confident, no confidence": ("confident", flat)}  # fmt: skip
    fused = {k: replay(kind, played, own, m, motion) for k, (kind, m) in kinds.items()}
    ctl = {k: replay(kind, played, shuffled, m, motion) for k, (kind, m) in kinds.items()}
    print("\nThe goal the agent would act on, by memory:\n")
    print("\n".join(memory_table(fused, ctl, bearing, distance, same_room)))
    print("\nWhen the goal is first held confidently (the confident memory's fused spread), and what follows:\n")
    print("\n".join(sighting_table(played, own, model, motion)))
    print(f"\n{time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()
