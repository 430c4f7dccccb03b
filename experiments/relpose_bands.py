"""A relative-pose network's error beyond one room: bearing and distance error of (frame, its episode's goal)
pairs by true distance band and by whether the goal lies in the agent's room, each beside its goal-shuffled
control (the goal panorama of another scene: what the frame alone gives).

Usage: python experiments/relpose_bands.py --checkpoint models/imagenav_relpose \
    --dataset datasets/imagenav_oracle_full_test
Prints a markdown table; the dataset should hold held-out (test-scene) episodes of the task to measure.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pipeline.checkpoints.files import load_agent
from pipeline.envs.imagenav.apartment import LayoutConfig
from pipeline.envs.imagenav.env import load_apartment
from pipeline.relpose.geometry import relative_pose, to_strip
from pipeline.relpose.pairs import GOAL_VIEWS, POSE, VIEWS, FrameBank, shuffled_partners
from pipeline.store import RolloutDataset, dataset_root
from pipeline.training.relpose import degrees, predict

BANDS = ((0.0, 1.5), (1.5, 3.0), (3.0, 5.0), (5.0, 10.0))


def load(root: str, stride: int) -> tuple[FrameBank, np.ndarray, np.ndarray]:
    """Every ``stride``-th frame of each episode and its goal frame; for each frame, whether the goal is in its
    room, and the scene ids."""
    ds = RolloutDataset.open(dataset_root(root))
    cfg = ds.manifest.env_config
    layout = LayoutConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in cfg.get("layout", {}).items()})
    strips, poses, scenes, goal_of, same_room, total = [], [], [], [], [], 0
    for ep in ds.episodes(fields=[*VIEWS, *GOAL_VIEWS, POSE]):
        index = np.arange(0, len(ep), stride)
        views = np.stack([ep.data[v][index] for v in VIEWS], axis=1)
        goal = np.stack([ep.data[v][0] for v in GOAL_VIEWS])[None]
        strips.append(to_strip(np.concatenate([views, goal])))
        goal_pose = np.asarray(ep.meta["goal_pose"])
        poses.append(np.concatenate([ep.data[POSE][index], goal_pose[None]]))
        scene = int(ep.meta["scene_id"])
        apt = load_apartment(int(cfg.get("scene_seed", 0)), scene, layout)
        goal_room = apt.room_at(goal_pose[0], goal_pose[1])
        rooms = [apt.room_at(x, y) == goal_room for x, y, _ in ep.data[POSE][index]]
        same_room.append(np.array([*rooms, True]))
        scenes.append(np.full(len(index) + 1, scene, np.int64))
        goal_of.append(np.array([total + len(index)] * len(index) + [-1]))
        total += len(index) + 1
    bank = FrameBank(np.concatenate(strips), np.concatenate(poses).astype(np.float64), np.concatenate(scenes),
                     np.concatenate(goal_of))  # fmt: skip
    return bank, np.concatenate(same_room), np.concatenate(scenes)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", default="models/imagenav_relpose")
    parser.add_argument("--dataset", default="datasets/imagenav_oracle_full_test")
    parser.add_argument("--stride", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    started = time.perf_counter()
    net, _ = load_agent(args.checkpoint)
    bank, same_room, _ = load(args.dataset, args.stride)
    a = np.flatnonzero(bank.goal_of >= 0)
    b = bank.goal_of[a]
    pred, shuffled = predict(net, bank, [(a, b), (a, shuffled_partners(bank, a, b, args.seed))])
    bearing, distance, _ = relative_pose(bank.poses[a], bank.poses[b])
    err_b, err_d = degrees(pred["bearing"] - bearing), np.abs(pred["distance"] - distance)
    ctl_b, ctl_d = degrees(shuffled["bearing"] - bearing), np.abs(shuffled["distance"] - distance)
    print(f"{args.checkpoint} on {args.dataset}: {len(a)} pairs (frame, its goal), every {args.stride}th frame; "
          f"median errors, goal-shuffled control in parentheses\n")  # fmt: skip
    print("| true distance | goal in | pairs | bearing error (deg) | within 20 deg | distance error (m) |")
    print("|---|---|---:|---:|---:|---:|")
    groups = [("same room", same_room[a]), ("another room", ~same_room[a]), ("either", np.ones(len(a), bool))]
    for low, high in BANDS:
        band = (distance >= low) & (distance < high)
        for name, where in groups:
            m = band & where
            if m.sum() < 5:
                continue
            cells = [
                f"{np.median(err_b[m]):.1f} ({np.median(ctl_b[m]):.1f})",
                f"{np.mean(err_b[m] <= 20):.2f} ({np.mean(ctl_b[m] <= 20):.2f})",
                f"{np.median(err_d[m]):.2f} ({np.median(ctl_d[m]):.2f})",
            ]
            print(f"| {low:g}-{high:g} m | {name} | {int(m.sum())} | " + " | ".join(cells) + " |")
    print(f"\n{time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()
