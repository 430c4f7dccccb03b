"""The learner's augmentation threads follow its config (``augment_threads``), not OMP_WAIT_POLICY: a learner
built in a notebook runs the same code as one under ``navpipe train``, which sets PASSIVE for OpenMP itself."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_learner_device import SIZE, episode  # tests/ is on sys.path (rootdir conftest, no package)

from pipeline.algos.augment import ImageAugment
from pipeline.algos.trainer import Learner
from pipeline.config import ConfigError, load_config
from pipeline.training.loop import TrainConfig, build_agent

SMALL = ["model.hidden_size=32", "episodes_per_iteration=4", "ppo.update_epochs=1"]
POLICIES = ["PASSIVE", "ACTIVE", None]  # None: unset, as in a notebook


@pytest.fixture
def seen(monkeypatch) -> list[int]:
    """The intra-op thread count of every augmentation call from now on."""
    out: list[int] = []
    inner = ImageAugment._apply
    monkeypatch.setattr(ImageAugment, "_apply", lambda *a: out.append(torch.get_num_threads()) or inner(*a))
    return out


def augment_thread_counts(monkeypatch, seen: list[int], policy: str | None, *overrides: str) -> set[int]:
    """The intra-op thread counts seen by every augmentation of one PPO (+ SSL) update on 2 threads, with
    OMP_WAIT_POLICY=``policy`` (None: unset) and the config ``overrides``."""
    if policy is None:
        monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    else:
        monkeypatch.setenv("OMP_WAIT_POLICY", policy)
    seen.clear()
    cfg = load_config(TrainConfig, overrides=[*SMALL, "ssl.enabled=true", "ssl.batch_size=4", *overrides])
    rng = np.random.default_rng(0)
    episodes = [episode(rng, steps, i) for i, steps in enumerate((4, 3, 5, 2))]
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        Learner(build_agent(cfg, SIZE), cfg, {}, "imagenav").update(episodes)
        assert torch.get_num_threads() == 2  # the learner's own thread count is given back
    finally:
        torch.set_num_threads(before)
    assert len(seen) >= 2  # the weak augmentation of the update and SSL's strong one
    return set(seen)


@pytest.mark.parametrize("policy", POLICIES)
def test_a_notebook_learner_augments_on_the_threads_navpipe_train_uses(monkeypatch, seen, policy):
    """navpipe train sets OMP_WAIT_POLICY=PASSIVE; a learner built in-process under any other policy, with the
    same (default) config, augments on the same one thread."""
    under_cli = augment_thread_counts(monkeypatch, seen, "PASSIVE")
    assert augment_thread_counts(monkeypatch, seen, policy) == under_cli == {1}


@pytest.mark.parametrize("policy", POLICIES)
def test_augment_threads_all_splits_the_augmentation_whatever_the_wait_policy(monkeypatch, seen, policy):
    assert augment_thread_counts(monkeypatch, seen, policy, "augment_threads=all") == {2}


def test_an_unknown_augment_threads_is_refused_naming_the_choices():
    with pytest.raises(ConfigError, match="augment_threads"):
        load_config(TrainConfig, overrides=["augment_threads=many"])
