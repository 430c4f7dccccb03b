"""Run folders read for a report: a run's config, log lines, evaluations and where its stored episodes are.

A run folder is what ``navpipe train --run`` writes: ``config.yaml``, ``logs.jsonl``, ``eval/v<version>/`` (the
train loop's evaluations), ``checkpoints/*/eval*/`` (``navpipe eval``'s) and ``dataset/`` (its training shards).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.config import ConfigError, read_yaml_mapping
from pipeline.errors import NavpipeError
from pipeline.store import RolloutDataset
from pipeline.store.manifest import is_dataset

# What runs log per group: SR and SPL by difficulty for ImageNav; IceMaze logs SR per layout (which hallway was
# icy) instead, and SPL is not defined there.
METRICS = ("sr", "spl")
ICEMAZE_GROUPS = ("icy_left", "icy_right", "overall")


@dataclass
class EvalResult:
    """One ``navpipe eval`` (or in-training evaluation) of a run: its summary and where its episodes are."""

    version: int  # checkpoint version that was evaluated
    folder: Path  # holds results.json, table.md and dataset/
    split: str
    episodes: int
    summary: dict[str, float]

    @property
    def dataset(self) -> Path:
        return self.folder / "dataset"


@dataclass
class RunData:
    """What a report needs of one run folder: its config, its log lines and its evaluations."""

    name: str
    root: Path
    config: dict[str, Any]
    logs: list[dict[str, Any]]
    evals: list[EvalResult] = field(default_factory=list)  # sorted by (version, episodes)

    @property
    def env(self) -> str:
        return str(self.config.get("env", "imagenav"))

    @property
    def latest_eval(self) -> EvalResult | None:
        """The evaluation of the newest checkpoint, test split preferred (Table 1 reports held-out scenes)."""
        test = [e for e in self.evals if e.split == "test"]
        pool = test or self.evals
        return pool[-1] if pool else None

    @property
    def frames(self) -> int:
        return int(self.logs[-1].get("frames_total", 0)) if self.logs else 0


def _not_a_run_hint(root: Path) -> str:
    """Why ``root`` is not a run, in words that point at the folder the user probably meant."""
    if is_dataset(root):
        return f"{root} is a dataset, not a training run; pass the run folder that holds it ({root.parent})"
    if (root / "meta.json").is_file() and (root / "model.safetensors").is_file():
        run = root.parent.parent
        return f"{root} is a checkpoint, not a training run; pass its run folder ({run})"
    if (root / "results.json").is_file():
        return (
            f"{root} holds evaluation or probe results, not a training run; pass the run folder (navpipe train --run)"
        )
    return f"{root} is not a training run (no config.yaml and logs.jsonl); pass a folder written by navpipe train --run"


def read_logs(path: Path) -> list[dict[str, Any]]:
    """The log lines of a run; a half-written last line (the run is still going) is left out, not an error."""
    lines = path.read_text().splitlines()
    records = []
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            if number == len(lines):
                break
            raise NavpipeError(f"{path} line {number} is not JSON; the log is damaged, restore it or re-run") from None
    return records


def _checkpoint_version(checkpoint: str) -> int:
    """``.../ckpt_000012`` -> 12; -1 when the name says nothing (then the eval sorts first)."""
    tail = Path(checkpoint).name.rsplit("_", 1)[-1]
    return int(tail) if tail.isdigit() else -1


def find_evals(root: Path) -> list[EvalResult]:
    """Evaluations written by the train loop (``eval/v*/``) and by ``navpipe eval`` under the run's checkpoints."""
    found = []
    candidates = [*root.glob("eval/*/results.json"), *root.glob("checkpoints/*/eval*/results.json")]
    for path in sorted(set(candidates)):
        try:
            data = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue  # an evaluation being written right now; the next report will see it
        if not isinstance(data, dict) or "summary" not in data:
            continue
        found.append(
            EvalResult(
                version=_checkpoint_version(str(data.get("checkpoint") or data.get("policy", ""))),
                folder=path.parent,
                split=str(data.get("split") or ""),  # IceMaze has one maze and no split
                episodes=int(data.get("episodes", 0)),
                summary={k: float(v) for k, v in data["summary"].items()},
            )
        )
    return sorted(found, key=lambda e: (e.version, e.episodes))


def run_config(path: Path) -> dict[str, Any]:
    """A run's config.yaml as a mapping, or one line naming the problem (YAML's own message spans lines)."""
    try:
        return read_yaml_mapping(path)
    except ConfigError as exc:
        raise NavpipeError(f"{exc}; restore it from a copy of the run") from None


def load_run(path: str | Path, name: str | None = None) -> RunData:
    """Read a run folder, or raise NavpipeError naming what the folder is instead and what to pass."""
    root = Path(path)
    if not root.exists():
        raise NavpipeError(f"run folder {root} does not exist; pass a folder written by navpipe train --run")
    if not root.is_dir():
        raise NavpipeError(f"{root} is a file, not a run folder; pass a folder written by navpipe train --run")
    if not (root / "config.yaml").is_file() or not (root / "logs.jsonl").is_file():
        raise NavpipeError(_not_a_run_hint(root))
    config = run_config(root / "config.yaml")
    logs = read_logs(root / "logs.jsonl")
    if not logs:
        raise NavpipeError(f"run {root} has not logged an iteration yet; report on it after its first iteration")
    return RunData(name=name or root.name, root=root, config=config, logs=logs, evals=find_evals(root))


def load_runs(paths: list[str | Path]) -> list[RunData]:
    """Several runs, named by folder; two folders of the same name are told apart by their parent's name."""
    roots = [Path(p) for p in paths]
    names = [r.resolve().name for r in roots]
    labels = [f"{r.resolve().parent.name}/{n}" if names.count(n) > 1 else n for r, n in zip(roots, names, strict=True)]
    if len(set(labels)) != len(labels):
        raise NavpipeError(f"the same run is given twice ({', '.join(map(str, roots))}); pass each run once")
    return [load_run(r, label) for r, label in zip(roots, labels, strict=True)]


def sample_episode_source(run: RunData) -> tuple[Path, str, dict[str, Any]] | None:
    """Where a run's episodes to draw come from, as (dataset, what it is in words, ``RolloutDataset.episodes``
    filters): the latest evaluation dataset, else the run's newest training shards (only the newest policy
    version: a long run's whole training set is too much to scan for two episodes); None when it stored none."""
    ev = run.latest_eval
    if ev is not None and is_dataset(ev.dataset):
        return ev.dataset, f"evaluation of checkpoint v{ev.version} ({ev.split} split)", {}
    if is_dataset(run.root / "dataset"):
        shards = RolloutDataset.open(run.root / "dataset").manifest.shards
        if shards:
            version = max(s.policy_version for s in shards)
            what = f"training episodes of policy v{version} (the run has no evaluation dataset)"
            return run.root / "dataset", what, {"policy_version": version}
    return None
