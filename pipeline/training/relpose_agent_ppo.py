"""PPO for the learned agent over the frozen relative-pose network: one update from the stored episodes its
checkpoint played (sampling its actions), rewards recomputed from their stored info.

The network is frozen, so a stored step's inputs are computed from the store as for imitation
(:func:`pipeline.relpose.agent.labelled_steps`), and the agent is feedforward over them (its memory is in the
context vector), so PPO's minibatches are of steps, not episodes. An agent with a tuned top reads its own column
features: the frozen trunk's features are computed once per update, and each minibatch runs the top on them with
its gradient. The returns and advantages follow the
pipeline's own GAE and clipped losses (:mod:`pipeline.algos.ppo`); a truncated episode (500 steps) bootstraps
from the value of its last step, the next observation not being stored. With ``value_only`` (the critic's warm-up,
as imitation-then-RL work on habitat does) the actor is left as cloned while the critic learns the returns.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from pipeline.algos.ppo import PPOConfig, compute_gae, policy_loss, value_loss
from pipeline.algos.rewards import episode_rewards
from pipeline.models.relpose_agent import RelPoseAgent
from pipeline.relpose.agent import FRAMES_AT_ONCE, LabelledSteps
from pipeline.relpose.geometry import to_strip
from pipeline.relpose.pairs import VIEWS
from pipeline.store import Episode
from pipeline.training.relpose_agent_ssl import ColumnSSL, tuned

# What an update reads of each stored step beyond the agent's inputs: the behaviour log-prob and the reward's info.
RL_FIELDS = ("policy.log_prob", "info.success", "info.geodesic_distance")


@dataclass
class Rollout:
    """One update's stored steps: the agent's inputs, the actions taken and their behaviour log-probs, the
    recomputed rewards, and each episode's length and whether it ended by the step limit."""

    steps: LabelledSteps
    actions: torch.Tensor
    old_log_probs: torch.Tensor
    rewards: torch.Tensor
    lengths: list[int]
    truncated: list[bool]
    trunk: torch.Tensor | None = None  # the frozen trunk's features per step, for an agent with a tuned top

    def columns(self, agent: RelPoseAgent, index: torch.Tensor) -> torch.Tensor:
        """The column features the agent read at steps ``index``: its tuned top's over the stored trunk (float16,
        as it acted), or the frozen network's, labelled once."""
        if self.trunk is None:
            return self.steps.columns[index]
        return agent.top(self.trunk[index]).half()


def stored_trunk(agent: RelPoseAgent, episodes: list[Episode]) -> torch.Tensor:
    """(sum T, C, rows, N) float16: the frozen trunk's features of every stored step's panorama, in step order."""
    out = []
    for ep in episodes:
        strips = torch.from_numpy(to_strip(np.stack([ep.data[v] for v in VIEWS], axis=1)))
        out += [agent.trunk(strips[i : i + FRAMES_AT_ONCE]) for i in range(0, len(strips), FRAMES_AT_ONCE)]
    return torch.cat(out)


def rollout(steps: LabelledSteps, episodes: list[Episode], reward: str, env_config: dict[str, Any],
            agent: RelPoseAgent | None = None) -> Rollout:  # fmt: skip
    """Pair the labelled steps of ``episodes`` (in the same order) with what PPO needs of them; with an ``agent``
    that has a tuned top, the trunk features its top reads."""
    cat = np.concatenate
    trunk = stored_trunk(agent, episodes) if agent is not None and agent.top is not None else None
    return Rollout(
        steps,
        torch.from_numpy(cat([ep.data["action"].reshape(-1) for ep in episodes]).astype(np.int64)),
        torch.from_numpy(cat([ep.data["policy.log_prob"].reshape(-1) for ep in episodes]).astype(np.float32)),
        torch.from_numpy(cat([episode_rewards("imagenav", ep, reward, env_config) for ep in episodes])),
        [len(ep) for ep in episodes],
        [bool(ep.meta.get("truncated")) for ep in episodes],
        trunk,
    )


def _padded(x: torch.Tensor, lengths: list[int]) -> torch.Tensor:
    """(sum T,) -> (B, max T), zero-padded per episode."""
    out = torch.zeros(len(lengths), max(lengths), dtype=x.dtype)
    for b, piece in enumerate(torch.split(x, lengths)):
        out[b, : len(piece)] = piece
    return out


def advantages_and_returns(values: torch.Tensor, r: Rollout, ppo: PPOConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """GAE over each episode, flattened back to step order."""
    v, rew = _padded(values, r.lengths), _padded(r.rewards, r.lengths)
    mask = torch.arange(v.shape[1])[None] < torch.tensor(r.lengths)[:, None]
    last = torch.tensor(r.lengths) - 1
    truncated = torch.zeros_like(mask)
    terminated = torch.zeros_like(mask)
    for b, cut in enumerate(r.truncated):
        (truncated if cut else terminated)[b, last[b]] = True
    final = torch.where(torch.tensor(r.truncated), v[torch.arange(len(last)), last], torch.zeros(len(last)))
    adv, ret = compute_gae(rew, v, terminated, truncated, mask, final, ppo.gamma, ppo.gae_lambda)
    return adv[mask], ret[mask]


def ppo_update(
    agent: RelPoseAgent,
    opt: torch.optim.Optimizer,
    r: Rollout,
    ppo: PPOConfig,
    generator: torch.Generator,
    value_only: bool = False,
    ssl: ColumnSSL | None = None,
) -> dict[str, float]:
    """``ppo.update_epochs`` passes of ``ppo.num_minibatches`` minibatches of steps; the losses' means. With
    ``ssl``, each minibatch that moves the actor adds the self-supervised loss on panoramas drawn from it."""
    context, everything = torch.from_numpy(r.steps.context), torch.arange(len(r.steps))
    with torch.no_grad():
        values = agent.value(r.columns(agent, everything), context)
    adv, returns = advantages_and_returns(values, r, ppo)
    if ppo.normalize_advantages:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    params = [p for group in opt.param_groups for p in group["params"]]
    logs: dict[str, list[float]] = {"pg_loss": [], "v_loss": [], "entropy": [], "approx_kl": [], "clip_fraction": []}
    if ssl is not None and not value_only:
        logs.update({"ssl_loss": [], "ssl_accuracy": []})
    ones = torch.ones(1)
    for _ in range(ppo.update_epochs):
        order = torch.randperm(len(returns), generator=generator)
        for batch in order.chunk(ppo.num_minibatches):
            columns = r.columns(agent, batch)
            logits = agent(columns, context[batch])
            log_probs = torch.log_softmax(logits, -1)
            new = log_probs.gather(1, r.actions[batch, None])[:, 0]
            entropy = -(log_probs.exp() * log_probs).sum(-1).mean()
            pg, kl, clipped = policy_loss(new, r.old_log_probs[batch], adv[batch], ones.expand(len(batch)),
                                          ppo.clip_coef)  # fmt: skip
            v_loss = value_loss(agent.value(columns, context[batch]), values[batch], returns[batch],
                                ones.expand(len(batch)), ppo.clip_coef, ppo.clip_value_loss)  # fmt: skip
            loss = ppo.vf_coef * v_loss if value_only else pg + ppo.vf_coef * v_loss - ppo.ent_coef * entropy
            contrast = ssl.loss(agent, batch, generator) if ssl is not None and not value_only else None
            if contrast is not None:
                loss = loss + ssl.cfg.weight * contrast.loss
                logs["ssl_loss"].append(float(contrast.loss.detach()))
                logs["ssl_accuracy"].append(float(contrast.accuracy))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, ppo.max_grad_norm)
            opt.step()
            if contrast is not None:
                ssl.contrast.update_target(tuned(agent))
            for key, value in (("pg_loss", pg), ("v_loss", v_loss), ("entropy", entropy), ("approx_kl", kl),
                               ("clip_fraction", clipped)):  # fmt: skip
                logs[key].append(float(value.detach()))
    explained = 1 - float(((returns - values) ** 2).mean() / returns.var().clamp(min=1e-8))
    return {
        **{f"ppo/{k}": float(np.mean(v)) for k, v in logs.items()},
        "ppo/explained_variance": explained,
        "ppo/return": float(r.rewards.sum() / len(r.lengths)),
        "ppo/value_only": float(value_only),
    }
