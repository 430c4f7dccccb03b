"""Encoders, value heads, both agents: shapes, goal encoded once, sequence evaluation == step-by-step."""

from __future__ import annotations

import math

import pytest
import torch

from pipeline.config import ConfigError
from pipeline.models import IceMazeAgent, ImageNavAgent, build_encoder
from pipeline.models.value_heads import HLGaussValueHead, build_value_head, hl_gauss_target

V, SIZE = 4, 64


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


# -------------------- encoders
@pytest.mark.parametrize(("name", "dim"), [("small_cnn", 128), ("resnet18_half", 256)])
@pytest.mark.parametrize("size", [64, 128])
def test_encoders_return_pooled_features_for_uint8_and_float(name, dim, size):
    torch.manual_seed(0)
    encoder = build_encoder(name, image_size=size)
    assert encoder.feature_dim == dim
    images = torch.randint(0, 256, (2, 3, size, size), dtype=torch.uint8, generator=_gen(0))
    feats = encoder(images)
    assert feats.shape == (2, dim)
    torch.testing.assert_close(encoder(images.float() / 255.0), feats)


def test_resnet18_half_has_half_width_channels():
    encoder = build_encoder("resnet18_half")
    widths = [m.out_channels for m in encoder.modules() if isinstance(m, torch.nn.Conv2d) and m.kernel_size == (3, 3)]
    assert sorted(set(widths)) == [32, 64, 128, 256]
    assert not any(isinstance(m, torch.nn.modules.batchnorm._BatchNorm) for m in encoder.modules())


def test_build_encoder_rejects_unknown_names_and_sizes():
    with pytest.raises(ConfigError, match="encoder="):
        build_encoder("vit")
    with pytest.raises(ConfigError, match="image_size"):
        build_encoder("small_cnn", image_size=96)


# -------------------- value heads
def test_hl_gauss_target_sums_to_one_and_its_expectation_recovers_the_value():
    head = HLGaussValueHead(8, v_min=-10.0, v_max=10.0, num_bins=51)
    assert head.sigma == pytest.approx(0.75 * 20.0 / 51)
    y = torch.linspace(-9.0, 9.0, 101)
    target = hl_gauss_target(y, head.bin_edges, head.sigma)
    assert target.shape == (101, 51)
    torch.testing.assert_close(target.sum(-1), torch.ones(101))
    assert (target >= 0).all()
    torch.testing.assert_close(head.value(torch.log(target)), y, atol=1e-3, rtol=0)
    far = hl_gauss_target(torch.tensor([1e3, -1e3]), head.bin_edges, head.sigma)  # clamped to the support
    torch.testing.assert_close(far.sum(-1), torch.ones(2))


def test_hl_gauss_loss_is_minimised_by_the_target():
    head = HLGaussValueHead(8, v_min=-2.0, v_max=2.0, num_bins=21)
    y = torch.tensor([0.3, -1.1])
    target = hl_gauss_target(y, head.bin_edges, head.sigma)
    best = head.loss(torch.log(target.clamp_min(1e-30)), y)
    entropy = -(target * torch.log(target.clamp_min(1e-30))).sum(-1)
    torch.testing.assert_close(best, entropy, atol=1e-5, rtol=0)
    assert (head.loss(torch.randn(2, 21, generator=_gen(0)), y) > best).all()


def test_value_head_config_errors():
    with pytest.raises(ConfigError, match="value_head"):
        build_value_head("quantile", 8)
    with pytest.raises(ConfigError, match="v_max"):
        build_value_head("hl_gauss", 8, v_min=1.0, v_max=1.0)


# -------------------- ImageNav agent
class _CountingEncoder(torch.nn.Module):
    """Wraps an encoder and counts the images it sees."""

    def __init__(self, inner: torch.nn.Module) -> None:
        super().__init__()
        self.inner, self.feature_dim, self.images_seen = inner, inner.feature_dim, 0

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self.images_seen += x.shape[0]
        return self.inner(x)


def _imagenav_rollout(agent: ImageNavAgent, obs: torch.Tensor, goal: torch.Tensor, lengths: list[int]):
    """Act step by step for B episodes of different lengths, as actors do; return what they would store."""
    b, t_max = obs.shape[:2]
    gen = _gen(0)
    actions = torch.zeros(b, t_max, dtype=torch.long)
    log_probs, values = torch.zeros(b, t_max), torch.zeros(b, t_max)
    with torch.no_grad():
        goal_features = agent.encode_goal(goal)  # once per episode
        hidden = agent.initial_state(b)
        for t in range(t_max):
            out = agent.act(obs[:, t], goal_features, hidden, torch.full((b,), t == 0), generator=gen)
            hidden = out.hidden
            actions[:, t], log_probs[:, t], values[:, t] = out.action, out.log_prob, out.value
    mask = torch.arange(t_max).unsqueeze(0) < torch.tensor(lengths).unsqueeze(1)
    return actions, log_probs * mask, values * mask, mask


@pytest.mark.parametrize("value_head", ["scalar", "hl_gauss"])
def test_imagenav_sequence_evaluation_equals_step_by_step_acting(value_head):
    torch.manual_seed(0)
    agent = ImageNavAgent(encoder="small_cnn", hidden_size=64, value_head=value_head).eval()
    lengths = [5, 3]
    obs = torch.randint(0, 256, (2, 5, V, 3, SIZE, SIZE), dtype=torch.uint8, generator=_gen(1))
    goal = torch.randint(0, 256, (2, V, 3, SIZE, SIZE), dtype=torch.uint8, generator=_gen(2))
    actions, log_probs, values, mask = _imagenav_rollout(agent, obs, goal, lengths)
    obs[1, 3:] = 0  # padding content must not matter
    actions[1, 3:] = -1
    with torch.no_grad():
        out = agent.evaluate_actions(obs, agent.encode_goal(goal), actions, mask)
    torch.testing.assert_close(out.log_prob, log_probs, atol=1e-5, rtol=0)
    torch.testing.assert_close(out.value, values, atol=1e-5, rtol=0)
    assert out.logits.shape == (2, 5, 4) and out.entropy.shape == (2, 5)
    assert (out.entropy[mask] > 0).all() and (out.entropy[~mask] == 0).all()


def test_imagenav_goal_is_encoded_once_and_padding_is_not_encoded():
    agent = ImageNavAgent(encoder="small_cnn", hidden_size=32)
    agent.encoder = _CountingEncoder(agent.encoder)
    obs = torch.randint(0, 256, (2, 6, V, 3, SIZE, SIZE), dtype=torch.uint8, generator=_gen(1))
    goal = torch.randint(0, 256, (2, V, 3, SIZE, SIZE), dtype=torch.uint8, generator=_gen(2))
    _imagenav_rollout(agent, obs, goal, [6, 6])
    assert agent.encoder.images_seen == 2 * V + 2 * 6 * V  # goal once per episode, one panorama per step
    agent.encoder.images_seen = 0
    mask = torch.tensor([[1, 1, 1, 1, 1, 1], [1, 1, 0, 0, 0, 0]], dtype=torch.bool)
    out = agent.evaluate_actions(obs, agent.encode_goal(goal), torch.zeros(2, 6, dtype=torch.long), mask)
    assert agent.encoder.images_seen == 2 * V + 8 * V
    out.log_prob.sum().backward()  # gradients reach the shared encoder through both paths
    assert all(p.grad is not None for p in agent.encoder.parameters())


def test_imagenav_episode_start_resets_the_hidden_state():
    torch.manual_seed(0)
    agent = ImageNavAgent(encoder="small_cnn", hidden_size=32).eval()
    obs = torch.randint(0, 256, (1, V, 3, SIZE, SIZE), dtype=torch.uint8, generator=_gen(1))
    goal_features = agent.encode_goal(obs)
    stale = torch.randn(1, 1, 32)
    a = agent.act(obs, goal_features, stale, torch.tensor([True]), deterministic=True)
    b = agent.act(obs, goal_features, agent.initial_state(1), torch.tensor([False]), deterministic=True)
    torch.testing.assert_close(a.hidden, b.hidden)
    torch.testing.assert_close(a.log_prob, b.log_prob)


def test_imagenav_blind_agent_ignores_the_images():
    torch.manual_seed(0)
    agent = ImageNavAgent(encoder="small_cnn", hidden_size=32, blind=True)
    agent.encoder = _CountingEncoder(agent.encoder)
    x1 = torch.randint(0, 256, (3, V, 3, SIZE, SIZE), dtype=torch.uint8, generator=_gen(1))
    x2 = torch.randint(0, 256, (3, V, 3, SIZE, SIZE), dtype=torch.uint8, generator=_gen(2))
    starts = torch.ones(3, dtype=torch.bool)
    h = agent.initial_state(3)
    a = agent.act(x1, agent.encode_goal(x1), h, starts, deterministic=True)
    b = agent.act(x2, agent.encode_goal(x2), h, starts, deterministic=True)
    torch.testing.assert_close(a.log_prob, b.log_prob)
    assert agent.encoder.images_seen == 0


def test_imagenav_stop_logit_bias_sets_the_initial_stop_probability():
    torch.manual_seed(0)
    x = torch.randint(0, 256, (8, V, 3, SIZE, SIZE), dtype=torch.uint8, generator=_gen(1))
    probs = {}
    for bias in (0.0, -2.0):
        agent = ImageNavAgent(encoder="small_cnn", hidden_size=32, stop_logit_bias=bias)
        out = agent.evaluate_actions(x.unsqueeze(1), agent.encode_goal(x), torch.zeros(8, 1), torch.ones(8, 1))
        probs[bias] = torch.softmax(out.logits, -1)[..., 0].mean().item()
        assert ImageNavAgent(**agent.kwargs).actor.bias[0].item() == bias  # rebuilt from a checkpoint's kwargs
    # the head starts near uniform (weights std 0.01), so the odds are set by the bias alone
    assert probs[0.0] == pytest.approx(0.25, abs=0.01)
    assert probs[-2.0] == pytest.approx(math.exp(-2) / (math.exp(-2) + 3), abs=0.01)


def test_imagenav_resnet_shapes_and_rebuild_from_kwargs():
    agent = ImageNavAgent(encoder="resnet18_half", hidden_size=16)
    obs = torch.randint(0, 256, (1, 2, V, 3, SIZE, SIZE), dtype=torch.uint8, generator=_gen(1))
    goal_features = agent.encode_goal(obs[:, 0])
    assert goal_features.shape == (1, 256)
    out = agent.evaluate_actions(obs, goal_features, torch.zeros(1, 2, dtype=torch.long), torch.ones(1, 2))
    assert out.value.shape == (1, 2)
    clone = ImageNavAgent(**agent.kwargs)
    clone.load_state_dict(agent.state_dict())
    with pytest.raises(ValueError, match="views"):
        agent.encode_goal(obs[:, 0, :2])


# -------------------- IceMaze agent
def _icemaze_obs(b: int, t: int, seed: int = 0) -> dict[str, torch.Tensor]:
    g = _gen(seed)
    return {
        "rgb": torch.randint(0, 256, (b, t, 3, 64, 64), dtype=torch.uint8, generator=g),
        "depth": 10.0 * torch.rand(b, t, 1, 64, 64, generator=g),
        "occupancy": torch.randint(0, 2, (b, t, 100, 100), generator=g).to(torch.uint8) * 255,
        "goal_delta": torch.randn(b, t, 2, generator=g),
        "imu": torch.randn(b, t, 7, generator=g),
    }


@pytest.mark.parametrize(("critic", "value_head"), [("state_value", "scalar"), ("seed", "hl_gauss")])
def test_icemaze_sequence_evaluation_equals_step_by_step_acting(critic, value_head):
    torch.manual_seed(0)
    agent = IceMazeAgent(hidden_size=32, critic=critic, value_head=value_head).eval()
    b, t_max, lengths = 2, 4, [4, 2]
    obs = _icemaze_obs(b, t_max)
    gen = _gen(5)
    actions = torch.zeros(b, t_max, 3)
    log_probs, values = torch.zeros(b, t_max), torch.zeros(b, t_max)
    with torch.no_grad():
        hidden = agent.initial_state(b)
        for t in range(t_max):
            step_obs = {k: v[:, t] for k, v in obs.items()}
            out = agent.act(step_obs, hidden, torch.full((b,), t == 0), generator=gen)
            hidden = out.hidden
            actions[:, t], log_probs[:, t], values[:, t] = out.action, out.log_prob, out.value
        assert out.action.shape == (b, 3) and hidden[0].shape == (1, b, 32)
        mask = torch.arange(t_max).unsqueeze(0) < torch.tensor(lengths).unsqueeze(1)
        ev = agent.evaluate_actions(obs, actions, mask)
    torch.testing.assert_close(ev.log_prob, log_probs * mask, atol=1e-5, rtol=0)
    torch.testing.assert_close(ev.value, values * mask, atol=1e-5, rtol=0)
    assert ev.mean.shape == (b, t_max, 3) and (ev.entropy[~mask] == 0).all()


def test_icemaze_seed_critic_sees_only_heuristic_heading_and_action():
    torch.manual_seed(0)
    agent = IceMazeAgent(hidden_size=32, critic="seed")
    obs = {k: v[:, 0] for k, v in _icemaze_obs(2, 1).items()}
    action = torch.randn(2, 3, generator=_gen(0))
    h = torch.zeros(2, 32)
    base = agent._critic(h, obs, action)
    changed = dict(obs, rgb=torch.zeros_like(obs["rgb"]), imu=obs["imu"].clone())
    changed["imu"][:, :-1] = 0.0  # everything but the heading
    torch.testing.assert_close(agent._critic(torch.randn(2, 32), changed, action), base)
    assert not torch.allclose(agent._critic(h, obs, action + 1.0), base)


def test_icemaze_init_log_std_sets_the_starting_command_noise():
    torch.manual_seed(0)
    obs = _icemaze_obs(3, 2)
    mask = torch.ones(3, 2, dtype=torch.bool)
    for init in (0.0, -1.6):
        agent = IceMazeAgent(hidden_size=32, init_log_std=init)
        ev = agent.evaluate_actions(obs, torch.zeros(3, 2, 3), mask)
        torch.testing.assert_close(ev.log_std, torch.full_like(ev.log_std, init), atol=0.05, rtol=0)
        assert IceMazeAgent(**agent.kwargs).actor.bias[3:].tolist() == pytest.approx([init] * 3)


def test_icemaze_config_errors():
    with pytest.raises(ConfigError, match="init_log_std"):
        IceMazeAgent(init_log_std=5.0)
    with pytest.raises(ConfigError, match="critic"):
        IceMazeAgent(critic="q")
    with pytest.raises(ConfigError, match="heading_index"):
        IceMazeAgent(imu_dim=7, heading_index=7)
