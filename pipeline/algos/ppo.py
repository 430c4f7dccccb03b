"""PPO pieces as plain functions over (B, T) tensors of padded episodes, CleanRL style.

Every tensor is laid out (B, T): one row per episode (or the start of one), padded at the end, with ``mask``
true on real steps. Losses are means over real steps only. Defaults are the paper's Table 3 (appendix A).
"""

from __future__ import annotations

from collections.abc import Iterable

import torch

from pipeline.algos.configs import PPOConfig
from pipeline.config import ConfigError
from pipeline.models.value_heads import HLGaussValueHead, ScalarValueHead


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of x over real (mask true) steps; padding contributes nothing."""
    mask = mask.bool()
    return torch.where(mask, x, torch.zeros_like(x)).sum() / mask.sum().clamp(min=1).to(x.dtype)


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    terminated: torch.Tensor,
    truncated: torch.Tensor,
    mask: torch.Tensor,
    final_values: torch.Tensor,
    gamma: float = 0.99,
    gae_lambda: float = 0.95,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation (Schulman et al. 2016) with terminations and truncations.

    rewards, values, terminated, truncated, mask: (B, T). final_values: (B,), the value of the observation
    that follows each row's last real step. After a termination the next state is worth 0 (no bootstrap);
    after a truncation (time limit) or at the end of an unfinished row we bootstrap from ``final_values``. A
    row may hold several episodes back to back if all but the last end by termination; a truncation must be a
    row's last real step, because only there do we know the value of the observation after it. Returns
    (advantages, returns), both 0 on padding.
    """
    b, t = rewards.shape
    mask = mask.bool()
    terminated = terminated.bool() & mask
    truncated = truncated.bool() & mask
    # Padding may hold anything (even nan); zero it so it cannot leak through 0 * nan.
    rewards = torch.where(mask, rewards, torch.zeros_like(rewards))
    values = torch.where(mask, values, torch.zeros_like(values))
    lengths = mask.sum(dim=1)
    steps = torch.arange(t, device=rewards.device).unsqueeze(0)
    is_last = (steps == (lengths - 1).unsqueeze(1)) & mask
    if (truncated & ~is_last).any():
        raise ValueError(
            "compute_gae: a truncation that is not the last real step of its row has no bootstrap value; "
            "put each truncated episode in its own row"
        )
    # V(s_{t+1}): the next step's value inside a row, final_values after the row's last real step.
    next_values = torch.zeros_like(values)
    next_values[:, :-1] = values[:, 1:]
    next_values = torch.where(is_last, final_values.to(values.dtype).unsqueeze(1), next_values)
    # No bootstrap after termination (a where, not a product, so a nan final value is harmless).
    next_values = torch.where(terminated, torch.zeros_like(next_values), next_values)
    deltas = rewards + gamma * next_values - values
    # The recursion stops at every episode end: after a termination and after a row's last real step.
    carry = (~terminated & ~is_last).to(values.dtype)
    advantages = torch.zeros_like(values)
    lastgaelam = torch.zeros(b, dtype=values.dtype, device=values.device)
    for step in reversed(range(t)):
        lastgaelam = deltas[:, step] + gamma * gae_lambda * carry[:, step] * lastgaelam
        advantages[:, step] = lastgaelam
    returns = (advantages + values) * mask.to(values.dtype)
    return advantages, returns


def normalize_advantages(advantages: torch.Tensor, mask: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Zero-mean unit-std over real steps (off by default: Table 3 says "normalized False")."""
    mean = masked_mean(advantages, mask)
    var = masked_mean((advantages - mean) ** 2, mask)
    return (advantages - mean) / (var.sqrt() + eps) * mask.to(advantages.dtype)


def policy_loss(
    new_log_prob: torch.Tensor,
    old_log_prob: torch.Tensor,
    advantages: torch.Tensor,
    mask: torch.Tensor,
    clip_coef: float = 0.2,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Clipped surrogate (Schulman et al. 2017, eq. 7), negated for minimisation.

    ``old_log_prob`` is the stored behaviour ``policy.log_prob``, so the ratio is also right for stale shards
    in the asynchronous mode. Returns (loss, approx_kl, clip_fraction); the KL is the low-variance estimator
    ``(ratio - 1) - log ratio`` (Schulman's blog, as in CleanRL).
    """
    logratio = new_log_prob - old_log_prob
    ratio = logratio.exp()
    pg_loss1 = -advantages * ratio
    pg_loss2 = -advantages * torch.clamp(ratio, 1.0 - clip_coef, 1.0 + clip_coef)
    loss = masked_mean(torch.max(pg_loss1, pg_loss2), mask)
    with torch.no_grad():
        approx_kl = masked_mean((ratio - 1.0) - logratio, mask)
        clip_fraction = masked_mean(((ratio - 1.0).abs() > clip_coef).to(ratio.dtype), mask)
    return loss, approx_kl, clip_fraction


def value_loss(
    new_values: torch.Tensor,
    old_values: torch.Tensor,
    returns: torch.Tensor,
    mask: torch.Tensor,
    clip_coef: float = 0.2,
    clip: bool = True,
) -> torch.Tensor:
    """0.5 * squared error; with ``clip``, the pessimistic max of it and the error of ``new_values`` clamped to
    ``old_values`` +- ``clip_coef`` (habitat and CleanRL, with the policy's clip coefficient).

    ``old_values`` are what the caller passes: ``Learner.update`` passes the values it computed for the same steps
    under the weights at the start of the update (the pass that feeds GAE), not the stored ``policy.value``. At
    ``max_policy_lag`` 0 those weights are the behaviour checkpoint, so the two agree to float error; for older
    shards they differ, and the clip is around the learner's own pre-update values."""
    v_loss_unclipped = (new_values - returns) ** 2
    if not clip:
        return 0.5 * masked_mean(v_loss_unclipped, mask)
    v_clipped = old_values + torch.clamp(new_values - old_values, -clip_coef, clip_coef)
    v_loss_clipped = (v_clipped - returns) ** 2
    return 0.5 * masked_mean(torch.max(v_loss_unclipped, v_loss_clipped), mask)


def head_value_loss(
    head: ScalarValueHead | HLGaussValueHead,
    value_out: torch.Tensor,
    old_values: torch.Tensor,
    returns: torch.Tensor,
    mask: torch.Tensor,
    cfg: PPOConfig,
) -> torch.Tensor:
    """Value loss for whichever head the agent has: for the scalar head, MSE clipped around ``old_values`` when
    ``cfg.clip_value_loss`` (the default) and plain MSE otherwise (see value_loss); for HL-Gauss, cross-entropy
    to the HL-Gauss target of the return, never clipped whatever ``cfg.clip_value_loss`` says (Farebrother et al.
    2024 do not clip; a clip on logits has no meaning). Both are scaled by 0.5 so vf_coef means the same for
    either."""
    if isinstance(head, HLGaussValueHead):
        return 0.5 * masked_mean(head.loss(value_out, returns), mask)
    return value_loss(value_out, old_values, returns, mask, cfg.clip_coef, cfg.clip_value_loss)


def total_loss(pg_loss: torch.Tensor, v_loss: torch.Tensor, entropy: torch.Tensor, cfg: PPOConfig) -> torch.Tensor:
    """pg + vf_coef * value - ent_coef * entropy (entropy as a masked mean). The SSL term is added by the
    caller."""
    return pg_loss + cfg.vf_coef * v_loss - cfg.ent_coef * entropy


def explained_variance(values: torch.Tensor, returns: torch.Tensor, mask: torch.Tensor) -> float:
    """1 - Var[returns - values] / Var[returns] over real steps; nan when the returns do not vary."""
    mask = mask.bool()
    y_pred, y_true = values[mask].double(), returns[mask].double()
    var_y = y_true.var(unbiased=False) if y_true.numel() > 0 else torch.tensor(0.0)
    if var_y.item() == 0.0:
        return float("nan")
    return float(1.0 - (y_true - y_pred).var(unbiased=False) / var_y)


def episode_minibatches(num_episodes: int, num_minibatches: int, generator: torch.Generator) -> list[torch.Tensor]:
    """Shuffle episode indices and split them into minibatches of complete episodes (docs/ARCHITECTURE.md section 5)."""
    if num_episodes < num_minibatches:
        raise ConfigError(
            f"ppo.num_minibatches={num_minibatches} is more than the {num_episodes} episodes in this batch; "
            "collect more episodes per iteration or lower ppo.num_minibatches"
        )
    order = torch.randperm(num_episodes, generator=generator)
    return list(torch.tensor_split(order, num_minibatches))


def make_optimizer(
    params: Iterable[torch.nn.Parameter], cfg: PPOConfig, value_params: Iterable[torch.nn.Parameter] = ()
) -> torch.optim.Adam:
    """Adam with Table 3's learning rate and epsilon; with ``cfg.policy_learning_rate`` set, the parameters not in
    ``value_params`` learn at that rate instead."""
    params = list(params)
    if cfg.policy_learning_rate is None:
        return torch.optim.Adam(params, lr=cfg.learning_rate, eps=cfg.adam_eps)
    value = {id(p) for p in value_params}
    groups = [
        {"params": [p for p in params if id(p) not in value], "lr": cfg.policy_learning_rate},
        {"params": [p for p in params if id(p) in value], "lr": cfg.learning_rate},
    ]
    return torch.optim.Adam(groups, eps=cfg.adam_eps)
