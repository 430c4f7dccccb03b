"""Train the learned ImageNav agent over a frozen relative-pose network: behaviour cloning on stored oracle
episodes, then DAgger.

  navpipe relpose-agent --config configs/relpose/agent.yaml --run runs/relpose_agent
  navpipe relpose-agent --config configs/relpose/agent.yaml --run runs/relpose_agent_bc dagger_iterations=0
  navpipe relpose-agent --resume runs/relpose_agent     # after a kill: goes on exactly from the last checkpoint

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
    parser.add_argument("--resume", metavar="RUN", help="continue the run in this folder from its last checkpoint")
    parser.add_argument("--quiet", action="store_true", help="no progress bars or per-checkpoint lines")
    parser.add_argument("overrides", nargs="*", help="dotted overrides, e.g. epochs=4 dagger_iterations=0")


def config_sections() -> list[tuple[str, str, type]]:
    """The agent's run config, then the env config its DAgger episodes play (env_config.*), for --help."""
    from pipeline.cli import env_sections
    from pipeline.training.relpose_agent import AgentConfig

    return [("Agent config fields (AgentConfig)", "", AgentConfig), *env_sections(("imagenav",))]


def run(args: argparse.Namespace) -> int:
    from pipeline.cli import run_stage
    from pipeline.training.relpose_agent import AgentConfig, load_run_config, train_agent

    return run_stage(args, AgentConfig, train_agent, load_run_config, "runs/relpose_agent")
