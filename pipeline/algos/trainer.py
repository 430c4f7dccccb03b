"""The learner's update: PPO (+ the section-4.4 SSL loss) on complete episodes read from the store.

Reads top to bottom like CleanRL's ``ppo_atari_lstm.py``: episodes -> tensors (rewards recomputed from stored
info) -> values and GAE -> epochs of minibatches of whole episodes, each replaying the actors' weak augmentation
from the stored augmentation seeds, encoding the goal once per episode and recomputing the GRU state from
episode start -> PPO loss + SSL loss -> clip, step, EMA.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from pipeline.algos.augment import StrongAugment
from pipeline.algos.configs import (
    DEVICE_FIX,
    PRECISION_NAMES,
    LearnerConfig,
    check_device,
)
from pipeline.algos.ppo import (
    compute_gae,
    episode_minibatches,
    explained_variance,
    head_value_loss,
    make_optimizer,
    masked_mean,
    normalize_advantages,
    policy_loss,
    total_loss,
)
from pipeline.algos.rewards import episode_rewards
from pipeline.algos.ssl import MomentumContrast, ssl_loss
from pipeline.algos.tasks import ImageNavTask, episode_frames, make_task
from pipeline.config import ConfigError
from pipeline.models.encoders import Encoder, to_float_image
from pipeline.store import Episode
from pipeline.store.batches import collate
from pipeline.threads import augment_threads

# The losses one PPO step reports, in the order _step returns them.
PPO_STATS = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction")


PRECISIONS = {"fp32": None, "bf16": torch.bfloat16}  # the encoder's compute dtype for each (None: float32)
assert tuple(PRECISIONS) == PRECISION_NAMES


def resolve_device(spec: str) -> torch.device:
    """The torch device the learner runs on: the one place "auto" is resolved, so every part of the learner
    agrees on it. Raises a ConfigError for a CUDA device this machine does not have."""
    check_device(spec)
    if spec == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(spec)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device={spec} but torch finds no CUDA here; set device=cpu, or device=auto for either")
    if device.type == "cuda" and device.index is not None and device.index >= torch.cuda.device_count():
        raise ConfigError(f"device={spec} but this machine has {torch.cuda.device_count()} GPU(s); {DEVICE_FIX}")
    return device


@dataclass
class Rollouts:
    """A padded batch of B episodes of T steps as tensors; ``inputs`` are the task's network inputs."""

    inputs: dict[str, torch.Tensor]
    actions: torch.Tensor
    rewards: torch.Tensor
    terminated: torch.Tensor
    truncated: torch.Tensor
    mask: torch.Tensor
    old_log_prob: torch.Tensor
    aug_seeds: list[int]
    meta: list[dict[str, Any]]


def to_rollouts(
    task, episodes: list[Episode], reward: str | None, env_config: dict[str, Any], device: torch.device | str = "cpu"
) -> Rollouts:
    """Collate stored episodes and recompute their rewards under this run's reward config (None: no rewards,
    for imitation). Collated on the CPU, then moved to ``device`` once, images as uint8 (4x fewer bytes to copy
    than float; the task converts them on the device)."""
    batch = collate(episodes)
    shape = batch.mask.shape
    rewards = np.zeros(shape, np.float32)
    for i, episode in enumerate(episodes):
        if reward is not None:
            rewards[i, : len(episode)] = episode_rewards(task.env, episode, reward, env_config)
    action = batch.data["action"]
    action = action.reshape(shape).astype(np.int64) if action.shape[-1] == 1 else action.astype(np.float32)

    def per_step(name: str, dtype) -> torch.Tensor:
        return torch.from_numpy(batch.data[name].reshape(shape).astype(dtype)).to(device)

    return Rollouts(
        inputs={name: value.to(device) for name, value in task.inputs(batch).items()},
        actions=torch.from_numpy(action).to(device),
        rewards=torch.from_numpy(rewards).to(device),
        terminated=per_step("next.terminated", bool),
        truncated=per_step("next.truncated", bool),
        mask=torch.from_numpy(batch.mask).to(device),
        old_log_prob=per_step("policy.log_prob", np.float32),
        aug_seeds=[int(m.get("augmentation_seed", 0)) for m in batch.meta],
        meta=batch.meta,
    )


def padded_field(
    episodes: list[Episode], name: str, shape: tuple[int, int], device: torch.device | str = "cpu"
) -> torch.Tensor:
    """A scalar per-step field of B episodes as a zero-padded (B, T) float tensor on ``device`` (no image is
    copied)."""
    out = np.zeros(shape, np.float32)
    for i, ep in enumerate(episodes):
        if name not in ep.data:
            raise ConfigError(f"episodes of shard {ep.shard} store no {name}; collect them with this navpipe")
        out[i, : len(ep)] = ep.data[name].reshape(len(ep))
    return torch.from_numpy(out).to(device)


class Learner:
    """Holds the agent, its optimiser, the SSL branch and the learner's RNG; ``update`` runs one PPO update.

    The agent (moved in place) and the SSL branch live on ``cfg.device``; the generator stays on the CPU, so
    minibatches and augmentation draws are the same numbers on every device."""

    def __init__(self, agent: torch.nn.Module, cfg: LearnerConfig, env_config: dict[str, Any], env: str = "imagenav"):
        self.cfg = cfg
        self.device = self._resolve_device()
        self.agent = agent.to(self.device)  # before the optimiser and the SSL copy of the encoder
        if cfg.precision != "fp32":
            if not isinstance(getattr(agent, "encoder", None), Encoder):
                raise ConfigError(f"precision={cfg.precision} applies to ImageNav's encoders; use fp32 for {env}")
            agent.encoder.compute_dtype = PRECISIONS[cfg.precision]  # the EMA copy below inherits it
        self.env_config = env_config
        image_size = agent.kwargs.get("image_size", 64)
        augment = {"mode": cfg.augment.mode, "strong_in_rl": cfg.augment.strong_in_rl}
        self.task = make_task(env, augment, image_size)
        if cfg.ssl.enabled and not isinstance(self.task, ImageNavTask):
            raise ConfigError("ssl.enabled=true needs panoramas: SSL is defined for ImageNav only (section 4.4)")
        self.ssl = MomentumContrast(agent.encoder, cfg.ssl).to(self.device) if cfg.ssl.enabled else None
        self.ssl_augment = StrongAugment(mode="inconsistent", image_size=image_size) if self.ssl else None
        params = list(agent.parameters()) + (list(self.ssl.projection.parameters()) if self.ssl else [])
        self.value_params = list(agent.value_head.parameters())
        self.optimizer = make_optimizer(params, cfg.ppo, self.value_params)
        self.generator = torch.Generator().manual_seed(cfg.seed)

    def _resolve_device(self) -> torch.device:
        """This learner's device (a DDP rank's is its own GPU: see DistributedLearner)."""
        return resolve_device(self.cfg.device)

    def _rollouts(self, episodes: list[Episode], reward: str | None) -> Rollouts:
        return to_rollouts(self.task, episodes, reward, self.env_config, self.device)

    # ------------------------------------------------------------------ state for checkpoints and resume
    def trainer_state(self) -> dict[str, Any]:
        """Optimiser, generator and SSL states, on this learner's device (save_checkpoint writes them from the
        CPU; ``load_trainer_state`` takes them from any device)."""
        state = {"optimizer": self.optimizer.state_dict(), "generator": self.generator.get_state()}
        if self.ssl is not None:
            state["ssl"] = self.ssl.state_dict()
        return state

    def load_trainer_state(self, state: dict[str, Any]) -> None:
        """Resume from ``trainer_state()``, whatever device wrote it: the optimiser moves its state to its
        parameters' device, the SSL branch copies into its own tensors, the generator is the CPU's."""
        self.optimizer.load_state_dict(state["optimizer"])
        self.generator.set_state(state["generator"])
        if self.ssl is not None and "ssl" in state:
            self.ssl.load_state_dict(state["ssl"])

    # ------------------------------------------------------------------------------------------ forward
    def _prepare(self, r: Rollouts) -> dict[str, torch.Tensor]:
        with augment_threads(self.cfg.augment_threads):
            return self.task.prepare(r.inputs, r.mask, r.aug_seeds)

    def _forward(self, prepared: dict[str, torch.Tensor], r: Rollouts, idx: torch.Tensor):
        """Log-probs, entropy and values of episodes ``idx`` under the current weights."""
        return self.task.forward(self.agent, prepared, r.actions, r.mask, idx)

    def recompute_log_probs(self, episodes: list[Episode]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(recomputed, stored, mask) log-probs on the CPU: the learner/actor check of docs/ARCHITECTURE.md
        section 5."""
        r = self._rollouts(episodes, self.cfg.reward)
        with torch.no_grad():
            out = self._forward(self._prepare(r), r, torch.arange(len(episodes), device=self.device))
        return out.log_prob.cpu(), r.old_log_prob.cpu(), r.mask.cpu()

    # --------------------------------------------------------------------------------------------- update
    def update(self, episodes: list[Episode], value_only: bool = False) -> dict[str, float]:
        """One PPO update. ``value_only`` (the critic warm-up after ``init_from``): only the value head learns,
        from the value loss alone, so a cloned policy is left exactly as it was.

        The one epoch and minibatch loop of every learner: the DDP learner (pipeline/training/ddp.py) changes
        which episodes this process holds (:meth:`_own_rollouts`), how one step's gradients and losses combine
        over ranks (:meth:`_step`), and how the statistics gather (:meth:`_update_obs_norm`, :meth:`_batch_stats`).
        """
        cfg = self.cfg.ppo
        r = self._own_rollouts(episodes)
        prepared = self._prepare(r)  # once per update: the epochs reuse it
        values, advantages, returns = self._advantages(prepared, r)
        stats: dict[str, list[float]] = {}
        self.agent.train()
        for _epoch in range(cfg.update_epochs):
            for idx in episode_minibatches(len(episodes), cfg.num_minibatches, self.generator):
                losses, grad_norm, ssl_stats = self._step(prepared, r, idx, values, advantages, returns, value_only)
                for name, value in zip(PPO_STATS, losses, strict=True):
                    stats.setdefault(name, []).append(value)
                stats.setdefault("grad_norm", []).append(grad_norm)
                for name, value in ssl_stats.items():
                    stats.setdefault(name, []).append(value)
            if cfg.target_kl is not None and np.mean(stats["approx_kl"][-cfg.num_minibatches :]) > cfg.target_kl:
                break
        self.agent.eval()
        if hasattr(self.agent, "update_obs_norm"):  # after the epochs: the behaviour policy used the old statistics
            self._update_obs_norm(r)
        out = {k: float(np.mean(v)) for k, v in stats.items()}
        out.update(self._batch_stats(values, returns, r))
        return out

    def _own_rollouts(self, episodes: list[Episode]) -> Rollouts:
        """The rollouts of the episodes this process learns from: all of them on one process."""
        return self._rollouts(episodes, self.cfg.reward)

    def _step(self, prepared, r: Rollouts, idx, values, advantages, returns, value_only: bool):
        """One gradient step on minibatch ``idx`` (episode rows, drawn on the CPU): the losses (``PPO_STATS``),
        the gradient norm before clipping, and the SSL statistics."""
        idx = idx.to(self.device)
        loss, parts, ssl_out = self._minibatch_loss(prepared, r, idx, values, advantages, returns, value_only)
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if value_only:
            self._keep_only_value_grads()
        grad_norm = torch.nn.utils.clip_grad_norm_(self._params(), self.cfg.ppo.max_grad_norm)
        self.optimizer.step()
        if self.ssl is not None and not value_only:
            self.ssl.update_target(self.agent.encoder)
        ssl_stats = (
            {} if ssl_out is None else {"ssl_loss": ssl_out.loss.item(), "ssl_accuracy": float(ssl_out.accuracy)}
        )
        return [t.item() for t in parts], grad_norm.item(), ssl_stats

    def _update_obs_norm(self, r: Rollouts) -> None:
        self.agent.update_obs_norm(r.inputs, r.mask)

    def _batch_stats(self, values: torch.Tensor, returns: torch.Tensor, r: Rollouts) -> dict[str, float]:
        """Explained variance, mean reward and frames of the update."""
        return {
            "explained_variance": explained_variance(values, returns, r.mask),
            "mean_reward": float(masked_mean(r.rewards, r.mask)),
            "frames": int(r.mask.sum()),
        }

    def _advantages(self, prepared, r: Rollouts) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(values, advantages, returns) of every episode of ``r`` under the current weights: GAE, normalised
        if configured (``_normalize``: over this process's frames, or every rank's under DDP)."""
        cfg = self.cfg.ppo
        rows = torch.arange(r.mask.shape[0], device=self.device)
        with torch.no_grad():
            values = self._forward(prepared, r, rows).value
        # The observation after a truncation is not stored; bootstrap from the last stored state's value.
        last = (r.mask.sum(dim=1) - 1).clamp(min=0)
        advantages, returns = compute_gae(
            r.rewards, values, r.terminated, r.truncated, r.mask, values[rows, last], cfg.gamma, cfg.gae_lambda
        )
        if cfg.normalize_advantages:
            advantages = self._normalize(advantages, r.mask)
        return values, advantages, returns

    def _normalize(self, advantages: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return normalize_advantages(advantages, mask)

    def _minibatch_loss(self, prepared, r: Rollouts, idx, values, advantages, returns, value_only: bool):
        """The PPO (+ SSL) loss of episodes ``idx`` with its parts (policy, value, entropy, KL, clip fraction) and
        the SSL output (None without SSL)."""
        loss, parts = self._ppo_loss(prepared, r, idx, values, advantages, returns, value_only)
        ssl_out = self._ssl_step(r.inputs["frames"], r.mask, idx) if self.ssl and not value_only else None
        if ssl_out is not None:
            loss = loss + self.cfg.ssl.weight * ssl_out.loss
        return loss, parts, ssl_out

    def _ppo_loss(self, prepared, r: Rollouts, idx, values, advantages, returns, value_only: bool):
        """The PPO loss of episodes ``idx`` and its parts: one definition for one process and every DDP rank."""
        cfg = self.cfg.ppo
        mask = r.mask[idx]
        out = self._forward(prepared, r, idx)
        pg_loss, approx_kl, clip_fraction = policy_loss(
            out.log_prob, r.old_log_prob[idx], advantages[idx], mask, cfg.clip_coef
        )
        v_loss = head_value_loss(self.agent.value_head, out.value_out, values[idx], returns[idx], mask, cfg)
        entropy = masked_mean(out.entropy, mask)
        loss = cfg.vf_coef * v_loss if value_only else total_loss(pg_loss, v_loss, entropy, cfg)
        return loss, (pg_loss, v_loss, entropy, approx_kl, clip_fraction)

    def _keep_only_value_grads(self) -> None:
        """Drop every gradient but the value head's (Adam skips parameters whose grad is None)."""
        keep = {id(p) for p in self.value_params}
        for param in self._params():
            if id(param) not in keep:
                param.grad = None

    def imitation_step(
        self, episodes: list[Episode], pairs: list[Episode] = (), action_weight: float = 1.0, aux_weight: float = 0.0
    ) -> dict[str, float]:
        """One behaviour-cloning step: the negative log-likelihood of the stored (oracle) actions, the weak
        augmentation replayed from the stored seeds, plus ``aux_weight`` times the goal distance/bearing
        regression on the episodes and on panorama ``pairs`` (pipeline/algos/imitation.py)."""
        self.agent.train()
        r = self._rollouts(episodes, None)
        out = self._forward(self._prepare(r), r, torch.arange(len(episodes), device=self.device))
        nll = -masked_mean(out.log_prob, r.mask)
        loss = action_weight * nll
        stats = {"bc/nll": nll.item()}
        if hasattr(out, "logits"):  # discrete actions (ImageNav): how often the mode is the label
            stats["bc/accuracy"] = masked_mean((out.logits.argmax(-1) == r.actions).float(), r.mask).item()
        if aux_weight:
            aux = self._aux_loss(episodes, out, r.mask)
            stats["bc/aux"] = aux.item()
            loss = loss + aux_weight * aux
        if pairs:
            rp = self._rollouts(pairs, None)
            rows = torch.arange(len(pairs), device=self.device)
            pair_loss = self._aux_loss(pairs, self._forward(self._prepare(rp), rp, rows), rp.mask)
            stats["bc/pair_aux"] = pair_loss.item()
            loss = loss + aux_weight * pair_loss
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self._params(), self.cfg.ppo.max_grad_norm)
        self.optimizer.step()
        self.agent.eval()
        if hasattr(self.agent, "update_obs_norm"):
            self.agent.update_obs_norm(r.inputs, r.mask)
        return {**stats, "grad_norm": grad_norm.item(), "frames": int(r.mask.sum())}

    @torch.no_grad()
    def imitation_validation(self, episodes: list[Episode], batch_episodes: int = 16) -> dict[str, float]:
        """Label NLL and accuracy of held-out episodes, un-augmented, frame-weighted over all of them."""
        nll, hits, frames = 0.0, 0.0, 0
        for start in range(0, len(episodes), batch_episodes):
            group = episodes[start : start + batch_episodes]
            r = self._rollouts(group, None)
            goal = self.agent.encode_goal(to_float_image(r.inputs["goal"]))
            panoramas, prev = to_float_image(r.inputs["frames"]), r.inputs.get("prev_action")
            out = self.agent.evaluate_frames(panoramas, goal, r.actions, r.mask, prev_actions=prev)
            nll -= float(out.log_prob.sum())
            hits += float(((out.logits.argmax(-1) == r.actions) & r.mask).sum())
            frames += int(r.mask.sum())
        return {"bc/val_nll": nll / max(frames, 1), "bc/val_accuracy": hits / max(frames, 1)}

    def _aux_loss(self, episodes: list[Episode], out, mask: torch.Tensor) -> torch.Tensor:
        """Smooth-L1 on the goal distance (m) plus squared error on (cos, sin) of its bearing, real steps only."""
        if out.aux is None:
            raise ConfigError("imitation.aux_weight > 0 needs the agent's distance/bearing head: model.aux_head=true")
        distance = padded_field(episodes, "info.goal_distance", mask.shape, mask.device)
        bearing = padded_field(episodes, "info.goal_bearing", mask.shape, mask.device)
        target = torch.stack([distance, torch.cos(bearing), torch.sin(bearing)], dim=-1)
        err = torch.nn.functional.smooth_l1_loss(out.aux[..., 0], target[..., 0], reduction="none")
        err = err + ((out.aux[..., 1:] - target[..., 1:]) ** 2).sum(-1)
        return masked_mean(err, mask)

    def _params(self):
        yield from self.agent.parameters()
        if self.ssl is not None:
            yield from self.ssl.projection.parameters()

    def _ssl_step(self, frames: torch.Tensor, mask: torch.Tensor, idx: torch.Tensor):
        """Section 4.4 on un-augmented panoramas drawn from the minibatch's real frames, numbered as
        :func:`episode_frames` packs them (one definition for one process and every DDP rank)."""
        count = self._ssl_frame_count(mask, idx)
        if count < 2:  # no negatives in a minibatch of a single 1-step episode: skip SSL there
            return None
        pick = torch.randperm(count, generator=self.generator)[: self.cfg.ssl.batch_size]
        panoramas = self._ssl_panoramas(frames, mask, idx, pick)
        with augment_threads(self.cfg.augment_threads):
            return ssl_loss(
                panoramas, self.agent.encoder, self.ssl, self.ssl_augment, self.generator, self.cfg.ssl.temperature
            )

    def _ssl_frame_count(self, mask: torch.Tensor, idx: torch.Tensor) -> int:
        """How many real frames minibatch ``idx`` holds (under DDP: on all ranks)."""
        return int(mask[idx].sum())

    def _ssl_panoramas(self, frames: torch.Tensor, mask: torch.Tensor, idx: torch.Tensor, pick: torch.Tensor):
        """Frames ``pick`` (drawn on the CPU) of minibatch ``idx``'s packed frames, (N, V, 3, H, W)."""
        return episode_frames(frames, mask, idx)[pick.to(frames.device)]
