"""The report assembled: ``out/report.md`` with its sections (curves, Table 1, Table 2, Figure 6, IceMaze) and
the PNGs they show, for the runs and probe folders given."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from pipeline.errors import NavpipeError
from pipeline.filenames import slug
from pipeline.metrics import table1_markdown
from pipeline.report.backend import pyplot
from pipeline.report.curves import curve_source, plot_learning_curves
from pipeline.report.episodes import load_episodes, pick_sample_episodes, plot_episode_figure6
from pipeline.report.icemaze_paths import IceMazePath, plot_icemaze_paths, scripted_icemaze_paths, stored_icemaze_paths
from pipeline.report.probe_results import ProbeResults, find_probe_results
from pipeline.report.relpose import (
    agent_markdown,
    is_agent_run,
    is_relpose_run,
    plot_relpose_curves,
    relpose_markdown,
)
from pipeline.report.runs import ICEMAZE_GROUPS, RunData, load_runs, sample_episode_source
from pipeline.report.tables import icemaze_markdown, runs_markdown, table1_rows, table2_markdown
from pipeline.store import RolloutDataset


def _rel(path: Path, out: Path) -> str:
    return path.relative_to(out).as_posix()


def _from_report(path: Path, out: Path) -> str:
    """``path`` as seen from the report's folder, so the report and the runs beside it can be moved together."""
    return Path(os.path.relpath(path.resolve(), out.resolve())).as_posix()


def _sources(runs: list[RunData]) -> str:
    words = {"eval": "evaluations", "train": "training episodes", "none": "no SR logged"}
    return "; ".join(f"{r.name}: {words[curve_source(r)]}" for r in runs)


def _curves_section(runs: list[RunData], out: Path) -> list[str]:
    figure = plot_learning_curves(runs, out / "learning_curves.png")
    pyplot().close(figure)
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
        lines += [f"From `{_from_report(results.path, out)}`:", "", table2_markdown(results)]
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
            name = f"episode_{slug(run.name, 'run')}_{slug(str(ep.meta['episode_id']), 'episode')}.png"
            figure = plot_episode_figure6(ep, env_config, out / name)
            pyplot().close(figure)
            outcome = "success" if ep.meta.get("success") else "failure"
            caption = f"{outcome}, SPL {ep.meta.get('spl', 0):.2f}, {len(ep)} steps, {ep.meta.get('difficulty', '?')}"
            lines += [f"{caption}:", "", f"![{outcome}]({name})", ""]
    return lines


def _relpose_section(runs: list[RunData], out: Path) -> list[str]:
    figure = plot_relpose_curves(runs, out / "relpose_curves.png")
    pyplot().close(figure)
    return [
        "## Relative pose from two panoramas",
        "",
        "Held-out pairs (a test-scene frame and its episode's goal, EASY range), each run's last evaluation. A "
        "model that does not beat its goal-shuffled control has learned only where open floor lies.",
        "",
        relpose_markdown(runs),
        "![relative pose curves](relpose_curves.png)",
        "",
    ]


def _agent_section(runs: list[RunData]) -> list[str]:
    return [
        "## A policy over a frozen relative-pose network",
        "",
        "Each checkpoint's accuracy at the oracle's action on held-out test-scene oracle episodes "
        "(`validation_dataset`); the oracle's share is DAgger's rate in the episodes that checkpoint learned from. "
        "Navigation figures come from `navpipe eval --checkpoint`.",
        "",
        agent_markdown(runs),
    ]


def _icemaze_section(runs: list[RunData], out: Path) -> list[str]:
    """IceMaze runs' curves and table, and the paths on both layouts: the runs' stored episodes (the latest
    evaluation's, else the newest training ones), or the scripted policies' when no IceMaze run is given."""
    lines = ["## IceMaze: both hallway layouts", ""]
    paths: list[IceMazePath] = []
    if runs:
        figure = plot_learning_curves(runs, out / "icemaze_curves.png", metrics=("sr",), groups=ICEMAZE_GROUPS)
        pyplot().close(figure)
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
    pyplot().close(figure)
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
        "Runs: " + ", ".join(f"`{r.name}` ({_from_report(r.root, out)})" for r in runs) + ".",
        "",
    ]
    relpose = [r for r in runs if is_relpose_run(r)]
    agents = [r for r in runs if is_agent_run(r)]
    imagenav = [r for r in runs if r.env != "icemaze" and r not in relpose and r not in agents]
    icemaze_runs = [r for r in runs if r.env == "icemaze" and r not in relpose]
    if imagenav:
        lines += _curves_section(imagenav, out)
        lines += _table1_section(imagenav)
    if imagenav or probe_sets:
        lines += _table2_section(probe_sets, imagenav, out)
    lines += _figure6_section(imagenav, out, episodes_per_run)
    if relpose:
        lines += _relpose_section(relpose, out)
    if agents:
        lines += _agent_section(agents)
    if icemaze or icemaze_runs:
        lines += _icemaze_section(icemaze_runs, out)
    report = out / "report.md"
    report.write_text("\n".join(lines).rstrip() + "\n")
    return report
