"""A ``navpipe train`` run's config: the learner's, plus what the run plays (env, reward, curriculum), how
often it evaluates, and its imitation and DAgger settings (configs/train/*.yaml)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from pipeline.actors.envs import env_entry
from pipeline.algos.configs import DaggerConfig, ImitationConfig, LearnerConfig
from pipeline.config import ConfigError


@dataclass(frozen=True)
class CurriculumPhase:
    """From iteration ``start`` on, the training actors get ``env`` over ``train_env_overrides``.

    A phase changes the env, so its episodes go to a dataset of their own (a dataset holds one env config):
    ``dataset/`` for the first phase, ``dataset-phase<k>/`` for phase k. Evaluation always plays ``env_config``.
    """

    start: int = 0
    env: dict[str, Any] = field(default_factory=dict)
    name: str = ""  # a label for readers of the config; the logs record the phase number (curriculum/phase)


@dataclass(frozen=True)
class TrainConfig(LearnerConfig):
    """A training run. Defaults are a small CPU-scale ImageNav run; configs/train/ holds the paper's rows."""

    # The reward the learner recomputes from stored info: one of the env's (ImageNav dense | sparse, IceMaze
    # sparse | progress | min_distance). None: the one the env plays, env_config.reward or its config's default.
    reward: str | None = None
    env: Literal["imagenav", "icemaze"] = "imagenav"
    env_config: dict[str, Any] = field(default_factory=dict)  # fields of the env's config (split is set per use)
    # Env fields only the training actors use, over env_config: e.g. {start_distance: [1.0, 3.0]} trains on a
    # wider band of goal distances while evaluation keeps env_config's (the held-out task stays the same).
    train_env_overrides: dict[str, Any] = field(default_factory=dict)
    # The seed's phased training: e.g. a dry maze first, then ice with the swap. Empty: one phase throughout.
    curriculum: tuple[CurriculumPhase, ...] = ()
    # "ppo" (PPO, + SSL when ssl.enabled) collects every iteration; "bc" clones the stored actions of the
    # datasets named in imitation.datasets (pipeline/algos/imitation.py) and collects nothing; "dagger" plays
    # the mixture of dagger's schedule into the run's dataset each iteration, then clones the oracle labels of
    # every episode stored so far (the run's, plus imitation.datasets if any): the store is the aggregate.
    algo: Literal["ppo", "bc", "dagger"] = "ppo"
    imitation: ImitationConfig = field(default_factory=ImitationConfig)
    dagger: DaggerConfig = field(default_factory=DaggerConfig)
    # Start from this checkpoint's weights (and architecture) instead of a new agent: PPO fine-tuning of a BC
    # policy. value_warmup_iterations first train the value head alone (the policy stays as cloned); see also
    # ppo.policy_learning_rate.
    init_from: str | None = None
    value_warmup_iterations: int = 0
    iterations: int = 10
    episodes_per_iteration: int = 16
    actors: int = 2  # actor processes (one per core here); 1 plays in the learner's own process
    envs_per_actor: int = 2
    formats: tuple[str, ...] = ("mcap",)
    max_policy_lag: int = 0  # 0: synchronous on-policy; >0 also learns from shards up to this many versions old
    # Collection overlapped with learning (PPO): while the learner updates on iteration k's episodes, spawned
    # actors play iteration k+1's seed block with checkpoint k, so every iteration from 1 on learns from episodes
    # one version old (a policy lag of exactly 1; the stored behaviour log-probs keep the PPO ratio right).
    overlap: bool = False
    eval_every: int = 5  # iterations between evaluations on held-out test episodes (0: only at the end)
    eval_episodes: int = 24
    threads: int = 2  # torch threads for the learner (on the CPU; with device=cuda, for what stays there)
    # The training actors as Ray actors, as `navpipe collect --ray`: local | auto | HOST:PORT; None: local actor
    # processes. Under torchrun, rank 0 drives them. Evaluation always plays on local actor processes.
    ray: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        self._check_reward()
        for name in ("iterations", "episodes_per_iteration", "actors", "envs_per_actor", "threads"):
            if getattr(self, name) < 1:
                raise ConfigError(f"{name}={getattr(self, name)} must be >= 1")
        if self.episodes_per_iteration < self.ppo.num_minibatches:
            raise ConfigError(
                f"episodes_per_iteration={self.episodes_per_iteration} is below ppo.num_minibatches="
                f"{self.ppo.num_minibatches}; minibatches are sets of whole episodes"
            )
        if self.ray is not None and not str(self.ray).strip():
            raise ConfigError("ray= needs local (a Ray cluster for this run), auto (the running one) or HOST:PORT")
        if self.max_policy_lag < 0 or self.eval_every < 0 or self.eval_episodes < 0:
            raise ConfigError("max_policy_lag, eval_every and eval_episodes must be >= 0")
        if self.overlap and (self.algo != "ppo" or self.ray is not None):
            raise ConfigError("overlap=true overlaps PPO's collection with its update: algo=ppo, local actors (no ray)")
        if self.value_warmup_iterations < 0 or (self.value_warmup_iterations and self.algo != "ppo"):
            raise ConfigError("value_warmup_iterations must be >= 0, and is a PPO phase (algo=ppo)")
        if self.algo == "dagger" and self.imitation.label != "info.oracle_action":
            raise ConfigError(
                "algo=dagger learns the oracle's label of every step, whoever acted: set "
                "imitation.label=info.oracle_action"
            )
        if self.algo == "dagger" and self.imitation.max_episodes:
            raise ConfigError("imitation.max_episodes sizes BC's labelled set; DAgger reads every episode it stored")
        if self.imitation.frames_per_episode and self.model.memory != "none":
            raise ConfigError(
                "imitation.frames_per_episode samples frames apart from their episodes, which a recurrent agent "
                "cannot replay: set model.memory=none, or frames_per_episode=0 for whole episodes"
            )
        starts = [phase.start for phase in self.curriculum]
        if starts and (starts[0] != 0 or any(b <= a for a, b in zip(starts, starts[1:], strict=False))):
            raise ConfigError(
                f"curriculum starts {starts} must begin at 0 and increase: each phase names its first iteration"
            )

    def _check_reward(self) -> None:
        """Settle ``reward`` on one of the env's now, so a wrong name fails before anything is collected."""
        entry = env_entry(self.env)
        reward = self.reward or self.env_config.get("reward") or entry.default_reward()
        if reward not in entry.rewards():
            raise ConfigError(
                f"reward={reward!r} is not a reward of env {self.env}; pick one of {list(entry.rewards())}"
            )
        object.__setattr__(self, "reward", reward)  # frozen: the resolved name is what config.yaml records
