"""Data-parallel PPO on R ranks: :class:`DistributedLearner` steps exactly as one :class:`Learner` would.

Every rank holds the iteration's global episode list in seed order, its own episodes in full and the others' as
stubs (``pipeline/training/rank_episodes.py``), and the same generator, so every rank draws the same global
minibatches of whole episodes as one process. For each minibatch a rank computes the loss on its own episodes
of it, a mean over its F_r real frames, and back-propagates that loss times F_r / F (F: the minibatch's frames
over all ranks). Summing those gradients over ranks gives the gradient of the loss over all F frames, which is
what one process computes, so clipping, Adam and the EMA see the same numbers on every rank and as on one
(up to float rounding). This is DistributedDataParallel's all-reduce with a frame-weighted average instead of a
plain one; it is written out because the agents are driven through several methods (``task.forward``), not
one ``forward``, which DDP's hooks need.

Advantages are normalised with statistics of all ranks' frames, the IceMaze observation statistics merge all
ranks' frames, and the logged losses are frame-weighted over all ranks. SSL is one process's step on every
rank: the shared generator picks the same panoramas of the minibatch's frames, numbered as one process packs
them, the ranks that hold them hand them to all, and every rank computes the same InfoNCE loss over the same
in-batch negatives and back-propagates it times 1 / R. So an SSL run too steps as one process does; the price
is that each rank computes the whole SSL batch (``ssl.batch_size`` panoramas), which is not divided among them.

With ``device`` cuda (or auto on a GPU node) each rank runs on the GPU of its LOCAL_RANK: the sums over ranks of
CUDA tensors go over nccl, and what is gathered as objects goes from the CPU.
"""

from __future__ import annotations

from typing import Any

import torch

from pipeline.algos.ppo import (
    explained_variance,
)
from pipeline.algos.trainer import PPO_STATS, Learner, LearnerConfig, Rollouts
from pipeline.config import ConfigError
from pipeline.store import Episode
from pipeline.training.rank_episodes import EpisodeStub
from pipeline.training.ranks import Ranks

ADVANTAGE_EPS = 1e-8  # ppo.normalize_advantages' eps
NORM_INPUTS = ("goal_delta", "imu")  # what IceMazeAgent.update_obs_norm keeps statistics of


class DistributedLearner(Learner):
    """A :class:`Learner` whose ``update`` runs on every rank at once; use it only under torchrun."""

    def __init__(
        self, agent: torch.nn.Module, cfg: LearnerConfig, env_config: dict[str, Any], env: str, ranks: Ranks
    ) -> None:
        super().__init__(agent, cfg, env_config, env)
        self.ranks = ranks
        self._lengths = torch.zeros(0, dtype=torch.long)  # per update: every episode's steps, in global order
        self._slot = torch.zeros(0, dtype=torch.long)  # per update: each episode's row on this rank (-1: another's)
        modules = [agent, *((self.ssl,) if self.ssl else ())]  # the SSL module holds its projection and EMA branch
        ranks.broadcast_tensors([t for m in modules for t in m.state_dict().values()])

    def _resolve_device(self) -> torch.device:
        """``device`` as on one process, except that a rank's GPU is the one of its LOCAL_RANK, which
        torchrun_ranks made current: "cuda:N" would put every rank on one GPU."""
        device = super()._resolve_device()
        if device.type != "cuda":
            return device
        if device.index is not None:
            raise ConfigError(
                f"device={self.cfg.device}: under torchrun each rank takes the GPU of its LOCAL_RANK; set "
                "device=cuda or device=auto"
            )
        return torch.device("cuda", torch.cuda.current_device())

    def imitation_step(self, *args: Any, **kwargs: Any) -> dict[str, float]:
        raise ConfigError("algo=bc and algo=dagger train on one process: launch them without torchrun")

    # --------------------------------------------------------------------------------------------- update
    def _own_rollouts(self, episodes: list[Episode]) -> Rollouts:
        """This rank's rollouts; ``episodes`` is the global list (own ones full, others stubs), and the global
        minibatches of :meth:`Learner.update` map to this rank's rows through ``_slot``."""
        own = [i for i, ep in enumerate(episodes) if not isinstance(ep, EpisodeStub)]
        if not own:
            raise ConfigError(f"rank {self.ranks.rank} holds none of the {len(episodes)} episodes; collect more")
        slot = torch.full((len(episodes),), -1, dtype=torch.long)
        slot[own] = torch.arange(len(own))
        self._slot, self._lengths = slot, torch.tensor([len(ep) for ep in episodes], dtype=torch.long)
        return self._rollouts([episodes[i] for i in own], self.cfg.reward)

    def _step(self, prepared, r, idx, values, advantages, returns, value_only) -> tuple[torch.Tensor, float, dict]:
        """One gradient step on global minibatch ``idx`` (positions in the global episode list, on the CPU); this
        rank's part of it may be empty.

        Returns the frame-weighted losses over all ranks (policy, value, entropy, KL, clip fraction), the norm
        of the summed gradient before clipping, and the SSL statistics (the same on every rank).
        """
        cfg = self.cfg.ppo
        local = self._slot[idx]
        local = local[local >= 0].to(self.device)  # this rank's rows of ``r``, in the minibatch's order
        frames = r.mask[local].sum().to(torch.float64)
        weight = float(frames / self.ranks.all_sum(frames))  # every rank joins the sum, with or without frames
        self.optimizer.zero_grad(set_to_none=True)
        parts = torch.zeros(len(PPO_STATS), dtype=torch.float64)
        loss = None
        if len(local):
            loss, losses = self._ppo_loss(prepared, r, local, values, advantages, returns, value_only)
            loss = loss * weight
            parts = torch.tensor([t.item() for t in losses], dtype=torch.float64) * weight
        ssl_stats: dict[str, float] = {}
        ssl_out = self._ssl_step(r.inputs["frames"], r.mask, idx) if self.ssl and not value_only else None
        if ssl_out is not None:  # the same loss on every rank: its gradients sum to one process's
            ssl_stats = {"ssl_loss": ssl_out.loss.item(), "ssl_accuracy": float(ssl_out.accuracy)}
            ssl_term = self.cfg.ssl.weight * ssl_out.loss / self.ranks.world
            loss = ssl_term if loss is None else loss + ssl_term
        if loss is not None:
            loss.backward()
        if value_only:
            self._keep_only_value_grads()
        self._sum_gradients()
        grad_norm = torch.nn.utils.clip_grad_norm_(self._params(), cfg.max_grad_norm).item()
        self.optimizer.step()
        if self.ssl is not None and not value_only:
            self.ssl.update_target(self.agent.encoder)
        return self.ranks.all_sum(parts).tolist(), grad_norm, ssl_stats

    def _sum_gradients(self) -> None:
        """Sum every parameter's gradient over ranks in one all-reduce; a gradient no rank has stays None (Adam
        skips it, as on one process), one that only some ranks have counts as zero on the others."""
        params = list(self._params())
        present = self.ranks.all_sum(torch.tensor([p.grad is not None for p in params], dtype=torch.float32))
        used = [p for p, n in zip(params, present.tolist(), strict=True) if n > 0]
        if not used:
            return
        flat = torch.cat([(p.grad if p.grad is not None else torch.zeros_like(p)).reshape(-1) for p in used])
        flat = self.ranks.all_sum(flat)
        offset = 0
        for p in used:
            p.grad = flat[offset : offset + p.numel()].view_as(p).clone()
            offset += p.numel()

    # ---------------------------------------------------------------------------------------------- SSL
    def _ssl_frame_count(self, mask: torch.Tensor, idx: torch.Tensor) -> int:
        """The real frames of global minibatch ``idx`` on all ranks, as one process counts them."""
        return int(self._lengths[idx].sum())

    def _ssl_panoramas(self, frames: torch.Tensor, mask: torch.Tensor, idx: torch.Tensor, pick: torch.Tensor):
        """Frames ``pick`` of global minibatch ``idx``, numbered as one process packs its episodes' frames: each
        rank contributes those of its own episodes and every rank gets them all (gathered from the CPU)."""
        lengths = self._lengths[idx]
        ends = torch.cumsum(lengths, 0)
        position = torch.searchsorted(ends, pick, right=True)  # which episode of the minibatch holds each pick
        step = pick - (ends - lengths)[position]
        row = self._slot[idx[position]]
        mine = (row >= 0).nonzero().squeeze(1)
        local_lengths = mask.sum(dim=1).cpu()
        local_starts = torch.cumsum(local_lengths, 0) - local_lengths
        own = frames[(local_starts[row[mine]] + step[mine]).to(frames.device)].cpu()
        out = torch.empty((len(pick), *frames.shape[1:]), dtype=frames.dtype)
        for which, part in self.ranks.gather((mine, own)):
            out[which] = part
        return out.to(frames.device)

    # ---------------------------------------------------------------------------------- global statistics
    def _normalize(self, advantages: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """ppo.normalize_advantages with the mean and variance of every rank's real frames."""
        real = mask.bool()
        count, total = self.ranks.all_sum(torch.stack([real.sum().to(advantages.dtype), advantages[real].sum()]))
        mean = total / count
        var = self.ranks.all_sum(((advantages[real] - mean) ** 2).sum()) / count
        return (advantages - mean) / (var.sqrt() + ADVANTAGE_EPS) * mask.to(advantages.dtype)

    def _update_obs_norm(self, r) -> None:
        """Merge every rank's real frames into the observation statistics, identically on every rank (gathered
        from the CPU: a pickled CUDA tensor would come back on its sender's GPU)."""
        real = r.mask.bool()
        parts = self.ranks.gather({k: r.inputs[k][real].cpu() for k in NORM_INPUTS if k in r.inputs})
        frames = {k: torch.cat([p[k] for p in parts]).unsqueeze(1).to(self.device) for k in parts[0]}
        shape = next(iter(frames.values())).shape[:2]
        self.agent.update_obs_norm(frames, torch.ones(shape, dtype=torch.bool, device=self.device))

    def _batch_stats(self, values: torch.Tensor, returns: torch.Tensor, r) -> dict[str, float]:
        """Explained variance, mean reward and frames of the whole iteration, as one process logs them."""
        real = r.mask.bool()
        parts = self.ranks.gather((values[real].cpu(), returns[real].cpu(), r.rewards[real].cpu()))
        v, g, rewards = (torch.cat([p[i] for p in parts]) for i in range(3))
        ones = torch.ones_like(v, dtype=torch.bool)
        return {
            "explained_variance": explained_variance(v, g, ones),
            "mean_reward": float(rewards.mean()) if len(rewards) else 0.0,
            "frames": len(v),
        }
