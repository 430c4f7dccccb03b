"""Where one actor's frame goes when the ImageNav agent plays: render, the rules, encoding, scoring, the agent, the
goal memory and the store, in milliseconds per frame, idle, on one process.

It plays ``--episodes`` episodes of the standard protocol's set (test-v1) with a checkpoint in one vector env of
``--envs`` worlds, exactly as an actor does (``pipeline.actors.actor.play``, storing MCAP), with a timer around
each part. The parts are timed where the code calls them, so their sum is close to the whole; ``other`` is what no
timer covers (the actor's own loop, info unbatching, the policy's glue).

  MUJOCO_GL=egl .venv/bin/python bench/profile_agent_frame.py --checkpoint models/imagenav --episodes 4
"""

from __future__ import annotations

import argparse
import functools
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

TIMES: dict[str, float] = defaultdict(float)


def timed(owner: object, name: str, label: str) -> None:
    """Wrap ``owner.name`` so every call adds its seconds to TIMES[label] (nested timers are subtracted by
    :func:`table`, which reports each part without the parts inside it)."""
    inner = getattr(owner, name)

    @functools.wraps(inner)
    def wrapper(*args, **kwargs):
        started = time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            TIMES[label] += time.perf_counter() - started

    setattr(owner, name, wrapper)


def instrument() -> None:
    """Timers around every part of an agent's frame, at the classes the actor and the policy call."""
    from pipeline.envs.imagenav import rules, vector
    from pipeline.envs.imagenav.env import Scene
    from pipeline.models.relpose import RelPoseNet
    from pipeline.models.relpose_agent import RelPoseAgent
    from pipeline.relpose import agent, memory, readout
    from pipeline.store.episode import EpisodeRecorder
    from pipeline.store.mcap_writer import McapShardWriter

    timed(vector.ImageNavVectorEnv, "step", "env.step (all)")
    timed(Scene, "render_poses", "render (GL + read-back)")
    timed(rules, "step", "rules (moves, oracle)")
    timed(vector, "world_infos", "info")
    timed(RelPoseNet, "encode", "encode (frozen net)")
    timed(RelPoseNet, "prepare", "prepare (frozen net)")
    timed(RelPoseNet, "score", "score (correlation)")
    timed(readout, "read_out", "read-out (softmax, peaks)")
    timed(memory.GoalMemory, "step", "goal memory")
    timed(agent, "context_vector", "context vector")
    timed(RelPoseAgent, "forward", "agent MLP (logits)")
    timed(RelPoseAgent, "value", "agent MLP (value)")
    timed(agent.RelPoseAgentPolicy, "act", "policy.act (all)")
    timed(EpisodeRecorder, "add_step", "store: add_step")
    timed(McapShardWriter, "add_episode", "store: write episode")


def table(frames: int, wall: float) -> str:
    """Milliseconds per frame for each part, the nested ones taken out of the ones that hold them."""
    t = dict(TIMES)
    step, act = t.pop("env.step (all)", 0.0), t.pop("policy.act (all)", 0.0)
    env_parts = ("render (GL + read-back)", "rules (moves, oracle)", "info")
    act_parts = [k for k in t if k not in env_parts and not k.startswith("store")]
    rows = [(k, t[k]) for k in env_parts]
    rows.append(("env.step, the rest", step - sum(t[k] for k in env_parts) + sum(0 for _ in ())))
    rows += [(k, t[k]) for k in act_parts]
    rows.append(("policy.act, the rest", act - sum(t[k] for k in act_parts)))
    rows += [(k, t[k]) for k in t if k.startswith("store")]
    rows.append(("other (actor loop, resets)", wall - sum(v for _, v in rows)))
    out = ["| part | ms / frame | share |", "|---|---:|---:|"]
    out += [f"| {k} | {1000 * v / frames:.2f} | {v / wall:.0%} |" for k, v in rows]
    out.append(f"| **whole frame** | **{1000 * wall / frames:.2f}** | {frames / wall:.0f} frames/s |")
    return "\n".join(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", default="models/imagenav")
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--envs", type=int, default=1, help="worlds in the actor's vector env")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (an actor of two uses one)")
    parser.add_argument("--override", nargs="*", default=[], help="env config key=value (e.g. geom_detail=low)")
    args = parser.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    from pipeline.actors.collect import CollectConfig, collect

    collecting = sys.modules["pipeline.actors.collect"]  # the module (pipeline.actors exports the function)
    from pipeline.checkpoints.folders import read_meta
    from pipeline.config import apply_overrides
    from pipeline.envs.imagenav.benchmark import standard_env_config

    env_config = standard_env_config(dict(read_meta(Path(args.checkpoint))["config"]["env_config"]))
    env_config = apply_overrides(env_config, args.override)
    out = Path(tempfile.mkdtemp(prefix="profile_agent_frame-")) / "ds"
    cfg = CollectConfig(env="imagenav", policy=args.checkpoint, episodes=args.episodes, actors=1,
                        envs_per_actor=args.envs, formats=("mcap",), out=str(out), split="test", first_index=0,
                        episodes_per_shard=args.episodes, env_config=env_config, in_process=True)  # fmt: skip
    walls: list[float] = []
    play = collecting.play  # the in-process collect's play, told to report its wall time
    collecting.play = lambda task, *a, **k: play(task, *a, on_played=walls.append, **k)
    instrument()
    result = collect(cfg, show_progress=False)
    frames = result.frames
    print(f"{args.checkpoint}: {args.episodes} episodes of test-v1, {args.envs} world(s), {frames} frames, "
          f"{args.threads} torch thread(s), env overrides {args.override or 'none'}\n")  # fmt: skip
    print(table(frames, walls[0]))


if __name__ == "__main__":
    main()
