"""Learning curves (paper Figure 4): SR and SPL of each run by difficulty against frames, from its ``logs.jsonl``.

A run's curve comes from its evaluation points where it has any, else from each iteration's own training
episodes; one source per run, so a line never mixes held-out and training episodes (they are not comparable).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.metrics import DIFFICULTY_ORDER
from pipeline.report.backend import pyplot
from pipeline.report.runs import METRICS, RunData


@dataclass
class Curve:
    """SR or SPL of one run at one difficulty against frames; ``source`` says which episodes it averages."""

    frames: np.ndarray
    values: np.ndarray
    source: str  # "eval" or "train"


def learning_curves(
    run: RunData, metrics: tuple[str, ...] = METRICS, groups: tuple[str, ...] = DIFFICULTY_ORDER
) -> dict[str, Curve]:
    """``{"spl/easy": Curve, ...}``: evaluation points where the run has any, else its training episodes'."""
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


def curve_source(run: RunData) -> str:
    """Which episodes the run's curves average: "eval", "train", or "none" when it logged no SR."""
    curves = learning_curves(run, groups=("overall",))
    return next(iter(curves.values())).source if curves else "none"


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

    plt = pyplot()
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
