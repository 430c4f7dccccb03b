"""The learner's ``device``: cpu and auto on a CPU machine update exactly as before, cuda without CUDA
and bogus names are refused, checkpoints load on the CPU, and (on a CUDA machine) cuda matches the CPU."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import yaml

from pipeline.algos.tasks import IMAGENAV_GOALS, IMAGENAV_VIEWS
from pipeline.algos.trainer import Learner, resolve_device
from pipeline.checkpoints.files import load_agent, load_trainer_state, save_checkpoint
from pipeline.config import ConfigError, load_config, to_dict
from pipeline.store import Episode
from pipeline.training.loop import Run, TrainConfig, build_agent

SIZE = 64  # the smallest image size the encoders take
SMALL = ["model.hidden_size=32", "episodes_per_iteration=4"]
BC = [*SMALL, "model.aux_head=true", "model.memory=none", "ppo.learning_rate=3e-3"]
needs_cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")


def episode(rng: np.random.Generator, steps: int, index: int) -> Episode:
    """A synthetic ImageNav episode with every field the PPO update, SSL and BC (with aux labels) read."""
    goal = rng.integers(0, 256, (4, SIZE, SIZE, 3), dtype=np.uint8)
    success = np.zeros((steps, 1), bool)
    data = {
        **{k: rng.integers(0, 256, (steps, SIZE, SIZE, 3), dtype=np.uint8) for k in IMAGENAV_VIEWS},
        **{k: np.broadcast_to(goal[v], (steps, SIZE, SIZE, 3)) for v, k in enumerate(IMAGENAV_GOALS)},
        "action": rng.integers(0, 4, (steps, 1)).astype(np.int64),
        "next.terminated": np.eye(1, steps, steps - 1, dtype=bool).T & (index % 2 == 0),
        "next.truncated": np.eye(1, steps, steps - 1, dtype=bool).T & (index % 2 == 1),
        "policy.log_prob": np.full((steps, 1), -np.log(4), np.float32),
        "info.success": success,
        "info.geodesic_distance": rng.uniform(1, 3, (steps, 1)).astype(np.float32),
        "info.goal_distance": rng.uniform(0, 3, (steps, 1)).astype(np.float32),
        "info.goal_bearing": rng.uniform(-3, 3, (steps, 1)).astype(np.float32),
    }
    meta = {
        "steps": steps,
        "seed": 0,
        "seed_index": index,
        "augmentation_seed": 1000 + index,
        "final_info": {"success": index % 2 == 0, "geodesic_distance": 0.5},
    }
    return Episode(data=data, meta=meta)


@pytest.fixture(scope="module")
def episodes() -> list[Episode]:
    rng = np.random.default_rng(0)
    return [episode(rng, steps, i) for i, steps in enumerate((5, 3, 6, 2))]


def learner(*overrides: str) -> Learner:
    cfg = load_config(TrainConfig, overrides=list(overrides))
    return Learner(build_agent(cfg, SIZE), cfg, {}, "imagenav")


def weights(learner_: Learner) -> dict[str, torch.Tensor]:
    return {k: v.detach().cpu() for k, v in learner_.agent.state_dict().items()}


def assert_same_weights(a: Learner, b: Learner, atol: float = 0.0) -> None:
    wa, wb = weights(a), weights(b)
    assert wa.keys() == wb.keys()
    for name in wa:
        torch.testing.assert_close(wa[name], wb[name], atol=atol, rtol=0.0, msg=name)


def ppo_and_bc(learner_: Learner, episodes: list[Episode]) -> tuple[dict, dict]:
    """One PPO update, then one BC step; with the agent's aux head, plus the aux loss on the episodes and on
    panorama pairs (two of the episodes stand in for them)."""
    aux = learner_.agent.aux is not None
    bc = learner_.imitation_step(episodes, episodes[:2] if aux else (), 1.0, 0.5 if aux else 0.0)
    return learner_.update(episodes), bc


@pytest.mark.parametrize("device", ["cpu", "auto"])
def test_cpu_and_auto_update_bit_for_bit_as_the_default(episodes, device, monkeypatch):
    """The default learner is the CPU code path; cpu, and auto on a machine without CUDA, step exactly as it."""
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    for extra in (SMALL, [*SMALL, "ssl.enabled=true", "ssl.batch_size=4"], BC):
        reference = learner(*extra)
        chosen = learner(*extra, f"device={device}")
        assert reference.device == chosen.device == torch.device("cpu")
        stats = ppo_and_bc(chosen, episodes)
        assert stats == ppo_and_bc(reference, episodes), extra
        assert_same_weights(chosen, reference)
        assert all(type(v) in (float, int) for part in stats for v in part.values()), stats


def test_cuda_without_cuda_is_refused_naming_the_field(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    cfg = load_config(TrainConfig, overrides=[*SMALL, "device=cuda"])  # the config itself loads (to be read)
    for spec in ("cuda", "cuda:0"):
        with pytest.raises(ConfigError, match=r"device=cuda.*device=cpu"):
            resolve_device(spec)
    with pytest.raises(ConfigError, match="device"):
        Learner(build_agent(cfg, SIZE), cfg, {}, "imagenav")
    assert resolve_device("auto") == torch.device("cpu")


@pytest.mark.parametrize("spec", ["gpu", "CPU", "cuda:", "cuda:x", "cuda:-1", "mps", "", "0"])
def test_a_bogus_device_is_refused(spec):
    with pytest.raises(ConfigError, match="device"):
        load_config(TrainConfig, overrides=[f"device={spec!r}"])
    with pytest.raises(ConfigError, match="device"):
        resolve_device(spec)


def test_a_learners_checkpoint_loads_on_the_cpu_and_resumes_exactly(episodes, tmp_path):
    first = learner(*SMALL, "device=auto")
    first.update(episodes)
    ckpt = save_checkpoint(tmp_path, 1, first.agent, config=to_dict(first.cfg), trainer_state=first.trainer_state())
    state = torch.load(ckpt / "trainer.pt", map_location="cpu", weights_only=True)
    assert all(t.device.type == "cpu" for t in state["optimizer"]["state"][0].values())
    agent, _ = load_agent(ckpt)
    assert all(p.device.type == "cpu" for p in agent.parameters())
    resumed = Learner(agent, first.cfg, {}, "imagenav")
    resumed.load_trainer_state(load_trainer_state(ckpt))
    assert resumed.update(episodes) == first.update(episodes)
    assert_same_weights(resumed, first)


def test_a_run_config_saved_before_the_field_resumes_on_the_cpu(tmp_path):
    old = to_dict(load_config(TrainConfig, overrides=SMALL))
    del old["device"]
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(old, sort_keys=False))
    run = Run.resume(tmp_path)
    assert run.cfg.device == "cpu" and to_dict(run.cfg) == to_dict(load_config(TrainConfig, overrides=SMALL))


@needs_cuda
def test_one_ppo_update_on_cuda_matches_the_cpu(episodes, tmp_path, monkeypatch):
    """Same seed, same episodes: the update's losses and weights agree to 1e-4 (TF32 off, as the CPU has none)."""
    monkeypatch.setattr(torch.backends.cuda.matmul, "allow_tf32", False)
    monkeypatch.setattr(torch.backends.cudnn, "allow_tf32", False)
    cpu, gpu = learner(*SMALL), learner(*SMALL, "device=cuda")
    assert next(gpu.agent.parameters()).is_cuda
    a, b = cpu.update(episodes), gpu.update(episodes)
    assert a.keys() == b.keys() and a["frames"] == b["frames"]
    for key in a:
        assert a[key] == pytest.approx(b[key], abs=1e-4, nan_ok=True), key
    assert_same_weights(gpu, cpu, atol=1e-4)
    ckpt = save_checkpoint(tmp_path, 1, gpu.agent, trainer_state=gpu.trainer_state())
    state = torch.load(ckpt / "trainer.pt", weights_only=True)  # no map_location: it holds CPU tensors only
    assert all(t.device.type == "cpu" for t in state["optimizer"]["state"][0].values())
    assert all(p.device.type == "cpu" for p in load_agent(ckpt)[0].parameters())
