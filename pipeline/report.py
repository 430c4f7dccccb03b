"""``navpipe report``: one markdown report with PNG figures for one or more training runs.

What it holds, in the paper's layouts (seeds/ssl-sparse-rewards-imagenav.txt):

- learning curves of SR and SPL by difficulty against frames (Figure 4), one line per run, from ``logs.jsonl``:
  the evaluation points where a run has them, else the SR/SPL of each iteration's own training episodes;
- Table 1 (SR and SPL per difficulty) from each run's latest evaluation (``eval/v<version>/results.json``);
- Table 2 (linear-probe top-5 / top-1) from probe result files (``navpipe probe``'s ``results.json``) found in a
  run folder or passed with ``--probes``; the probe job's confusion-matrix PNGs are copied alongside;
- top-down maps of sample episodes from a run's evaluation dataset (Figure 6): the path with start, goal and a few
  observation panoramas along it, one success and one failure when both exist;
- for IceMaze runs, SR by icy layout against frames and a table; for them or with ``--icemaze``, the paths on both
  hallway layouts (a trained run's stored episodes, else the scripted reference policies').

Everything is read from files the other stages write (the learner is imported only for Table 1's formatter), so a
report can be made of runs copied from anywhere. Probe results are read as JSON rather than through the probes
package, because ``probes`` imports ``pipeline`` and never the reverse.
Notebooks call the same functions (``load_run``, ``plot_learning_curves``, ``table1_rows`` ...).
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import NavpipeError
from pipeline.metrics import DIFFICULTY_ORDER, table1_markdown

METRICS = ("sr", "spl")
# IceMaze runs log SR per layout (which hallway was icy) where ImageNav logs it per difficulty; SPL is not defined.
ICEMAZE_GROUPS = ("icy_left", "icy_right", "overall")
PANORAMA_FIELDS = tuple(f"observation.images.rgb_{k}" for k in range(4))
GOAL_FIELDS = tuple(f"observation.images.goal_{k}" for k in range(4))


def _pyplot():
    """pyplot on the Agg backend (the CLI runs without a display), unless the host already chose a backend: a
    notebook kernel sets MPLBACKEND to its inline backend, and switching that off would hide every figure."""
    import os
    import sys

    import matplotlib

    if "matplotlib.pyplot" not in sys.modules and not os.environ.get("MPLBACKEND"):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# ------------------------------------------------------------------------------------------------- run folders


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
    if (root / "manifest.json").is_file():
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
                version=_checkpoint_version(str(data.get("checkpoint", ""))),
                folder=path.parent,
                split=str(data.get("split") or ""),  # IceMaze has one maze and no split
                episodes=int(data.get("episodes", 0)),
                summary={k: float(v) for k, v in data["summary"].items()},
            )
        )
    return sorted(found, key=lambda e: (e.version, e.episodes))


def load_run(path: str | Path, name: str | None = None) -> RunData:
    """Read a run folder, or raise NavpipeError naming what the folder is instead and what to pass."""
    import yaml

    root = Path(path)
    if not root.exists():
        raise NavpipeError(f"run folder {root} does not exist; pass a folder written by navpipe train --run")
    if not root.is_dir():
        raise NavpipeError(f"{root} is a file, not a run folder; pass a folder written by navpipe train --run")
    if not (root / "config.yaml").is_file() or not (root / "logs.jsonl").is_file():
        raise NavpipeError(_not_a_run_hint(root))
    try:
        config = yaml.safe_load((root / "config.yaml").read_text()) or {}
    except yaml.YAMLError as exc:
        raise NavpipeError(f"{root}/config.yaml is not valid YAML ({exc}); restore it from the run") from None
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


# ------------------------------------------------------------------------------------------------- curves


@dataclass
class Curve:
    """SR or SPL of one run at one difficulty against frames; ``source`` says which episodes it averages."""

    frames: np.ndarray
    values: np.ndarray
    source: str  # "eval" or "train"


def learning_curves(
    run: RunData, metrics: tuple[str, ...] = METRICS, groups: tuple[str, ...] = DIFFICULTY_ORDER
) -> dict[str, Curve]:
    """``{"spl/easy": Curve, ...}``: evaluation points where the run has any, else its training episodes'.

    One source per run, so a line never mixes held-out and training episodes (they are not comparable).
    """
    has_eval = any(k.startswith("eval/sr/") for r in run.logs for k in r)
    prefix, source = ("eval/", "eval") if has_eval else ("", "train")
    curves = {}
    for metric in metrics:
        for difficulty in groups:
            key = f"{prefix}{metric}/{difficulty}"
            points = [(r["frames_total"], r[key]) for r in run.logs if key in r and "frames_total" in r]
            if points:
                xs, ys = zip(*points, strict=True)
                curves[f"{metric}/{difficulty}"] = Curve(np.asarray(xs, float), np.asarray(ys, float), source)
    return curves


def curve_label(run: RunData, source: str) -> str:
    if source == "eval":
        episodes = run.config.get("eval_episodes")
        return f"{run.name} (eval{f', {episodes} episodes' if episodes else ''})"
    return f"{run.name} (training episodes)"


def frames_tick(x: float, _pos: int | None = None) -> str:
    """Tick labels like 250k and 1.5M: runs span from hundreds of frames (CPU smoke runs) to 400M (the paper)."""
    for scale, suffix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(x) >= scale:
            return f"{x / scale:g}{suffix}"
    return f"{x:g}"


def plot_learning_curves(
    runs: list[RunData],
    path: str | Path | None = None,
    metrics: tuple[str, ...] = METRICS,
    groups: tuple[str, ...] = DIFFICULTY_ORDER,
):
    """Figure 4 layout: SR (top) and SPL (bottom) against frames, one column per difficulty, one line per run.

    IceMaze runs pass ``metrics=("sr",), groups=ICEMAZE_GROUPS``. Returns the figure (for notebooks) after saving
    it to ``path`` if one is given.
    """
    from matplotlib.ticker import FuncFormatter

    plt = _pyplot()
    fig, axes = plt.subplots(
        len(metrics),
        len(groups),
        figsize=(3.4 * len(groups), 0.6 + 2.6 * len(metrics)),
        squeeze=False,
        sharex=True,
        sharey=True,
    )
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    handles: dict[str, Any] = {}
    for i, run in enumerate(runs):
        curves = learning_curves(run, metrics, groups)
        for row, metric in enumerate(metrics):
            for col, difficulty in enumerate(groups):
                curve = curves.get(f"{metric}/{difficulty}")
                if curve is None:
                    continue
                style = "-o" if curve.source == "eval" else "--."
                label = curve_label(run, curve.source)
                (line,) = axes[row, col].plot(
                    curve.frames, curve.values, style, color=colours[i % len(colours)], ms=4, label=label
                )
                handles.setdefault(label, line)
    for row, metric in enumerate(metrics):
        for col, difficulty in enumerate(groups):
            ax = axes[row, col]
            if not ax.lines:
                text = f"no {difficulty.replace('_', ' ')} episodes"
                ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes)
            ax.set_ylim(-0.03, 1.03)
            ax.xaxis.set_major_formatter(FuncFormatter(frames_tick))
            ax.grid(alpha=0.3)
            if row == 0:
                ax.set_title(difficulty.replace("_", " ").upper())
            if col == 0:
                ax.set_ylabel(metric.upper())
            if row == len(metrics) - 1:
                ax.set_xlabel("frames of experience")
    ncol = min(3, max(1, len(handles)))
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=ncol, fontsize=8, frameon=False)
    legend_inches = 0.3 + 0.2 * math.ceil(len(handles) / ncol)
    fig.tight_layout(rect=(0, legend_inches / fig.get_figheight(), 1, 1))
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig


# ------------------------------------------------------------------------------------------------- Table 1


def table1_rows(runs: list[RunData]) -> dict[str, dict[str, float]]:
    """Each run's latest evaluation summary, keyed by run name, for ``table1_markdown``."""
    return {run.name: run.latest_eval.summary for run in runs if run.latest_eval is not None}


def _method(config: dict[str, Any]) -> tuple[str, str, str]:
    """Table 1's method columns from a run config: data augmentation, auxiliary loss, reward shaping."""
    augment = config.get("augment") or {}
    aug = {"episodic": "EPI.", "inconsistent": "INC.", "none": "none"}.get(augment.get("mode", "episodic"), "?")
    if augment.get("strong_in_rl"):
        aug += " + strong in RL"
    aux = "SSL" if (config.get("ssl") or {}).get("enabled") else ""
    shaping = "Δ_dtg" if config.get("reward", "dense") == "dense" else ""
    return aug, aux, shaping


def _evaluated(ev: EvalResult | None) -> str:
    if ev is None:
        return "not evaluated"
    return f"v{ev.version}, {ev.episodes} {ev.split + ' ' if ev.split else ''}episodes"


def icemaze_markdown(runs: list[RunData]) -> str:
    """IceMaze runs' latest evaluation: success (reaching the goal) per layout, the reward trained on, and how
    long episodes were (a policy that switches hallways takes about twice as long when the near one is icy)."""
    lines = [
        "| run | reward | value head | icy left SR | icy right SR | overall SR | mean episode length | frames "
        "| evaluated |",
        "|---|---|---|---:|---:|---:|---:|---:|---|",
    ]
    for run in runs:
        ev = run.latest_eval
        s = ev.summary if ev else {}
        cells = ["-" if s.get(f"sr/{g}") is None else f"{s[f'sr/{g}']:.2f}" for g in ICEMAZE_GROUPS]
        length = "-" if "episode_length" not in s else f"{s['episode_length']:.1f}"
        head = (run.config.get("model") or {}).get("value_head", "scalar")
        lines.append(
            f"| {run.name} | {run.config.get('reward', '?')} | {head} | {' | '.join(cells)} | {length} | "
            f"{run.frames:,} | {_evaluated(ev)} |"
        )
    return "\n".join(lines) + "\n"


def runs_markdown(runs: list[RunData]) -> str:
    """The runs compared: Table 1's method columns, how far each trained, which evaluation Table 1 shows, and the
    overall gain over the first run (the paper puts gains over its baseline, Row 4, in parentheses)."""
    base = runs[0].latest_eval.summary if runs and runs[0].latest_eval else None
    lines = [
        "| run | data aug. | aux. loss | reward shaping | encoder | iterations | frames | evaluated "
        "| SR gain | SPL gain |",
        "|---|---|---|---|---|---:|---:|---|---:|---:|",
    ]
    for run in runs:
        aug, aux, shaping = _method(run.config)
        ev = run.latest_eval
        where = _evaluated(ev)
        gains = ["", ""]
        if ev and base and run is not runs[0]:
            for i, metric in enumerate(METRICS):
                a, b = ev.summary.get(f"{metric}/overall"), base.get(f"{metric}/overall")
                gains[i] = "-" if a is None or b is None else f"{a - b:+.2f}"
        elif ev and base:
            gains = ["baseline", "baseline"]
        model = run.config.get("model") or {}
        encoder = "blind (no images)" if model.get("blind") else model.get("encoder", "?")
        lines.append(
            f"| {run.name} | {aug} | {aux} | {shaping} | {encoder} | {len(run.logs)} | {run.frames:,} | {where} | "
            f"{gains[0]} | {gains[1]} |"
        )
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------- Table 2


@dataclass
class ProbeResults:
    """One ``navpipe probe`` results.json: rows (name, kind, encoder, result with top1/top5/confusion) and data."""

    path: Path
    record: dict[str, Any]

    @property
    def rows(self) -> list[dict[str, Any]]:
        return list(self.record.get("rows", []))

    @property
    def confusion_pngs(self) -> list[Path]:
        return sorted(self.path.parent.glob("confusion_*.png"))


def _is_probe_record(data: Any) -> bool:
    return isinstance(data, dict) and isinstance(data.get("rows"), list) and "classes" in data


def find_probe_results(folders: list[Path], explicit: bool = False) -> list[ProbeResults]:
    """Probe results.json files in ``folders`` (the folder itself and up to two levels below it).

    ``explicit`` folders (``--probes``) must hold at least one; run folders are only searched.
    """
    found: dict[Path, ProbeResults] = {}
    for folder in folders:
        folder = Path(folder)
        if explicit and not folder.exists():
            raise NavpipeError(f"--probes {folder} does not exist; pass the --out folder of a navpipe probe run")
        if folder.is_file():
            candidates = [folder]
        else:
            candidates = [
                *folder.glob("results.json"),
                *folder.glob("*/results.json"),
                *folder.glob("*/*/results.json"),
            ]
        hits = []
        for path in sorted(candidates):
            try:
                data = json.loads(path.read_text())
            except (OSError, json.JSONDecodeError):
                continue
            if _is_probe_record(data):
                hits.append(ProbeResults(path.resolve(), data))
        if explicit and not hits:
            raise NavpipeError(
                f"--probes {folder} holds no probe results.json; pass the --out folder of a navpipe probe run"
            )
        for hit in hits:
            found.setdefault(hit.path, hit)
    return list(found.values())


def _trial_spread(row: dict[str, Any], key: str) -> str:
    """`` ± std`` over the probe's trials when there were several (the paper averages 3 trials)."""
    values = [t[key] for t in row.get("trials") or [] if key in t]
    return f" ± {100 * float(np.std(values)):.1f}" if len(values) > 1 else ""


def table2_markdown(results: ProbeResults) -> str:
    """Table 2 layout: Method | Encoder | Top-5 | Top-1 | top-1 gain over the baseline row, in points."""
    rows = results.rows
    baseline = next((r for r in rows if r.get("name") == results.record.get("baseline")), None)
    lines = [
        "| Method | Encoder | Top-5 acc (%) | Top-1 acc (%) | Top-1 gain vs baseline |",
        "|---|---|---|---|---|",
    ]
    for row in rows:
        res = row["result"]
        gain = "baseline" if row is baseline else ""
        if baseline is not None and row is not baseline:
            gain = f"({100 * (res['top1'] - baseline['result']['top1']):+.1f})"
        top5 = f"{100 * res['top5']:.1f}{_trial_spread(row, 'top5')}"
        top1 = f"{100 * res['top1']:.1f}{_trial_spread(row, 'top1')}"
        encoder = (row.get("encoder") or {}).get("name", "?")
        lines.append(f"| {row['name']} | {encoder} | {top5} | {top1} | {gain} |")
    classes = results.record.get("classes") or []
    val = ((results.record.get("data") or {}).get("splits") or {}).get("val") or {}
    if classes and val:
        balance = np.asarray(list((val.get("class_balance") or {}).values()), dtype=float)
        majority = 100 * balance.max() / balance.sum() if balance.size and balance.sum() else float("nan")
        lines += [
            "",
            f"Validation: {val.get('images', '?')} views from {len(val.get('scene_ids', []))} held-out scenes, "
            f"{len(classes)} room types; chance top-1 {100 / len(classes):.1f}%, majority class {majority:.1f}%.",
        ]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------- Figure 6


def pick_sample_episodes(dataset: str | Path, count: int = 2, **filters: Any) -> list[str]:
    """Episode ids to show: the longest success and the longest failure when both exist (the paper's Figure 6
    shows one of each), else the longest episodes. Only metadata and poses are decoded for the choice;
    ``filters`` are those of ``RolloutDataset.shards`` (e.g. ``policy_version``)."""
    from pipeline.store import RolloutDataset

    metas = [ep.meta for ep in RolloutDataset.open(dataset).episodes(fields=["observation.state"], **filters)]
    by_length = sorted(metas, key=lambda m: -int(m.get("steps", 0)))
    wins = [m for m in by_length if m.get("success")]
    losses = [m for m in by_length if not m.get("success")]
    chosen = ([wins[0]] if wins else []) + ([losses[0]] if losses else [])
    for m in by_length:
        if len(chosen) >= count:
            break
        if m not in chosen:
            chosen.append(m)
    return [str(m["episode_id"]) for m in chosen[:count]]


def load_episodes(dataset: str | Path, episode_ids: list[str], **filters: Any) -> list:
    """The named episodes with poses and panoramas, in the order asked for."""
    from pipeline.store import RolloutDataset

    fields = ["observation.state", *PANORAMA_FIELDS, *GOAL_FIELDS]
    wanted = set(episode_ids)
    found = {
        str(ep.meta["episode_id"]): ep
        for ep in RolloutDataset.open(dataset).episodes(fields=fields, **filters)
        if str(ep.meta["episode_id"]) in wanted
    }
    return [found[e] for e in episode_ids if e in found]


def episode_path(episode) -> np.ndarray:
    """(T + 1, 3) poses: the pose before every action, then the final pose."""
    poses = np.asarray(episode.data["observation.state"], dtype=float)
    final = (episode.meta.get("final_info") or {}).get("pose")
    return np.concatenate([poses, np.asarray(final, float).reshape(1, 3)]) if final is not None else poses


def panorama_steps(steps: int, count: int = 4) -> list[int]:
    """Evenly spaced frame indices from the first to the last observation."""
    return sorted({int(round(t)) for t in np.linspace(0, max(steps - 1, 0), count)})


def plot_episode_figure6(episode, env_config: dict[str, Any], path: str | Path | None = None, frames: int = 4):
    """Figure 6 layout for one ImageNav episode: the top-down map with the path, start, goal and the places the
    shown observations were taken (numbered) on the left; the goal panorama and the observations on the right."""
    from pipeline.envs.imagenav.env import load_apartment, make_config
    from pipeline.envs.imagenav.topdown import plot_topdown

    plt = _pyplot()
    cfg = make_config({k: v for k, v in env_config.items() if k != "episode_set"})
    apartment = load_apartment(cfg.scene_seed, int(episode.meta["scene_id"]), cfg.layout)
    poses = episode_path(episode)
    steps = panorama_steps(len(episode), frames)
    meta = episode.meta
    rows = [("goal", np.stack([episode.data[f][0] for f in GOAL_FIELDS]))]
    rows += [(f"t={t}", np.stack([episode.data[f][t] for f in PANORAMA_FIELDS])) for t in steps]
    fig = plt.figure(figsize=(11, max(4.8, 1.3 * len(rows) + 0.6)))
    grid = fig.add_gridspec(len(rows), 2, width_ratios=[1.0, 1.15], wspace=0.35, hspace=0.25)
    ax = fig.add_subplot(grid[:, 0])
    outcome = "success" if meta.get("success") else "failure"
    title = (
        f"{meta['episode_id']} ({meta.get('difficulty', '?')}): {outcome}, SPL {meta.get('spl', 0):.2f}\n"
        f"{len(episode)} steps, start {meta.get('geodesic_start_distance', float('nan')):.2f} m away, path "
        f"{meta.get('path_length', 0):.2f} m, stopped {meta.get('geodesic_distance', float('nan')):.2f} m away"
    )
    plot_topdown(ax, apartment, poses[:, :2], start=meta.get("start_pose"), goal=meta.get("goal_pose"), title=title)
    rooms = ax.get_legend()  # plot_topdown's legend of room types; keep it beside the one of the markers
    ax.legend(loc="upper left", bbox_to_anchor=(0.0, -0.01), ncol=3, fontsize=7, frameon=False)
    if rooms is not None:
        ax.add_artist(rooms)
    for t in steps:
        ax.plot(*poses[t, :2], "s", color="navy", ms=4)
        ax.annotate(f"t={t}", poses[t, :2], xytext=(5, -10), textcoords="offset points", fontsize=7, color="navy")
    for k, (label, pano) in enumerate(rows):
        sub = fig.add_subplot(grid[k, 1])
        sub.imshow(np.concatenate(list(pano), axis=1))
        sub.set_xticks([])
        sub.set_yticks([])
        sub.set_ylabel(label, rotation=0, ha="right", va="center", fontsize=9)
    if path is not None:
        fig.savefig(path, dpi=100, bbox_inches="tight")
    return fig


def sample_episode_source(run: RunData) -> tuple[Path, str, dict[str, Any]] | None:
    """Where Figure 6's episodes come from: the latest evaluation dataset, else the run's newest training shards
    (only the newest policy version: a long run's whole training set is too much to scan for two episodes)."""
    from pipeline.store import RolloutDataset

    ev = run.latest_eval
    if ev is not None and (ev.dataset / "manifest.json").is_file():
        return ev.dataset, f"evaluation of checkpoint v{ev.version} ({ev.split} split)", {}
    if (run.root / "dataset" / "manifest.json").is_file():
        shards = RolloutDataset.open(run.root / "dataset").manifest.shards
        if shards:
            version = max(s.policy_version for s in shards)
            what = f"training episodes of policy v{version} (the run has no evaluation dataset)"
            return run.root / "dataset", what, {"policy_version": version}
    return None


# ------------------------------------------------------------------------------------------------- IceMaze


@dataclass
class IceMazePath:
    """One IceMaze episode drawn on the maze: who played it, the layout, the path and how it ended."""

    label: str
    icy_hallway: str
    path: np.ndarray  # (N, 2) x, y
    termination: str
    steps: int


def scripted_icemaze_paths(seed: int = 0) -> list[IceMazePath]:
    """The two scripted reference policies on both layouts (the README picture's episodes, one seed).

    The policies steer from the privileged pose only, so the sensors are made tiny: the paths are the same and the
    four episodes cost seconds.
    """
    from pipeline.envs.icemaze import IceMazeEnv
    from pipeline.envs.icemaze.policies import AdaptiveHallwayPolicy, FixedHallwayPolicy, run_episode

    env = IceMazeEnv(
        rgb_height=8, rgb_width=8, depth_height=8, depth_width=8, lidar_channels=2, lidar_azimuths=8, occupancy_size=8
    )
    policies = {
        "adaptive (turns back when stuck)": AdaptiveHallwayPolicy(env.layout),
        "always right": FixedHallwayPolicy(env.layout, hallway="right"),
    }
    out = []
    try:
        for icy in ("left", "right"):
            for label, policy in policies.items():
                result = run_episode(env, policy, seed, {"icy_hallway": icy})
                out.append(IceMazePath(label, icy, result.path, result.termination, result.steps))
    finally:
        env.close()
    return out


def stored_icemaze_paths(dataset: str | Path, label: str, **filters: Any) -> list[IceMazePath]:
    """The first stored episode of each layout in an IceMaze dataset (a trained agent's, from its poses);
    ``filters`` are those of ``RolloutDataset.shards``."""
    from pipeline.store import RolloutDataset

    out: dict[str, IceMazePath] = {}
    for ep in RolloutDataset.open(dataset).episodes(fields=["observation.state"], **filters):
        icy = str(ep.meta.get("icy_hallway"))
        if icy in out:
            continue
        poses = episode_path(ep)
        out[icy] = IceMazePath(label, icy, poses[:, :2], str(ep.meta.get("termination", "?")), len(ep))
        if len(out) == 2:
            break
    return [out[k] for k in sorted(out)]


def plot_icemaze_paths(paths: list[IceMazePath], path: str | Path | None = None):
    """The maze from above, one panel per layout: walls, both ramps (the icy one blue), start, goal and paths.

    Also draws the README picture (bench/bench_icemaze.py).
    """
    from matplotlib.patches import Circle, Rectangle

    from pipeline.envs.icemaze import IceMazeConfig
    from pipeline.envs.icemaze.maze import MazeLayout

    plt = _pyplot()
    layout, goal_radius = MazeLayout(), IceMazeConfig().goal_radius
    fig, axes = plt.subplots(1, 2, figsize=(9, 5.6), constrained_layout=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    labels = list(dict.fromkeys(p.label for p in paths))
    for ax, icy in zip(axes, ("left", "right"), strict=True):
        for wall in layout.walls():
            ax.add_patch(Rectangle((wall.x - wall.hx, wall.y - wall.hy), 2 * wall.hx, 2 * wall.hy, color="0.35"))
        low, high = layout.ramp_span()
        for hallway, x in layout.hallway_x.items():
            colour = "tab:blue" if hallway == icy else "tab:olive"
            label = "icy ramp (mu 0.05)" if hallway == icy else "dry ramp"
            ax.add_patch(
                Rectangle((x - layout.hall / 2, low), layout.hall, high - low, color=colour, alpha=0.25, label=label)
            )
        ax.add_patch(Circle(layout.goal, goal_radius, color="tab:red", alpha=0.6, label="goal"))
        for p in (p for p in paths if p.icy_hallway == icy):
            colour = colours[(labels.index(p.label) + 2) % len(colours)]
            ax.plot(*p.path.T, color=colour, lw=2, label=f"{p.label}: {p.termination}, {p.steps} steps")
            ax.plot(*p.path[-1], "o", color=colour)
        ax.plot(*layout.start[:2], "k^", ms=9, label="start")
        ax.set(xlim=(-0.3, layout.width + 0.3), ylim=(-0.3, layout.height + 0.3), aspect="equal")
        ax.set_title(f"{icy} hallway icy")
        ax.legend(loc="center", fontsize=7, framealpha=0.9)
    fig.suptitle("IceMaze from above (x, y in metres)")
    if path is not None:
        fig.savefig(path, dpi=110)
    return fig


# ------------------------------------------------------------------------------------------------- the report


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in text).strip("_") or "run"


def _rel(path: Path, out: Path) -> str:
    return path.relative_to(out).as_posix()


def _sources(runs: list[RunData]) -> str:
    words = {"eval": "evaluations", "train": "training episodes", "none": "no SR logged"}
    return "; ".join(f"{r.name}: {words[_source(r)]}" for r in runs)


def _curves_section(runs: list[RunData], out: Path) -> list[str]:
    figure = plot_learning_curves(runs, out / "learning_curves.png")
    _pyplot().close(figure)
    return [
        "## Learning curves (paper Figure 4 layout)",
        "",
        "SR and SPL by difficulty against frames of experience. Solid lines with dots are evaluations on held-out "
        "test episodes; dashed lines, for runs without evaluations, are the iteration's own training episodes. "
        f"Sources: {_sources(runs)}.",
        "",
        "![learning curves](learning_curves.png)",
        "",
    ]


def _source(run: RunData) -> str:
    curves = learning_curves(run, groups=("overall",))
    return next(iter(curves.values())).source if curves else "none"


def _table1_section(runs: list[RunData]) -> list[str]:
    rows = table1_rows(runs)
    lines = ["## Navigation performance (paper Table 1 layout)", ""]
    if rows:
        lines += ["Each run's latest evaluation.", "", table1_markdown(rows)]
    else:
        lines += ["No run has an evaluation yet (train with eval_episodes > 0, or run `navpipe eval`).", ""]
    lines += ["Runs compared (gains are overall, against the first run):", "", runs_markdown(runs)]
    return lines


def _table2_section(probe_sets: list[ProbeResults], runs: list[RunData], out: Path) -> list[str]:
    lines = ["## Visual representations: linear probes (paper Table 2 layout)", ""]
    if not probe_sets:
        return lines + [
            f"No probe results in {'this run' if len(runs) == 1 else 'these runs'}. Make them with "
            "`navpipe probe --checkpoint RUN --random-init --out RUN/probe`, or pass a probe folder with "
            "`--probes DIR`.",
            "",
        ]
    for k, results in enumerate(probe_sets):
        lines += [f"From `{results.path}`:", "", table2_markdown(results)]
        pngs = results.confusion_pngs
        if not pngs:
            lines += ["(no confusion-matrix PNGs beside these results)", ""]
        for png in pngs:
            target = out / "probes" / f"{k}_{png.name}"
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(png, target)
            lines += [f"![{png.stem}]({_rel(target, out)})", ""]
    return lines


def _figure6_section(runs: list[RunData], out: Path, per_run: int) -> list[str]:
    from pipeline.store import RolloutDataset

    if per_run == 0 or not runs:
        return []
    lines = ["## Sample episodes (paper Figure 6 layout)", ""]
    for run in runs:
        source = sample_episode_source(run)
        if source is None:
            lines += [f"{run.name}: no stored episodes to show.", ""]
            continue
        dataset, what, filters = source
        env_config = RolloutDataset.open(dataset).manifest.env_config
        episodes = load_episodes(dataset, pick_sample_episodes(dataset, per_run, **filters), **filters)
        lines += [f"### {run.name}: {what}", ""]
        for ep in episodes:
            name = f"episode_{_slug(run.name)}_{_slug(str(ep.meta['episode_id']))}.png"
            figure = plot_episode_figure6(ep, env_config, out / name)
            _pyplot().close(figure)
            outcome = "success" if ep.meta.get("success") else "failure"
            caption = f"{outcome}, SPL {ep.meta.get('spl', 0):.2f}, {len(ep)} steps, {ep.meta.get('difficulty', '?')}"
            lines += [f"{caption}:", "", f"![{outcome}]({name})", ""]
    return lines


def _icemaze_section(runs: list[RunData], out: Path) -> list[str]:
    """IceMaze runs' curves and table, and the paths on both layouts: the runs' stored episodes (the latest
    evaluation's, else the newest training ones), or the scripted policies' when no IceMaze run is given."""
    lines = ["## IceMaze: both hallway layouts", ""]
    paths: list[IceMazePath] = []
    if runs:
        figure = plot_learning_curves(runs, out / "icemaze_curves.png", metrics=("sr",), groups=ICEMAZE_GROUPS)
        _pyplot().close(figure)
        lines += [
            "Success (reaching the goal) by which hallway was icy, against frames of experience. "
            f"Sources: {_sources(runs)}.",
            "",
            "![IceMaze learning curves](icemaze_curves.png)",
            "",
            icemaze_markdown(runs),
        ]
    for run in runs:
        source = sample_episode_source(run)
        if source is not None:
            dataset, what, filters = source
            paths += stored_icemaze_paths(dataset, f"{run.name} ({what.split(' (')[0]})", **filters)
    what = "the runs' stored episodes (one per layout where the episodes had both)"
    if not paths:
        paths, what = scripted_icemaze_paths(), "the scripted reference policies (no trained IceMaze run given)"
    figure = plot_icemaze_paths(paths, out / "icemaze_paths.png")
    _pyplot().close(figure)
    rows = ["| who | icy hallway | ending | steps |", "|---|---|---|---:|"]
    rows += [f"| {p.label} | {p.icy_hallway} | {p.termination} | {p.steps} |" for p in paths]
    return lines + [f"Paths of {what}.", "", "![IceMaze paths](icemaze_paths.png)", "", "\n".join(rows) + "\n"]


def write_report(
    run_paths: list[str | Path],
    out: str | Path,
    *,
    probes: list[str | Path] = (),
    icemaze: bool = False,
    episodes_per_run: int = 2,
) -> Path:
    """Write ``out/report.md`` and its PNGs for the runs given; returns the markdown's path."""
    if not run_paths:
        raise NavpipeError("no runs given; pass one or more run folders written by navpipe train --run")
    runs = load_runs(list(run_paths))
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise NavpipeError(f"cannot create report folder {out}: {exc.strerror}; pick a writable --out") from None
    probe_sets = find_probe_results([Path(p) for p in probes], explicit=True)
    probe_sets += [p for p in find_probe_results([r.root for r in runs]) if p.path not in {q.path for q in probe_sets}]
    lines = [
        "# navpipe report",
        "",
        "Runs: " + ", ".join(f"`{r.name}` ({r.root})" for r in runs) + ".",
        "",
    ]
    imagenav = [r for r in runs if r.env != "icemaze"]
    icemaze_runs = [r for r in runs if r.env == "icemaze"]
    if imagenav:
        lines += _curves_section(imagenav, out)
        lines += _table1_section(imagenav)
    if imagenav or probe_sets:
        lines += _table2_section(probe_sets, imagenav, out)
    lines += _figure6_section(imagenav, out, episodes_per_run)
    if icemaze or icemaze_runs:
        lines += _icemaze_section(icemaze_runs, out)
    report = out / "report.md"
    report.write_text("\n".join(lines).rstrip() + "\n")
    return report
