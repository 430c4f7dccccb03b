"""``navpipe eval``: play a policy on held-out episodes into an eval dataset; tabulate SR and SPL by difficulty in
the paper's Table 1 layout with 95% intervals (table.md), and keep one row per episode (results.json).

Three protocols decide what is played:

- ``standard`` (the default): the env's benchmark (ImageNav: the shipped ``test-v1`` set, 420 episodes, under the
  task's own rules; :mod:`pipeline.envs.imagenav.benchmark`), whatever the checkpoint trained on. Figures measured
  this way are comparable across checkpoints and with the paper's. An env without a fixed test set (IceMaze) plays
  its run's own config on held-out seeds.
- ``validation``: the standard protocol's rules on its validation set (ImageNav: ``val-v1``, 14 scenes in neither
  test-v1 nor training), for every choice between runs and checkpoints, so that the test set only reports.
- ``training``: the checkpoint's own training config (its episodes drawn from the test scenes), an explicit choice
  for following a run on the task it learns.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from pipeline.actors.collect import CollectConfig, collect
from pipeline.actors.envs import EnvEntry, is_named_policy
from pipeline.checkpoints.folders import ACCEPT_UNVERIFIED, WEIGHTS_FILE, weights_record  # no torch: read as bytes
from pipeline.checkpoints.run_folder import LOG_FILE, check_owner, run_lock
from pipeline.errors import NavpipeError
from pipeline.metrics import OUTCOMES, episode_row, episode_summary, table1_markdown
from pipeline.store import RolloutDataset
from pipeline.store.manifest import enclosing_dataset, is_dataset

STAGE = "eval"  # the owner its --out folder records (pipeline/checkpoints/run_folder.py)
PROTOCOLS = ("standard", "validation", "training")
PROTOCOL_SPLITS = {"standard": "test", "validation": "val", "training": "test"}  # the scenes each plays


def protocol_split(protocol: str) -> str:
    """The split a protocol plays unless told otherwise: the scenes of its episode set (training: the test ones)."""
    return PROTOCOL_SPLITS[protocol]


def protocol_env_config(entry: EnvEntry, protocol: str, run_env_config: dict[str, Any]) -> dict[str, Any]:
    """The env config a protocol plays: the run's with the benchmark's task fields (``standard``), or the run's
    own (``training``, or an env without a benchmark)."""
    if protocol not in PROTOCOLS:
        raise NavpipeError(f"protocol={protocol!r} is not one of {list(PROTOCOLS)}")
    benchmark = entry.load_benchmark()
    if protocol == "training" or benchmark is None:
        return dict(run_env_config)
    if protocol == "validation":
        return benchmark.standard_env_config(run_env_config, benchmark.VALIDATION_SET)
    return benchmark.standard_env_config(run_env_config)


def protocol_description(entry: EnvEntry, protocol: str) -> str:
    """One line naming what was played, for the table's caption and results.json."""
    benchmark = entry.load_benchmark()
    if protocol == "standard" and benchmark is not None:
        return f"standard protocol ({benchmark.DESCRIPTION})"
    if protocol == "validation" and benchmark is not None:
        return f"validation protocol ({benchmark.VALIDATION_DESCRIPTION})"
    if benchmark is None:
        return f"{entry.name}'s run config on held-out seeds ({entry.name} has no fixed test set)"
    return "training protocol (the checkpoint's own env config, episodes drawn from the held-out scenes)"


def held_kind(out: Path) -> str | None:
    """What ``out`` holds that another stage wrote, in words (None: nothing eval may not write beside): a
    dataset, a checkpoint or model folder, a run's checkpoints, a run folder or report, a LeRobot dataset."""
    if is_dataset(out):
        return "a dataset (manifest.json), whose folders the store owns"
    if (out / WEIGHTS_FILE).exists() or (out / "meta.json").exists():
        return f"a checkpoint (meta.json, {WEIGHTS_FILE}), a run's or a shipped model's, kept as written"
    if (out / "latest").is_file() or any(out.glob("ckpt_*")):
        return "a run's checkpoints (latest, ckpt_*)"
    if any((out / name).exists() for name in ("config.yaml", LOG_FILE, "checkpoints")):
        return f"a run folder or report (config.yaml, {LOG_FILE} or checkpoints/)"
    if (out / "meta" / "info.json").is_file():
        return "a LeRobot dataset (meta/info.json), such as a navpipe export"
    return None


def enclosing_kind(out: Path) -> tuple[Path, str] | None:
    """The folder ``out`` lies in that a stage keeps as it wrote it (a dataset, a checkpoint, a run's checkpoints,
    a LeRobot dataset), and what it is; a run folder is not one: train writes its evaluations in it."""
    inside = enclosing_dataset(out)
    if inside is not None:
        return inside, "the dataset"
    for folder in Path(out).resolve().parents:
        if (folder / WEIGHTS_FILE).exists() and (folder / "meta.json").exists():
            return folder, "the checkpoint"
        if (folder / "latest").is_file() and any(folder.glob("ckpt_*")):
            return folder, "the run checkpoints folder"
        if (folder / "meta" / "info.json").is_file():
            return folder, "the LeRobot dataset"
    return None


def check_eval_target(out: Path) -> None:
    """Refuse, before anything is played, an output folder that holds an evaluation or anything another stage
    wrote (a dataset, a run folder, a checkpoint, an export, a model folder), or lies in a folder a stage keeps as
    written (a dataset, whose folders the store owns, or a checkpoint); reads only."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise NavpipeError(f"--out {out} is a file; pass a folder for the evaluation")
    check_owner(out, STAGE)
    what = held_kind(out)
    if what is not None:
        raise NavpipeError(f"--out {out} holds {what}; pass another --out (eval writes only into a folder of its own)")
    if (out / "dataset").exists() or (out / "results.json").exists():
        raise NavpipeError(f"{out} already holds an evaluation; pass another --out")
    inside = enclosing_kind(out)
    if inside is not None:
        raise NavpipeError(
            f"--out {out} lies inside {inside[1]} {inside[0]}, which is kept as written; pass --out outside it "
            "(e.g. runs/eval-<name>)"
        )


def fixed_episode_count(entry: EnvEntry, env_config: dict[str, Any]) -> int | None:
    """How many episodes the env config's fixed episode set holds (None: episodes are drawn)."""
    benchmark = entry.load_benchmark()
    if not entry.plays_episode_set(env_config) or benchmark is None:
        return None
    return benchmark.episode_count(env_config[entry.episode_set_key])


def episode_subset(entry: EnvEntry, env_config: dict[str, Any], episodes: int, seed: int) -> list[int] | None:
    """Which of a fixed episode set's episodes ``episodes`` of them play: None for the whole set (seed index j
    plays its episode j), else the benchmark's stratified subset for ``seed`` (seed index j plays its j-th entry),
    since a set ordered scene by scene would give its first N episodes from one scene and difficulty."""
    available = fixed_episode_count(entry, env_config)
    if available is None or episodes >= available:
        return None
    benchmark = entry.load_benchmark()
    return list(benchmark.stratified_subset(env_config[entry.episode_set_key], episodes, seed))


def subset_env_config(
    entry: EnvEntry, env_config: dict[str, Any], episodes: int, seed: int
) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """``env_config`` with the subset ``episodes`` of its fixed set play (:func:`episode_subset`), and the record
    results.json keeps of it: how many of how many, the seed, the set's indices (None: the whole set, or drawn
    episodes). A subset the env config names already is refused: ``--episodes`` and ``--seed`` decide it."""
    benchmark = entry.load_benchmark()
    field = getattr(benchmark, "SUBSET_FIELD", None)
    if field is not None and env_config.get(field):
        raise NavpipeError(f"env_config.{field} is drawn from --episodes and --seed; leave it out")
    subset = episode_subset(entry, env_config, episodes, seed)
    if subset is None:
        return env_config, None
    record = {"episodes": len(subset), "of": fixed_episode_count(entry, env_config), "seed": seed, "indices": subset}
    return {**env_config, field: subset}, record


def policy_weights(policy: str | Path) -> dict[str, Any] | None:
    """A checkpoint's weights as results.json records them (sha256, verified); None for a named policy."""
    return None if is_named_policy(str(policy)) else weights_record(policy)


def played_description(entry: EnvEntry, protocol: str, env_config: dict[str, Any], subset: dict | None) -> str:
    """One line naming what was played: the protocol, the goal-swap control, and a subset of the set."""
    played = protocol_description(entry, protocol)
    if swap := env_config.get("goal_swap"):
        played += f"; goal-swap control: the set's episode i shows episode i+{swap}'s goal"
    if subset is not None:
        played += (
            f"; a stratified subset: {subset['episodes']} of its {subset['of']} episodes (the set's difficulty mix, "
            f"spread over its scenes), drawn by seed {subset['seed']}"
        )
    return played


def unverified_line(policy: str | Path, weights: dict[str, Any] | None) -> str:
    """The table's warning when the weights played were not verified (empty when they were, or no weights)."""
    if weights is None or weights["verified"]:
        return ""
    return (
        f"UNVERIFIED WEIGHTS: {policy}/meta.json records no weights_sha256, so its weights could not be checked "
        f"(loaded under {ACCEPT_UNVERIFIED}=1): these figures may not be the checkpoint's\n\n"
    )


def evaluate_policy(
    policy: str | Path,
    out: str | Path,
    *,
    entry: EnvEntry,
    env_config: dict[str, Any],
    episodes: int | None = None,
    protocol: str = "standard",
    actors: int = 2,
    seed: int = 0,
    split: str | None = "test",
    name: str | None = None,
    show_progress: bool = False,
) -> dict[str, Any]:
    """Play ``policy`` (a checkpoint folder or a named policy) on ``episodes`` episodes of ``env_config``: every
    episode of a fixed episode set by default (seed index j plays its episode j), a stratified subset of it for
    fewer, else that many drawn ones. The same seed gives the same episodes. Writes ``out/dataset``,
    ``out/results.json`` and ``out/table.md``; both say when a checkpoint's weights were unverified."""
    out = Path(out)
    available = fixed_episode_count(entry, env_config)
    if episodes is None:
        episodes = available or 60
    if available is not None and episodes > available:
        raise NavpipeError(
            f"--episodes={episodes} is more than the {available} episodes of "
            f"{env_config[entry.episode_set_key]!r}; pass at most {available}"
        )
    check_eval_target(out)
    weights = policy_weights(policy)
    env_config, drawn = subset_env_config(entry, env_config, episodes, seed)
    with run_lock(out, STAGE):  # one evaluation per folder; one that fails before playing leaves no folder
        check_eval_target(out)  # again, now that no one else can write
        started = time.perf_counter()
        collect(
            CollectConfig(
                env=entry.name,
                policy=str(policy),
                episodes=episodes,
                actors=max(1, min(actors, episodes)),
                envs_per_actor=1,
                formats=("mcap",),
                out=str(out / "dataset"),
                split=split,
                seed=seed,
                first_index=0,
                episodes_per_shard=max(1, episodes),
                env_config=dict(env_config),
            ),
            show_progress=show_progress,
        )
        wall = time.perf_counter() - started
        read = ["action", "info.collided", "info.geodesic_distance"] if entry.has_split else ["action"]
        played = sorted(RolloutDataset.open(out / "dataset").episodes(fields=read), key=lambda e: e.meta["seed_index"])
        summary = episode_summary(played)
        rows = [episode_row(ep) for ep in played]
        label = name or str(policy)
        result = {
            "policy": str(policy),
            "protocol": protocol,
            "played": played_description(entry, protocol, env_config, drawn),
            "env": entry.name,
            "env_config": env_config,
            "split": split,
            "seed": seed,
            "episodes": len(played),
            "subset": drawn,
            # A checkpoint's weights: sha256 and whether it matched meta.json's (False: unverified, played anyway).
            "weights": weights,
            "wall_s": round(wall, 1),
            "summary": summary,
            "outcomes": {o: sum(r["outcome"] == o for r in rows) for o in OUTCOMES},
            "per_episode": rows,
        }
        (out / "results.json").write_text(json.dumps(result, indent=1))
        caption = f"{result['played']}; {len(played)} episodes, seed {seed}; 95% intervals in parentheses\n\n"
        (out / "table.md").write_text(unverified_line(policy, weights) + caption + table1_markdown({label: summary}))
        return result


def evaluate_checkpoint(
    checkpoint: str | Path,
    out: str | Path,
    *,
    episodes: int,
    env: str = "imagenav",
    actors: int = 2,
    env_config: dict[str, Any] | None = None,
    seed: int = 0,
    split: str | None = "test",
    show_progress: bool = False,
) -> dict[str, Any]:
    """A checkpoint on ``episodes`` drawn episodes of its run's own env config (the training protocol): what a
    training run's held-out evaluation follows, on the task it learns."""
    from pipeline.actors.envs import env_entry
    from pipeline.checkpoints.folders import resolve_checkpoint

    checkpoint = resolve_checkpoint(checkpoint)
    return evaluate_policy(
        checkpoint,
        out,
        entry=env_entry(env),
        env_config=dict(env_config or {}),
        episodes=episodes,
        protocol="training",
        actors=actors,
        seed=seed,
        split=split,
        name=checkpoint.parent.parent.name or str(checkpoint),
        show_progress=show_progress,
    )
