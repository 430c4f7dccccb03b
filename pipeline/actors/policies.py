"""Behaviour policies the actors run: random, oracle and DAgger's mixture, checkpoints through a hook.

A policy acts on the batched observation of an actor's vector env and returns, per sub-env, the action, its
log-probability under the policy (stored as ``policy.log_prob``, for the PPO ratio) and a value estimate
(``policy.value``). ``reset(i, seed)`` starts a new episode in sub-env ``i``: a recurrent policy clears its
state, a stochastic one reseeds from the episode's seed, so an episode depends on its own seed only and
not on which sub-env or actor played it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

from pipeline.errors import NavpipeError
from pipeline.policy import Policy, PolicyOutput


def uniform_log_prob(space: gymnasium.Space) -> float:
    """log-density of the uniform distribution over an action space (what RandomPolicy samples from)."""
    if isinstance(space, gymnasium.spaces.Discrete):
        return -math.log(int(space.n))
    if isinstance(space, gymnasium.spaces.Box):
        return -float(np.sum(np.log(space.high.astype(np.float64) - space.low.astype(np.float64))))
    raise NavpipeError(f"random policy: unsupported action space {space}")


class RandomPolicy:
    """Uniform over the single-env action space; each episode's draws come from its own seed."""

    name = "random"
    version = 0

    def __init__(self, action_space: gymnasium.Space, num_envs: int) -> None:
        self.space = action_space
        self.log_prob = np.float32(uniform_log_prob(action_space))
        self._rngs = [np.random.default_rng(i) for i in range(num_envs)]

    def reset(self, env_index: int, seed: int, augmentation_seed: int = 0) -> None:
        self._rngs[env_index] = np.random.default_rng(seed)

    def _sample(self, rng: np.random.Generator) -> Any:
        if isinstance(self.space, gymnasium.spaces.Discrete):
            return int(self.space.start + rng.integers(int(self.space.n)))
        return rng.uniform(self.space.low, self.space.high).astype(self.space.dtype)

    def act(self, obs: dict[str, np.ndarray], infos: list[dict[str, Any]]) -> PolicyOutput:
        n = len(self._rngs)
        actions = np.asarray([self._sample(rng) for rng in self._rngs])
        return PolicyOutput(actions, np.full(n, self.log_prob, np.float32), np.zeros(n, np.float32))


class OraclePolicy:
    """The env's own privileged oracle, one per sub-env; deterministic, so log_prob is log(1) = 0."""

    name = "oracle"
    version = 0

    def __init__(self, oracle_factory: Callable[[Any], Any], sub_envs: list[gymnasium.Env]) -> None:
        self._factory = oracle_factory
        self._envs = [env.unwrapped for env in sub_envs]
        self._oracles = [oracle_factory(env) for env in self._envs]

    def reset(self, env_index: int, seed: int, augmentation_seed: int = 0) -> None:
        oracle = self._oracles[env_index]
        if hasattr(oracle, "reset"):
            oracle.reset()

    def act(self, obs: dict[str, np.ndarray], infos: list[dict[str, Any]]) -> PolicyOutput:
        n = len(self._oracles)
        single = [{k: v[i] for k, v in obs.items()} for i in range(n)]
        actions = np.asarray([o.act(single[i], infos[i]) for i, o in enumerate(self._oracles)])
        return PolicyOutput(actions, np.zeros(n, np.float32), np.zeros(n, np.float32))


class InfoOraclePolicy:
    """The env's oracle as the env itself reports it: ``info[key]`` holds the oracle's action from the current
    state (ImageNav's ``oracle_action``, the geodesic follower's choice). A native vector env computes it for
    every world as one array operation, so acting costs nothing; deterministic, so log_prob is 0."""

    name = "oracle"
    version = 0

    def __init__(self, key: str, num_envs: int) -> None:
        self.key, self.num_envs = key, num_envs

    def reset(self, env_index: int, seed: int, augmentation_seed: int = 0) -> None:
        pass  # stateless: the action is a function of the state the env reports

    def act(self, obs: dict[str, np.ndarray], infos: list[dict[str, Any]]) -> PolicyOutput:
        missing = [i for i, info in enumerate(infos) if self.key not in info]
        if missing:
            raise NavpipeError(f"oracle policy: sub-envs {missing} report no info[{self.key!r}]")
        actions = np.asarray([infos[i][self.key] for i in range(self.num_envs)])
        n = self.num_envs
        return PolicyOutput(actions, np.zeros(n, np.float32), np.zeros(n, np.float32))


class MixturePolicy:
    """DAgger's behaviour policy (Ross et al. 2011): at every step the oracle acts with probability ``beta``,
    else ``learner`` does. Both see every step, so a recurrent learner's state follows the whole episode; the
    coin flips come from the episode's own policy seed. ``policy.log_prob`` stores the log-probability of the
    acting component (0 for the deterministic oracle): mixture episodes are labelled data (their
    ``info.oracle_action``), not on-policy PPO samples."""

    def __init__(self, learner: Policy, oracle: Policy, beta: float, num_envs: int) -> None:
        if not 0.0 <= beta <= 1.0:
            raise NavpipeError(f"oracle_mix={beta} must be a probability in [0, 1]")
        self.learner, self.oracle, self.beta = learner, oracle, float(beta)
        self._rngs = [np.random.default_rng(i) for i in range(num_envs)]

    @property
    def name(self) -> str:
        return f"{self.learner.name}+oracle@{self.beta:g}"

    @property
    def version(self) -> int:
        return int(self.learner.version)

    def reset(self, env_index: int, seed: int, augmentation_seed: int = 0) -> None:
        self.learner.reset(env_index, seed, augmentation_seed)
        self.oracle.reset(env_index, seed, augmentation_seed)
        self._rngs[env_index] = np.random.default_rng([seed, 1])  # not the learner's own draws from ``seed``

    def act(self, obs: dict[str, np.ndarray], infos: list[dict[str, Any]]) -> PolicyOutput:
        mine, expert = self.learner.act(obs, infos), self.oracle.act(obs, infos)
        take = np.array([rng.random() < self.beta for rng in self._rngs])
        pick = take.reshape(-1, *([1] * (mine.actions.ndim - 1)))
        actions = np.where(pick, expert.actions, mine.actions)
        if hasattr(self.learner, "executed"):  # a policy that reads its previous action must see the one taken
            self.learner.executed(actions)
        return PolicyOutput(
            actions,
            np.where(take, expert.log_probs, mine.log_probs).astype(np.float32),
            mine.values,
        )


# A checkpoint loader turns a path into a Policy: (path, observation_space, action_space, num_envs) -> Policy.
CheckpointLoader = Callable[[Path, gymnasium.Space, gymnasium.Space, int], Policy]
_loader: CheckpointLoader | None = None


def default_checkpoint_loader() -> CheckpointLoader:
    """The checkpoint loader, ``pipeline.checkpoints.policy.load_policy``, imported only when first needed.

    Imported here, not at the top: actors must not import the checkpoint policy (and with it torch) when they
    load, only when an actor plays a checkpoint (docs/ARCHITECTURE.md section 2).
    """
    from pipeline.checkpoints.policy import load_policy

    return load_policy


def register_checkpoint_loader(loader: CheckpointLoader | None) -> None:
    """Install the function that loads checkpoints (default: :func:`default_checkpoint_loader`'s; tests may
    install a fake one)."""
    global _loader
    _loader = loader


def _resolve_loader() -> CheckpointLoader:
    if _loader is not None:
        return _loader
    try:
        return default_checkpoint_loader()
    except ImportError as exc:
        raise NavpipeError(
            f"checkpoint policies need the checkpoint loader (default_checkpoint_loader), which cannot be imported: "
            f"{exc}; use --policy random or --policy oracle"
        ) from None


def bind_to_env(policy: Any, env_config: dict[str, Any]) -> None:
    """Give a policy that has the optional ``bind_env`` hook (pipeline/policy.py) the config its envs play."""
    if hasattr(policy, "bind_env"):
        policy.bind_env(dict(env_config))


class CheckpointPolicy:
    """A trained policy loaded from a checkpoint path the first time it is used (lazily, in the actor)."""

    def __init__(
        self,
        path: Path,
        observation_space: gymnasium.Space,
        action_space: gymnasium.Space,
        num_envs: int,
        env_config: dict[str, Any] | None = None,
    ):
        self.path = Path(path)
        if not self.path.exists():
            raise NavpipeError(f"checkpoint {self.path} does not exist; pass --policy random, oracle or a checkpoint")
        self.name = str(self.path)
        self._args = (observation_space, action_space, num_envs)
        self._env_config = dict(env_config or {})  # what the envs play, for a policy that reads it (bind_env)
        self._policy: Policy | None = None

    @property
    def policy(self) -> Policy:
        if self._policy is None:
            policy = _resolve_loader()(self.path, *self._args)
            bind_to_env(policy, self._env_config)
            self._policy = policy
        return self._policy

    @property
    def version(self) -> int:
        return int(self.policy.version)

    def reset(self, env_index: int, seed: int, augmentation_seed: int = 0) -> None:
        self.policy.reset(env_index, seed, augmentation_seed)

    def act(self, obs: dict[str, np.ndarray], infos: list[dict[str, Any]]) -> PolicyOutput:
        return self.policy.act(obs, infos)

    def executed(self, actions: np.ndarray) -> None:
        """The actions the envs took (another policy's in a mixture), for a policy that reads its last action."""
        if hasattr(self.policy, "executed"):
            self.policy.executed(actions)
