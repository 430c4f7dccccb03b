"""PPO pieces against hand-computed numbers (GAE with terminations and truncations, clipped losses)."""

from __future__ import annotations

import math

import pytest
import torch

from pipeline.algos.ppo import (
    PPOConfig,
    compute_gae,
    episode_minibatches,
    explained_variance,
    masked_mean,
    normalize_advantages,
    policy_loss,
    total_loss,
    value_loss,
)
from pipeline.config import ConfigError

NAN = float("nan")


def test_ppo_config_defaults_are_table_3():
    cfg = PPOConfig()
    assert (cfg.clip_coef, cfg.update_epochs, cfg.num_minibatches) == (0.2, 4, 2)
    assert (cfg.learning_rate, cfg.adam_eps) == (1.25e-4, 1e-5)
    assert (cfg.gamma, cfg.gae_lambda, cfg.vf_coef, cfg.ent_coef, cfg.max_grad_norm) == (
        0.99,
        0.95,
        0.5,
        0.01,
        0.5,
    )
    assert cfg.normalize_advantages is False


@pytest.mark.parametrize(
    ("field", "value"), [("clip_coef", 0.0), ("gamma", 1.5), ("num_minibatches", 0), ("target_kl", -1.0)]
)
def test_ppo_config_rejects_bad_values_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=f"ppo.{field}"):
        PPOConfig(**{field: value})


def _gae_batch():
    """Three rows, gamma 0.9, lambda 0.8 (gamma * lambda = 0.72):
    row 0: 3 steps, terminated at the end (its final value 10 must be ignored);
    row 1: 2 steps, truncated at the end, V(final obs) = 2, then padding full of nan;
    row 2: an episode terminated at t=0, then a new one truncated at t=2 with V(final obs) = 1."""
    rewards = torch.tensor([[1.0, 2.0, 3.0], [1.0, 1.0, NAN], [1.0, 0.0, 1.0]])
    values = torch.tensor([[0.5, 0.4, 0.3], [0.5, 1.0, NAN], [0.2, 0.5, 0.5]])
    terminated = torch.tensor([[0, 0, 1], [0, 0, 0], [1, 0, 0]], dtype=torch.bool)
    truncated = torch.tensor([[0, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=torch.bool)
    mask = torch.tensor([[1, 1, 1], [1, 1, 0], [1, 1, 1]], dtype=torch.bool)
    final_values = torch.tensor([10.0, 2.0, 1.0])
    return rewards, values, terminated, truncated, mask, final_values


def test_gae_terminations_and_truncations_match_hand_computation():
    rewards, values, terminated, truncated, mask, final_values = _gae_batch()
    adv, ret = compute_gae(rewards, values, terminated, truncated, mask, final_values, gamma=0.9, gae_lambda=0.8)
    # row 0: d2 = 3 - 0.3 = 2.7 (no bootstrap); d1 = 2 + 0.9*0.3 - 0.4 = 1.87; d0 = 1 + 0.9*0.4 - 0.5 = 0.86
    #        A2 = 2.7, A1 = 1.87 + 0.72*2.7 = 3.814, A0 = 0.86 + 0.72*3.814 = 3.60608
    # row 1: d1 = 1 + 0.9*2.0 - 1.0 = 1.8 (bootstrap from the final obs); d0 = 1 + 0.9*1.0 - 0.5 = 1.4
    #        A1 = 1.8, A0 = 1.4 + 0.72*1.8 = 2.696, padding 0
    # row 2: A0 = 1 - 0.2 = 0.8 (terminated: neither bootstrap nor carry from the next episode)
    #        d2 = 1 + 0.9*1.0 - 0.5 = 1.4; d1 = 0 + 0.9*0.5 - 0.5 = -0.05; A1 = -0.05 + 0.72*1.4 = 0.958
    expected_adv = torch.tensor([[3.60608, 3.814, 2.7], [2.696, 1.8, 0.0], [0.8, 0.958, 1.4]])
    expected_ret = torch.tensor([[4.10608, 4.214, 3.0], [3.196, 2.8, 0.0], [1.0, 1.458, 1.9]])
    torch.testing.assert_close(adv, expected_adv, atol=1e-5, rtol=0)
    torch.testing.assert_close(ret, expected_ret, atol=1e-5, rtol=0)


def test_gae_with_lambda_one_is_the_discounted_return_minus_value():
    rewards = torch.tensor([[1.0, 0.0, 2.0, 1.0]])
    values = torch.tensor([[0.3, -0.2, 0.7, 0.1]])
    mask = torch.ones(1, 4, dtype=torch.bool)
    truncated = torch.tensor([[0, 0, 0, 1]], dtype=torch.bool)
    terminated = torch.zeros(1, 4, dtype=torch.bool)
    gamma, bootstrap = 0.9, 5.0
    adv, ret = compute_gae(rewards, values, terminated, truncated, mask, torch.tensor([bootstrap]), gamma, 1.0)
    g, expected = bootstrap, []
    for r in reversed(rewards[0].tolist()):
        g = r + gamma * g
        expected.append(g)
    torch.testing.assert_close(ret[0], torch.tensor(expected[::-1]), atol=1e-5, rtol=0)
    torch.testing.assert_close(adv, ret - values, atol=1e-6, rtol=0)


def test_gae_rejects_a_truncation_inside_a_row():
    rewards, values, terminated, _, mask, final_values = _gae_batch()
    truncated = torch.zeros_like(terminated)
    truncated[0, 0] = True
    with pytest.raises(ValueError, match="truncation"):
        compute_gae(rewards, values, terminated, truncated, mask, final_values)


def test_clipped_policy_loss_matches_hand_computation():
    # ratios 1.5, 0.5, 1.0 and a padded 4th step that must not count
    new_log_prob = torch.log(torch.tensor([1.5, 0.5, 1.0, 100.0]))
    old_log_prob = torch.zeros(4)
    advantages = torch.tensor([1.0, 1.0, -2.0, 1e6])
    mask = torch.tensor([1, 1, 1, 0], dtype=torch.bool)
    loss, approx_kl, clip_fraction = policy_loss(new_log_prob, old_log_prob, advantages, mask, clip_coef=0.2)
    # max(-A r, -A clip(r)): max(-1.5, -1.2) = -1.2; max(-0.5, -0.8) = -0.5; max(2, 2) = 2 -> mean 0.1
    assert loss.item() == pytest.approx(0.1, abs=1e-6)
    kl = ((0.5 - math.log(1.5)) + (-0.5 - math.log(0.5)) + 0.0) / 3
    assert approx_kl.item() == pytest.approx(kl, abs=1e-6)
    assert clip_fraction.item() == pytest.approx(2 / 3, abs=1e-6)


def test_clipped_value_loss_matches_hand_computation():
    new_values = torch.tensor([1.0, 0.0, 7.0])
    old_values = torch.tensor([0.5, 0.5, 0.0])
    returns = torch.tensor([2.0, 0.0, -7.0])
    mask = torch.tensor([1, 1, 0], dtype=torch.bool)
    # step 0: unclipped (1-2)^2 = 1, clipped (0.5+0.2-2)^2 = 1.69 -> 1.69
    # step 1: unclipped 0, clipped (0.5-0.2-0)^2 = 0.09 -> 0.09; mean 0.89, times 0.5
    clipped = value_loss(new_values, old_values, returns, mask, clip_coef=0.2, clip=True)
    assert clipped.item() == pytest.approx(0.445, abs=1e-6)
    unclipped = value_loss(new_values, old_values, returns, mask, clip_coef=0.2, clip=False)
    assert unclipped.item() == pytest.approx(0.25, abs=1e-6)


def test_total_loss_uses_the_coefficients():
    cfg = PPOConfig(vf_coef=0.5, ent_coef=0.01)
    out = total_loss(torch.tensor(0.1), torch.tensor(0.4), torch.tensor(1.2), cfg)
    assert out.item() == pytest.approx(0.1 + 0.5 * 0.4 - 0.01 * 1.2)


def test_masked_mean_ignores_nan_padding():
    x = torch.tensor([[1.0, 3.0, NAN]])
    assert masked_mean(x, torch.tensor([[1, 1, 0]], dtype=torch.bool)).item() == 2.0


def test_explained_variance():
    returns = torch.tensor([[1.0, 2.0, 3.0, 4.0]])
    mask = torch.tensor([[1, 1, 1, 1]], dtype=torch.bool)
    assert explained_variance(returns.clone(), returns, mask) == pytest.approx(1.0)
    assert explained_variance(torch.full_like(returns, 2.5), returns, mask) == pytest.approx(0.0)
    assert math.isnan(explained_variance(returns, torch.ones_like(returns), mask))


def test_normalize_advantages_over_real_steps():
    adv = torch.tensor([[1.0, 2.0, 3.0, 99.0]])
    mask = torch.tensor([[1, 1, 1, 0]], dtype=torch.bool)
    out = normalize_advantages(adv, mask)
    assert masked_mean(out, mask).item() == pytest.approx(0.0, abs=1e-6)
    assert out[0, 3].item() == 0.0
    assert out[0, :3].std(unbiased=False).item() == pytest.approx(1.0, abs=1e-5)


def test_episode_minibatches_partition_whole_episodes():
    batches = episode_minibatches(7, 2, torch.Generator().manual_seed(0))
    assert len(batches) == 2
    assert sorted(torch.cat(batches).tolist()) == list(range(7))
    with pytest.raises(ConfigError, match="num_minibatches"):
        episode_minibatches(1, 2, torch.Generator().manual_seed(0))
