"""The report's markdown tables of runs: Table 1's rows (its layout is :func:`pipeline.metrics.table1_markdown`),
the runs compared (Table 1's method columns, training length, gains), IceMaze's per-layout table, and Table 2
(linear probes) from ``navpipe probe`` results."""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.report.probe_results import ProbeResults
from pipeline.report.runs import ICEMAZE_GROUPS, METRICS, EvalResult, RunData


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
