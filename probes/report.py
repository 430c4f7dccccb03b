"""Probe reports: the paper's Table 2 layout as markdown, everything as JSON, a confusion-matrix PNG per row.

Table 2 of the paper has one row per encoder with top-5 and top-1 accuracy and, in parentheses, the top-1 gain
over the baseline agent (its Row 4). We keep that layout; the baseline is any row the caller names (by default
the first trained checkpoint, else the random-init row). With 8 room types top-5 is generous (chance 5/8), so
the table also prints chance top-1 and the majority-class rate of the validation set.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import NavpipeError
from pipeline.filenames import slug
from pipeline.jsonsafe import to_jsonable
from pipeline.report.backend import pyplot
from probes.linear import ProbeResult


@dataclass
class ProbeRow:
    """One encoder probed: a display name, what it is, where it came from, its architecture and its result."""

    name: str
    kind: str  # "random-init", "checkpoint" or "supervised"
    source: str  # checkpoint folder, or "" for rows built here
    encoder: dict[str, Any]
    result: ProbeResult
    trials: list[dict[str, float]] = dataclasses.field(default_factory=list)  # top-1/top-5 of each trial


def pick_baseline(rows: list[ProbeRow], baseline: str | None) -> ProbeRow | None:
    """The row named (or of the kind named: ``random-init``, ``supervised``), or else the first checkpoint row
    (the paper's baseline, Row 4, is its first agent), or else random-init."""
    if baseline is not None:
        for row in rows:
            if baseline in (row.name, row.kind):
                return row
        raise NavpipeError(f"baseline {baseline!r} is not one of the rows {[r.name for r in rows]}; pick one")
    for kind in ("checkpoint", "random-init"):
        for row in rows:
            if row.kind == kind:
                return row
    return rows[0] if rows else None


def _pct(x: float) -> str:
    return f"{100 * x:.1f}"


def table_markdown(rows: list[ProbeRow], baseline: ProbeRow | None, data_meta: dict[str, Any]) -> str:
    """Table 2 layout: Method | Top-5 | Top-1 | (gain in top-1 over the baseline, in points)."""
    val = data_meta["splits"]["val"]
    balance = np.array(list(val["class_balance"].values()), dtype=np.float64)
    majority = balance.max() / max(balance.sum(), 1)
    lines = [
        "| Method | Encoder | Top-5 acc (%) | Top-1 acc (%) | Top-1 gain vs baseline |",
        "|---|---|---|---|---|",
    ]
    for row in rows:
        gain = ""
        if baseline is not None and row is not baseline:
            gain = f"({100 * (row.result.top1 - baseline.result.top1):+.1f})"
        elif row is baseline:
            gain = "baseline"
        lines.append(
            f"| {row.name} | {row.encoder['name']} | {_pct(row.result.top5)} | {_pct(row.result.top1)} | {gain} |"
        )
    classes = len(data_meta["classes"])
    lines.append("")
    lines.append(
        f"Validation: {val['images']} views from {len(val['scene_ids'])} held-out scenes; chance top-1 "
        f"{_pct(1 / classes)}%, majority class {_pct(majority)}%, chance top-5 {_pct(min(5, classes) / classes)}%."
    )
    return "\n".join(lines) + "\n"


def per_class_markdown(rows: list[ProbeRow], classes: tuple[str, ...]) -> str:
    lines = ["| Method | " + " | ".join(classes) + " |", "|---|" + "---|" * len(classes)]
    for row in rows:
        cells = [("-" if row.result.per_class[c] is None else _pct(row.result.per_class[c])) for c in classes]
        lines.append(f"| {row.name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_confusion(row: ProbeRow, classes: tuple[str, ...], path: Path) -> Path:
    """Row-normalised confusion matrix (true class down, predicted across) with counts in the cells."""
    plt = pyplot()
    counts = np.asarray(row.result.confusion, dtype=np.float64)
    totals = counts.sum(1, keepdims=True)
    rates = np.divide(counts, totals, out=np.zeros_like(counts), where=totals > 0)
    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    image = ax.imshow(rates, cmap="Blues", vmin=0, vmax=1)
    ax.set_xticks(range(len(classes)), classes, rotation=45, ha="right")
    ax.set_yticks(range(len(classes)), classes)
    ax.set_xlabel("predicted")
    ax.set_ylabel("true room type")
    for i in range(len(classes)):
        for j in range(len(classes)):
            if counts[i, j]:
                ax.text(j, i, int(counts[i, j]), ha="center", va="center", fontsize=7,
                        color="white" if rates[i, j] > 0.5 else "black")  # fmt: skip
    ax.set_title(f"{row.name}: top-1 {_pct(row.result.top1)}%, top-5 {_pct(row.result.top5)}%")
    fig.colorbar(image, ax=ax, fraction=0.046, label="fraction of the true class")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def write_probe_report(
    out: Path, rows: list[ProbeRow], baseline: ProbeRow | None, data_meta: dict[str, Any], extra: dict[str, Any]
) -> dict[str, Path]:
    """results.json, table.md (Table 2 and per-class accuracy) and confusion_<row>.png under ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    classes = tuple(data_meta["classes"])
    paths = {"json": out / "results.json", "markdown": out / "table.md"}
    record = {
        **extra,
        "baseline": baseline.name if baseline else None,
        "classes": list(classes),
        "data": {k: data_meta[k] for k in ("splits", "config")},
        "rows": [dataclasses.asdict(row) for row in rows],
    }
    paths["json"].write_text(json.dumps(to_jsonable(record, nonfinite_as_none=True), indent=1) + "\n")
    text = "## Linear probe: room types (paper Table 2 layout)\n\n" + table_markdown(rows, baseline, data_meta)
    text += "\n### Per-class top-1 accuracy (%)\n\n" + per_class_markdown(rows, classes)
    paths["markdown"].write_text(text)
    for row in rows:
        paths[f"confusion:{row.name}"] = plot_confusion(row, classes, out / f"confusion_{slug(row.name, 'row')}.png")
    return paths
