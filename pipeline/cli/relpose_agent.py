"""Train the learned ImageNav agent over a frozen relative-pose network: behaviour cloning on stored oracle
episodes, then DAgger.

  navpipe relpose-agent --config configs/relpose/agent.yaml --run runs/relpose_agent
  navpipe relpose-agent --config configs/relpose/agent.yaml --run runs/relpose_agent_bc dagger_iterations=0

Each checkpoint (0: behaviour cloning; k: after DAgger iteration k) plays as a policy:
``navpipe eval --checkpoint runs/relpose_agent/checkpoints/ckpt_000003 --split test``.
"""

from __future__ import annotations

import argparse

NAME = "relpose-agent"
HELP = "train a policy over a frozen relative-pose network (behaviour cloning, then DAgger)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help="YAML file under configs/relpose/ (default: AgentConfig's defaults)")
    parser.add_argument("--run", help="run folder to create (default runs/relpose_agent)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars or per-checkpoint lines")
    parser.add_argument("overrides", nargs="*", help="dotted overrides, e.g. epochs=4 dagger_iterations=0")


def config_sections() -> list[tuple[str, str, type]]:
    from pipeline.relpose.agent_train import AgentConfig

    return [("Agent config fields (AgentConfig)", "", AgentConfig)]


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pipeline.config import load_config, route_overrides
    from pipeline.relpose.agent_train import AgentConfig, train_agent

    cfg = load_config(AgentConfig, args.config, route_overrides(args.overrides, AgentConfig, None))
    root = Path(args.run or "runs/relpose_agent")
    last = train_agent(cfg, root, show_progress=not args.quiet)
    print(f"run {root}: last checkpoint {last}; logs in {root / 'logs.jsonl'}")
    return 0
