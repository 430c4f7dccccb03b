"""Broken configs, checkpoints and trainer states give one clear message naming the file, not a traceback.

Each case must raise the project's NavpipeError (ConfigError for configs), which the CLI
prints as one line.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from pipeline.checkpoints.files import load_agent, load_trainer_state, save_checkpoint
from pipeline.config import ConfigError, load_config
from pipeline.errors import NavpipeError
from pipeline.models import ImageNavAgent
from pipeline.training.loop import Run, TrainConfig

ROOT = Path(__file__).resolve().parents[1]


def test_invalid_yaml_config_names_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("iterations: [1, 2\nppo: {clip_coef: 0.2\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml.*not valid YAML.*line"):
        load_config(TrainConfig, bad)


def test_invalid_yaml_override_names_the_override():
    with pytest.raises(ConfigError, match=r"iterations=\[1,"):
        load_config(TrainConfig, overrides=["iterations=[1,"])


def test_invalid_saved_run_config_names_the_file(tmp_path):
    (tmp_path / "config.yaml").write_text("iterations: : 3\n")
    with pytest.raises(ConfigError, match=r"config\.yaml.*not valid YAML"):
        Run.resume(tmp_path)
    (tmp_path / "config.yaml").write_text("- just\n- a list\n")
    with pytest.raises(ConfigError, match=r"config\.yaml.*mapping"):
        Run.resume(tmp_path)


def test_cli_prints_one_line_for_invalid_yaml(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("iterations: [1, 2\n")
    cmd = [sys.executable, "-m", "pipeline.cli", "train", "--config", str(bad), "--run", str(tmp_path / "run")]
    result = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stderr[-2000:]
    assert "Traceback" not in result.stderr and "bad.yaml" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr


@pytest.fixture
def checkpoint(tmp_path) -> Path:
    agent = ImageNavAgent(encoder="small_cnn", image_size=64, hidden_size=8)
    opt = torch.optim.Adam(agent.parameters())
    return save_checkpoint(tmp_path, 0, agent, trainer_state={"optimizer": opt.state_dict()})


@pytest.mark.parametrize(
    "content, problem",
    [
        ("{not json", "not valid JSON"),
        ("[1, 2]", "JSON object"),
        ('{"format": "navpipe-checkpoint-v1", "agent": "ImageNavAgent"}', "version"),
        ('{"format": "navpipe-checkpoint-v1", "version": 0, "agent": "ImageNavAgent", "agent_kwargs": 3}', "kwargs"),
    ],
)
def test_broken_meta_json_names_the_file(checkpoint, content, problem):
    (checkpoint / "meta.json").write_text(content)
    with pytest.raises(NavpipeError, match=rf"meta\.json.*{problem}"):
        load_agent(checkpoint)


def test_unknown_agent_kwargs_name_the_file(checkpoint):
    meta = (checkpoint / "meta.json").read_text().replace('"hidden_size": 8', '"hidden_size": 8, "no_such": 1')
    (checkpoint / "meta.json").write_text(meta)
    with pytest.raises(NavpipeError, match=r"meta\.json.*no_such"):
        load_agent(checkpoint)


@pytest.mark.parametrize("damage", ["truncate", "garbage"])
def test_broken_model_file_names_the_file(checkpoint, damage):
    model = checkpoint / "model.safetensors"
    data = model.read_bytes()
    model.write_bytes(data[: len(data) // 2] if damage == "truncate" else b"\x00\x01garbage" * 10)
    with pytest.raises(NavpipeError, match=r"model\.safetensors.*damaged"):
        load_agent(checkpoint)


class _Payload:
    """Unpickling this would run code (make a folder); a weights-only load must refuse it."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.mkdir, (str(self.marker),))


def test_pickle_payload_in_trainer_state_is_refused_with_a_message(checkpoint, tmp_path):
    marker = tmp_path / "code-ran"
    torch.save({"optimizer": {}, "payload": _Payload(marker)}, checkpoint / "trainer.pt")
    with pytest.raises(NavpipeError, match=r"trainer\.pt.*not only tensors.*delete"):
        load_trainer_state(checkpoint)
    assert not marker.exists(), "loading the trainer state ran pickled code"


def test_damaged_trainer_state_names_the_file(checkpoint):
    (checkpoint / "trainer.pt").write_bytes(b"not a torch file")
    with pytest.raises(NavpipeError, match=r"trainer\.pt.*damaged"):
        load_trainer_state(checkpoint)
