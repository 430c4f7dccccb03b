"""Which envs an actor can run, how their configs resolve, and how their vector envs and policies are made.

Env modules are imported only when used: each entry holds small loader functions (``_imagenav_config`` and
the like) that import and return the env's config class or oracle, so an env still being written elsewhere
costs nothing until someone collects from it, and then fails with a message that says so.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium
from gymnasium.vector import AutoresetMode, SyncVectorEnv

from pipeline.actors.policies import (
    CheckpointPolicy,
    InfoOraclePolicy,
    MixturePolicy,
    OraclePolicy,
    RandomPolicy,
    bind_to_env,
)
from pipeline.config import from_dict, to_dict
from pipeline.envs import SYNTHETIC_ID
from pipeline.errors import NavpipeError
from pipeline.policy import Policy
from pipeline.store.schema import ICEMAZE_ID, IMAGENAV_ID, IMAGENAV_LAYOUT, register_layout

# An oracle is built as Oracle(env.unwrapped) and answers act(obs, info) -> action (OraclePolicy batches them).
OracleFactory = Callable[[gymnasium.Env], Any]


@dataclass(frozen=True)
class EnvEntry:
    """What the pipeline needs to know of one env; code that differs per env asks its entry, not its name."""

    name: str
    gym_id: str
    config_class: Callable[[], type]  # imports and returns the env's config dataclass
    oracle_class: Callable[[], OracleFactory]  # imports and returns the env's oracle class
    # The env registers its own vector env (Gymnasium's vector_entry_point): N worlds stepped as arrays.
    native_vector: bool = False
    # The info key where the env reports its oracle's action at every step (None: the oracle is run per sub-env).
    oracle_info: str | None = None
    # Train and test scenes (ImageNav): training actors play "train", evaluation plays the held-out "test".
    has_split: bool = False
    reward_names: Callable[[], tuple[str, ...]] = tuple  # imports and returns the rewards the learner recomputes
    agent: str | None = None  # the pipeline.models class a run on this env trains (None: not trainable)
    registers: str = "pipeline"  # the module whose import registers gym_id with Gymnasium
    # Named policies of this env beyond random and oracle: name -> a function that imports and returns a factory
    # ``(num_envs) -> Policy`` (ImageNav's pose-controller: the relative-pose controller on the true goal pose).
    named_policies: tuple[tuple[str, Callable[[], Callable[[int], Policy]]], ...] = ()
    # The env-config key naming a fixed episode set (ImageNav's episode_set): with one, seed index j plays the
    # set's episode j, through reset's options["episode_index"], whichever actor and world plays it.
    episode_set_key: str | None = None
    # Imports and returns the env's standard evaluation protocol (a module with task_fields(),
    # standard_env_config(), episode_count() and DESCRIPTION); None: the env has no fixed test set.
    benchmark: Callable[[], Any] | None = None

    @property
    def train_split(self) -> str | None:
        return "train" if self.has_split else None

    @property
    def eval_split(self) -> str | None:
        return "test" if self.has_split else None

    def plays_episode_set(self, env_config: dict[str, Any]) -> bool:
        """Whether ``env_config`` plays a fixed episode set (its episodes are then picked by seed index)."""
        return self.episode_set_key is not None and bool(env_config.get(self.episode_set_key))

    def load_benchmark(self) -> Any:
        """The env's standard evaluation protocol module, imported now (None where the env has none)."""
        return None if self.benchmark is None else _load(self.benchmark, f"the benchmark of env {self.name}")

    def rewards(self) -> tuple[str, ...]:
        """The reward names a run on this env may learn from (its env module's own list)."""
        return tuple(_load(self.reward_names, f"the rewards of env {self.name}"))

    def load_config_class(self) -> type:
        """The env's config dataclass, imported now."""
        return _load(self.config_class, f"the config of env {self.name}")

    def default_reward(self) -> str | None:
        """The reward the env itself plays when its config names none (its config class's default)."""
        cls = self.load_config_class()
        return next((f.default for f in dataclasses.fields(cls) if f.name == "reward"), None)


VECTOR_ENVS = ("native", "sync")  # the env's own vector env where it has one, or a SyncVectorEnv of single envs


class IceMazeOracle:
    """IceMaze's AdaptiveHallwayPolicy behind the oracle interface (``act(obs, info)``).

    That policy plans its route from the first info of an episode, which the actor only has after the env
    reset, so its own reset happens lazily on the first ``act`` of each episode.
    """

    def __init__(self, env: gymnasium.Env) -> None:
        from pipeline.envs.icemaze.scripted import AdaptiveHallwayPolicy

        self.policy = AdaptiveHallwayPolicy(env.unwrapped.layout)
        self._fresh = True

    def reset(self) -> None:
        self._fresh = True

    def act(self, obs: dict[str, Any], info: dict[str, Any]) -> Any:
        if self._fresh:
            self.policy.reset(info)
            self._fresh = False
        return self.policy(info)


def _imagenav_config() -> type:
    from pipeline.envs.imagenav.config import ImageNavConfig

    return ImageNavConfig


def _imagenav_pose_controller() -> Callable[[int], Policy]:
    from pipeline.relpose.controller import TruePosePolicy

    return TruePosePolicy


def _imagenav_benchmark() -> Any:
    from pipeline.envs.imagenav import benchmark

    return benchmark


def _imagenav_oracle() -> OracleFactory:
    from pipeline.envs.imagenav.scripted import GeodesicFollower

    return GeodesicFollower


def _icemaze_config() -> type:
    from pipeline.envs.icemaze.env import IceMazeConfig

    return IceMazeConfig


def _icemaze_oracle() -> OracleFactory:
    return IceMazeOracle  # its module import happens when it is built


def _imagenav_rewards() -> tuple[str, ...]:
    from pipeline.envs.imagenav.config import REWARDS

    return tuple(REWARDS)


def _icemaze_rewards() -> tuple[str, ...]:
    from pipeline.envs.icemaze.rewards import REWARDS

    return tuple(sorted(REWARDS))


def _synthetic_config() -> type:
    from pipeline.envs.synthetic import SyntheticConfig

    return SyntheticConfig


def _synthetic_oracle() -> OracleFactory:
    from pipeline.envs.synthetic import SyntheticOracle

    return SyntheticOracle


# The stand-in is stored as ImageNav is (same spaces and info); the store names no env but the package's own, so
# the actors, which play it, register its layout.
SYNTHETIC_LAYOUT = dataclasses.replace(IMAGENAV_LAYOUT, env_id=SYNTHETIC_ID)
register_layout(SYNTHETIC_LAYOUT)

ENVS = {
    "imagenav": EnvEntry(
        "imagenav",
        IMAGENAV_ID,
        _imagenav_config,
        _imagenav_oracle,
        native_vector=True,
        oracle_info="oracle_action",
        has_split=True,
        reward_names=_imagenav_rewards,
        agent="ImageNavAgent",
        named_policies=(("pose-controller", _imagenav_pose_controller),),
        episode_set_key="episode_set",
        benchmark=_imagenav_benchmark,
    ),
    "icemaze": EnvEntry(
        "icemaze", ICEMAZE_ID, _icemaze_config, _icemaze_oracle, reward_names=_icemaze_rewards, agent="IceMazeAgent"
    ),
    "synthetic": EnvEntry(
        "synthetic", SYNTHETIC_ID, _synthetic_config, _synthetic_oracle, registers="pipeline.envs.synthetic"
    ),
}


def env_entry(name: str) -> EnvEntry:
    """The registry's entry for ``name``, or one message listing the envs there are."""
    if name not in ENVS:
        raise NavpipeError(f"unknown env {name!r}; pick one of {', '.join(ENVS)}")
    return ENVS[name]


def _load(loader: Callable[[], Any], what: str) -> Any:
    """Call an entry's loader; an env module that is missing or broken becomes one clear message."""
    try:
        return loader()
    except ImportError as exc:
        raise NavpipeError(f"{what} ({loader.__name__}) cannot be imported: {exc}; is that env installed?") from None


def resolve_env_config(entry: EnvEntry, values: dict[str, Any], split: str | None) -> dict[str, Any]:
    """Every field of the env's config dataclass, defaults filled in and validated (ConfigError if bad); fields
    the class lists in ``LATER_FIELDS`` are left out while they hold the value that means "as before them"."""
    import pipeline  # noqa: F401  (registers the envs with Gymnasium)

    cls = _load(entry.config_class, f"the config of env {entry.name}")
    values = dict(values)
    if split is not None:
        if "split" not in {f.name for f in dataclasses.fields(cls)}:
            raise NavpipeError(f"env {entry.name} has no train/test split; drop --split")
        values["split"] = split
    resolved = to_dict(from_dict(cls, values, prefix="env_config."))
    later = getattr(cls, "LATER_FIELDS", {})
    return {k: v for k, v in resolved.items() if k not in later or v != later[k]}


def make_env(entry: EnvEntry, env_config: dict[str, Any]) -> gymnasium.Env:
    importlib.import_module(entry.registers)  # registers the env with Gymnasium (in a spawned actor too)
    return gymnasium.make(entry.gym_id, config=dict(env_config))


def make_vector_env(
    entry: EnvEntry, env_config: dict[str, Any], num_envs: int, kind: str = "native"
) -> gymnasium.vector.VectorEnv:
    """``num_envs`` worlds in this process, autoreset off: the actor resets finished ones itself, each with its
    episode's seed. ``kind="native"`` is the env's own vector env where it registers one (ImageNav: arrays
    over worlds, one render call per scene; it plays the same episodes, tests/test_vector_env.py), else a
    SyncVectorEnv of single envs, which ``kind="sync"`` always gives."""
    if kind not in VECTOR_ENVS:
        raise NavpipeError(f"vector_env={kind!r} is not one of {', '.join(VECTOR_ENVS)}")
    if kind == "native" and entry.native_vector:
        import pipeline  # noqa: F401  (registers the envs with Gymnasium)

        return gymnasium.make_vec(
            entry.gym_id,
            num_envs=num_envs,
            vectorization_mode="vector_entry_point",
            config=dict(env_config),
            autoreset_mode="disabled",
        )
    fns = [lambda: make_env(entry, env_config) for _ in range(num_envs)]
    return SyncVectorEnv(fns, autoreset_mode=AutoresetMode.DISABLED)


BUILTIN_POLICIES = ("random", "oracle")


def is_named_policy(spec: str) -> bool:
    """Whether ``spec`` names a policy (random, oracle or an env's named one) rather than a checkpoint path."""
    return spec in BUILTIN_POLICIES or any(spec == name for e in ENVS.values() for name, _ in e.named_policies)


def check_policy_spec(spec: str) -> None:
    """Fail before any process starts if --policy is neither a known policy nor an existing path."""
    if not is_named_policy(spec) and not Path(spec).exists():
        names = [*BUILTIN_POLICIES, *(name for e in ENVS.values() for name, _ in e.named_policies)]
        raise NavpipeError(f"--policy {spec!r} is neither one of {names} nor an existing checkpoint path")


def make_oracle(entry: EnvEntry, envs: gymnasium.vector.VectorEnv) -> Policy:
    """The env's oracle: read from the info where the env reports it (every world at once), else one oracle
    object per sub-env of a SyncVectorEnv."""
    if entry.oracle_info is not None:
        return InfoOraclePolicy(entry.oracle_info, envs.num_envs)
    return OraclePolicy(_load(entry.oracle_class, f"the oracle policy of env {entry.name}"), list(envs.envs))


def make_policy(
    spec: str,
    entry: EnvEntry,
    envs: gymnasium.vector.VectorEnv,
    oracle_mix: float = 0.0,
    env_config: dict[str, Any] | None = None,
) -> Policy:
    """The policy ``spec`` names (random, oracle or a checkpoint path); with ``oracle_mix`` > 0, DAgger's
    mixture of it and the env's oracle (:class:`MixturePolicy`). A policy with a ``bind_env`` method is given
    ``env_config`` (what the envs play), so it acts by the env's rules rather than copies of them."""
    named = dict(entry.named_policies)
    if spec == "random":
        policy = RandomPolicy(envs.single_action_space, envs.num_envs)
    elif spec == "oracle":
        return make_oracle(entry, envs)
    elif spec in named:
        policy = _load(named[spec], f"the {spec} policy of env {entry.name}")(envs.num_envs)
        bind_to_env(policy, env_config or {})
    elif is_named_policy(spec):
        raise NavpipeError(f"--policy {spec} is not a policy of env {entry.name}")
    else:
        space = envs.single_observation_space, envs.single_action_space
        policy = CheckpointPolicy(Path(spec), *space, envs.num_envs, env_config)
    if not oracle_mix:
        return policy
    return MixturePolicy(policy, make_oracle(entry, envs), oracle_mix, envs.num_envs)
