"""Checkpoints: atomic write, strict round trip, encoder loading by name, clear errors."""

import json

import pytest
import torch

from pipeline.checkpoints.files import load_agent, load_encoder, load_trainer_state, save_checkpoint
from pipeline.checkpoints.folders import latest_checkpoint
from pipeline.errors import NavpipeError
from pipeline.models import ImageNavAgent


def test_round_trip_and_latest(tmp_path):
    agent = ImageNavAgent(encoder="small_cnn", image_size=64, hidden_size=32)
    opt = torch.optim.Adam(agent.parameters(), lr=1e-3)
    save_checkpoint(tmp_path, 0, agent, config={"a": 1}, frames=10, trainer_state={"optimizer": opt.state_dict()})
    with torch.no_grad():
        agent.actor.weight.add_(1.0)
    path = save_checkpoint(tmp_path, 1, agent, frames=20)
    assert latest_checkpoint(tmp_path) == path
    loaded, ckpt = load_agent(tmp_path)  # the run folder resolves to its latest checkpoint
    assert ckpt.version == 1 and ckpt.meta["frames"] == 20
    for key, value in agent.state_dict().items():
        assert torch.equal(value, loaded.state_dict()[key]), key
    assert load_trainer_state(tmp_path / "checkpoints" / "ckpt_000000")["optimizer"]["param_groups"]
    assert not list((tmp_path / "checkpoints").glob(".tmp-*")), "no temporary folders left behind"


def test_encoder_loads_by_name_and_refuses_the_wrong_one(tmp_path):
    agent = ImageNavAgent(encoder="small_cnn", image_size=64, hidden_size=32)
    save_checkpoint(tmp_path, 3, agent)
    encoder, spec = load_encoder(tmp_path)
    assert spec["name"] == "small_cnn"
    assert torch.equal(
        encoder.state_dict()[next(iter(encoder.state_dict()))], next(iter(agent.encoder.state_dict().values()))
    )
    with pytest.raises(NavpipeError, match="resnet18_half"):
        load_encoder(tmp_path, expect="resnet18_half")


def test_not_a_checkpoint_and_foreign_weights(tmp_path):
    with pytest.raises(NavpipeError, match="not a navpipe checkpoint"):
        load_agent(tmp_path)
    agent = ImageNavAgent(encoder="small_cnn", image_size=64, hidden_size=32)
    path = save_checkpoint(tmp_path, 0, agent)
    meta = json.loads((path / "meta.json").read_text())
    meta["agent_kwargs"]["hidden_size"] = 64  # the weights no longer fit the recorded architecture
    (path / "meta.json").write_text(json.dumps(meta))
    with pytest.raises(NavpipeError, match="do not fit"):
        load_agent(path)
