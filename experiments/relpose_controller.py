"""Tune the relative-pose controller on training scenes: SR and SPL of the controller over the true pose or a
relpose checkpoint's estimate, for controller settings given on the command line. Held-out figures come from
``navpipe eval`` instead (the store keeps those episodes); this plays in memory and stores nothing.

  MUJOCO_GL=egl .venv/bin/python experiments/relpose_controller.py --policy true --episodes 100
  MUJOCO_GL=egl .venv/bin/python experiments/relpose_controller.py --policy runs/relpose_correlation \
      --episodes 100 stop_distance=0.7 escape_turns=9
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import gymnasium as gym
import numpy as np

import pipeline  # noqa: F401  (registers the envs)
from pipeline.checkpoints.files import load_agent
from pipeline.checkpoints.folders import resolve_checkpoint
from pipeline.config import apply_overrides, from_dict
from pipeline.envs import IMAGENAV_ID
from pipeline.relpose.controller import ControllerConfig, RelPosePolicy, TruePosePolicy
from pipeline.training.relpose import CPU_TASK


def play(policy, episodes: int, split: str, seed: int, num_envs: int = 8) -> dict[str, float]:
    """SR / SPL / mean steps of ``policy`` over ``episodes`` episodes of the CPU task's ``split``."""
    config = {**CPU_TASK, "split": split, "geom_detail": "low"}
    envs = gym.make_vec(IMAGENAV_ID, num_envs, vectorization_mode="vector_entry_point", config=config)
    obs, info = envs.reset(seed=seed)
    for i in range(num_envs):
        policy.reset(i, seed + i)
    infos = [{k: v[i] for k, v in info.items() if not k.startswith("_")} for i in range(num_envs)]
    results, started, restarting = [], num_envs, np.zeros(num_envs, bool)
    while len(results) < episodes:
        actions = policy.act(obs, infos).actions
        obs, _, term, trunc, info = envs.step(actions)
        infos = [{k: v[i] for k, v in info.items() if not k.startswith("_")} for i in range(num_envs)]
        for i in np.flatnonzero(restarting):  # this step was the autoreset: obs is the new episode's first
            policy.reset(int(i), seed + started)
            started += 1
        restarting = term | trunc
        for i in np.flatnonzero(restarting):
            info_i = infos[i]
            results.append((bool(info_i["success"]), float(info_i["spl"]), int(info_i["steps"]),
                            bool(term[i]) and not info_i["success"], float(info_i["geodesic_distance"])))  # fmt: skip
    envs.close()
    r = np.array(results[:episodes], dtype=float)
    wrong = r[:, 3] > 0  # stopped outside the success radius
    return {
        "sr": r[:, 0].mean(), "spl": r[:, 1].mean(), "steps": r[:, 2].mean(), "wrong_stop": wrong.mean(),
        "wrong_stop_distance": float(np.median(r[wrong, 4])) if wrong.any() else 0.0,
        "timeout": 1 - r[:, 0].mean() - wrong.mean(),
        "timeout_within_1m": float(np.mean((r[:, 0] == 0) & ~wrong & (r[:, 4] <= 1.0))),
    }  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="true", help="'true' (the true relative pose) or a relpose checkpoint")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--split", default="train", help="tune on train; held-out numbers come from navpipe eval")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("overrides", nargs="*", help="controller fields, e.g. stop_distance=0.7")
    args = parser.parse_args()
    if args.policy == "true":
        cfg = from_dict(ControllerConfig, apply_overrides({}, args.overrides))
        policy = TruePosePolicy(8, cfg)
    else:
        path = resolve_checkpoint(args.policy)
        net, ckpt = load_agent(path)
        base = dataclasses.asdict(ControllerConfig(**ckpt.meta["config"].get("controller", {})))
        ckpt.meta["config"]["controller"] = apply_overrides(base, args.overrides)
        policy = RelPosePolicy(net, ckpt, path, 8)
    t0 = time.monotonic()
    result = play(policy, args.episodes, args.split, args.seed)
    print(f"{args.policy} {' '.join(args.overrides)}: SR {result['sr']:.2f} SPL {result['spl']:.2f} "
          f"steps {result['steps']:.1f}; stopped short {result['wrong_stop']:.2f} (median "
          f"{result['wrong_stop_distance']:.2f} m away), timed out {result['timeout']:.2f} "
          f"({result['timeout_within_1m']:.2f} within 1 m) "
          f"({time.monotonic() - t0:.0f} s)")  # fmt: skip


if __name__ == "__main__":
    main()
