"""Every `navpipe` command in the README parses, and every config it names exists and loads.

The commands themselves run in the tests of their stages and in the main job (`navpipe demo`); this test keeps
the README from drifting away from the CLI.
"""

import re
import shlex
from pathlib import Path

import pytest

from pipeline.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def readme_commands() -> list[str]:
    blocks = re.findall(r"```bash\n(.*?)```", README, flags=re.S)
    lines = [line.split("#")[0].strip() for block in blocks for line in block.splitlines()]
    return [line for line in lines if line.startswith("navpipe ")]


def test_readme_shows_the_stages():
    commands = {c.split()[1] for c in readme_commands()}
    assert {"collect", "validate", "export", "train", "eval", "probe", "report", "render"} <= commands


@pytest.mark.parametrize("command", readme_commands())
def test_readme_command_parses(command):
    argv = shlex.split(command)[1:]
    if argv == ["--help"]:
        return
    args = build_parser().parse_args(argv)
    config = getattr(args, "config", None)
    if config:
        assert (ROOT / config).is_file(), config


@pytest.mark.parametrize("path", sorted(set(re.findall(r"configs/[\w/]+\.yaml", README))))
def test_readme_configs_exist(path):
    assert (ROOT / path).is_file() or "{" in path, path


def test_train_configs_load():
    from pipeline.config import load_config
    from pipeline.training.loop import Run, TrainConfig

    for path in sorted((ROOT / "configs" / "train").glob("*.yaml")):
        cfg = load_config(TrainConfig, path)
        Run(ROOT / "runs" / "never-created", cfg)  # resolves and validates the env config too


def test_relpose_configs_load():
    """Every configs/relpose file is a config of its stage: the networks' (relpose) or the agents' (relpose-agent)."""
    from pipeline.config import load_config
    from pipeline.training.relpose import RelPoseConfig
    from pipeline.training.relpose_agent import AgentConfig

    paths = sorted((ROOT / "configs" / "relpose").glob("*.yaml"))
    assert len(paths) > 10
    for path in paths:
        load_config(AgentConfig if path.name.startswith("agent") else RelPoseConfig, path)
