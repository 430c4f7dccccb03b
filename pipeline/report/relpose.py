"""Relative-pose runs (``navpipe relpose``): their held-out ``relpose/*`` figures as a table, and the bearing error
against pairs seen beside the goal-shuffled control and the constant guess. Runs of the learned agent over the
frozen network (``navpipe relpose-agent``): a row per checkpoint, with its held-out label accuracy."""

from __future__ import annotations

from pathlib import Path

from pipeline.report.backend import pyplot
from pipeline.report.runs import RunData

# (log key, column title, format) of the table, in order
COLUMNS = (
    ("relpose/bearing_median_deg", "bearing error (deg)", "{:.1f}"),
    ("relpose/shuffled_bearing_median_deg", "goal shuffled (deg)", "{:.1f}"),
    ("relpose/constant_bearing_median_deg", "constant guess (deg)", "{:.1f}"),
    ("relpose/bearing_within20", "within 20", "{:.2f}"),
    ("relpose/bearing_within45", "within 45", "{:.2f}"),
    ("relpose/distance_median_m", "distance error (m)", "{:.2f}"),
    ("relpose/constant_distance_median_m", "constant (m)", "{:.2f}"),
    ("relpose/near_distance_median_m", "under 1.5 m (m)", "{:.2f}"),
    ("relpose/yaw_median_deg", "yaw error (deg)", "{:.1f}"),
)


def is_relpose_run(run: RunData) -> bool:
    return any("relpose/bearing_median_deg" in line for line in run.logs)


def relpose_markdown(runs: list[RunData]) -> str:
    """One row per run: its last evaluation, with pairs seen, pairs/s and minutes."""
    head = ["run", "fusion", "pairs seen", "pairs/s", "minutes", *(title for _, title, _ in COLUMNS)]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for run in runs:
        last = [line for line in run.logs if "relpose/bearing_median_deg" in line][-1]
        cells = [
            run.name,
            str(run.config.get("fusion", "?")),
            f"{last['pairs_seen']:,}",
            f"{last['pairs_per_s']:.0f}",
            f"{last['wall_s'] / 60:.0f}",
            *(fmt.format(last[key]) for key, _, fmt in COLUMNS),
        ]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def is_agent_run(run: RunData) -> bool:
    return any("agent/val_accuracy" in line for line in run.logs)


def agent_markdown(runs: list[RunData]) -> str:
    """One row per checkpoint: behaviour cloning (0), then each DAgger iteration."""
    head = ["run", "checkpoint", "steps learned from", "oracle's share", "label accuracy", "label NLL", "minutes"]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for run in runs:
        for line in (x for x in run.logs if "agent/val_accuracy" in x):
            what = "BC" if line["version"] == 0 else f"DAgger {line['version']}"
            cells = [
                run.name, what, f"{line['steps']:,}", f"{line.get('dagger/beta', 1.0):.3g}",
                f"{line['agent/val_accuracy']:.3f}", f"{line['agent/val_nll']:.3f}", f"{line['wall_s'] / 60:.0f}",
            ]  # fmt: skip
            rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def plot_relpose_curves(runs: list[RunData], path: Path):
    """Median bearing error against pairs seen: each run solid, its goal-shuffled control dashed."""
    plt = pyplot()
    figure, ax = plt.subplots(figsize=(7, 4))
    for run in runs:
        points = [line for line in run.logs if "relpose/bearing_median_deg" in line]
        xs = [p["pairs_seen"] for p in points]
        (line,) = ax.plot(xs, [p["relpose/bearing_median_deg"] for p in points], marker=".", label=run.name)
        ax.plot(xs, [p["relpose/shuffled_bearing_median_deg"] for p in points], "--", color=line.get_color(),
                label=f"{run.name}, goal shuffled")  # fmt: skip
    if runs:
        constant = [line for line in runs[0].logs if "relpose/constant_bearing_median_deg" in line][-1]
        ax.axhline(constant["relpose/constant_bearing_median_deg"], color="grey", lw=1, label="constant guess")
    ax.set_xlabel("pairs seen")
    ax.set_ylabel("median bearing error (deg), held-out")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    return figure
