"""How much command noise the IceMaze trot gait takes before the robot falls, and how well it tracks steady walks.

Falls: each episode commands a steady base command (by default a walk at vx 0.3 m/s) plus i.i.d. Gaussian noise of
standard deviation ``std`` on all three command components, drawn anew at every 0.75 s step (what a Gaussian policy
with a constant ``log_std`` does); commands are clipped to the env's box as usual. The table gives the share of
episodes in which the robot fell within ``--steps`` steps and the median step of the fall.

Tracking: steady forward commands on the flat bottom hall; the speed walked along the heading after the first
``TRACK_SKIP`` steps (spin-up and filter lag), against the command (the gait's goal: within 5% for 0.2-0.6 m/s).

The env's command filter and the gait's trunk-level feedback are on by default; ``--filter off`` and
``--level off`` are the ablations (the gait gets the raw command; the open-loop trot).

    MUJOCO_GL=egl .venv/bin/python experiments/icemaze_command_noise.py [--episodes 8] [--steps 40] [--filter off]
    MUJOCO_GL=egl .venv/bin/python experiments/icemaze_command_noise.py --base 0.3,0,0 0,0,0.5 0,0.15,0 --std 0.5
"""

from __future__ import annotations

import argparse
import math

import gymnasium as gym
import numpy as np

import pipeline  # noqa: F401

TRACK_START = (0.6, 0.75, 0.0)  # bottom hall, facing east: 6 m of flat dry floor
TRACK_SKIP = 4  # steps (3 s) left out of the tracking measurement: spin-up, filter lag, drift correction settling
TRACK_STEPS = 10  # steps walked in all; 0.6 m/s for 7.5 s stays inside the hall
# Measured over 6 steps = 4.5 s = 15 trot periods: whole strides, so the within-stride sway does not bias it.
TRACK_SPEEDS = (0.2, 0.3, 0.4, 0.5, 0.6)
TRACK_TOLERANCE = 0.05  # the gait's goal: steady forward commands tracked within 5%


def falls(env: gym.Env, base: np.ndarray, std: float, episodes: int, steps: int, seed: int) -> list[int | None]:
    """Step of the first fall per episode (None: did not fall)."""
    rng = np.random.default_rng(seed)
    out: list[int | None] = []
    for episode in range(episodes):
        env.reset(seed=seed + episode)
        fell = None
        for t in range(steps):
            action = base + std * rng.standard_normal(3)
            _, _, terminated, truncated, info = env.step(action)
            if info["fell"]:
                fell = t + 1
                break
            if terminated or truncated:
                break
        out.append(fell)
    return out


def tracked_speed(env: gym.Env, vx: float, seed: int = 0) -> float:
    """Forward speed (m/s) walked along the heading under a steady ``vx`` command, after the spin-up."""
    _, info = env.reset(seed=seed, options={"start_pose": TRACK_START})
    poses = [info["pose"]]
    for _ in range(TRACK_STEPS):
        _, _, terminated, truncated, info = env.step(np.array([vx, 0.0, 0.0], dtype=np.float32))
        poses.append(info["pose"])
        if terminated or truncated:
            break
    first, last = poses[TRACK_SKIP], poses[-1]
    heading = first[2]
    seconds = (len(poses) - 1 - TRACK_SKIP) * env.unwrapped.config.control_dt
    return float((last[:2] - first[:2]) @ [math.cos(heading), math.sin(heading)] / seconds)


def falls_table(env: gym.Env, bases: list[np.ndarray], stds: list[float], episodes: int, steps: int) -> str:
    rows = ["| base command | noise std (log std) | fell | median step of the fall |", "|---|---:|---:|---:|"]
    for base in bases:
        for std in stds:
            steps_fallen = falls(env, base, std, episodes, steps, seed=0)
            fallen = [s for s in steps_fallen if s is not None]
            median = f"{np.median(fallen):.0f}" if fallen else "-"
            log_std = f"{np.log(std):.2f}" if std > 0 else "-inf"
            name = ", ".join(f"{v:g}" for v in base)
            rows.append(f"| ({name}) | {std:.2f} ({log_std}) | {len(fallen)}/{len(steps_fallen)} | {median} |")
    return "\n".join(rows)


def tracking_table(env: gym.Env) -> str:
    rows = ["| command vx (m/s) | walked (m/s) | error | within 5% |", "|---:|---:|---:|---|"]
    for vx in TRACK_SPEEDS:
        speed = tracked_speed(env, vx)
        error = speed / vx - 1
        within = "yes" if abs(error) <= TRACK_TOLERANCE else "NO"
        rows.append(f"| {vx:.1f} | {speed:.3f} | {100 * error:+.1f}% | {within} |")
    return "\n".join(rows)


def parse_base(text: str) -> np.ndarray:
    values = [float(v) for v in text.split(",")]
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"base command {text!r} must be vx,vy,yaw_rate")
    return np.array(values)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--std", type=float, nargs="+", default=[0.0, 0.1, 0.2, 0.3, 0.37, 0.5, 1.0])
    parser.add_argument("--base", type=parse_base, nargs="+", default=[np.array([0.3, 0.0, 0.0])])
    parser.add_argument("--filter", choices=["on", "off"], default="on", help="the env's command filter")
    parser.add_argument("--level", choices=["on", "off"], default="on", help="the gait's trunk-level feedback")
    parser.add_argument("--no-tracking", action="store_true", help="skip the steady-walk tracking table")
    args = parser.parse_args()
    # Images are not part of this measurement; skipping them makes it ~2x faster.
    env = gym.make(
        "navpipe/IceMaze-v0",
        max_steps=args.steps,
        command_filter=args.filter,
        level_feedback=args.level == "on",
        render_images=False,
    )
    print(
        f"\ncommand filter {args.filter}, level feedback {args.level}; "
        f"{args.episodes} episodes per row, at most {args.steps} steps\n"
    )
    print(falls_table(env, args.base, args.std, args.episodes, args.steps))
    if not args.no_tracking:
        print(f"\nsteady forward walks from {TRACK_START}, speed over steps {TRACK_SKIP}-{TRACK_STEPS}\n")
        print(tracking_table(env))
    env.close()


if __name__ == "__main__":
    main()
