"""Gathers a bench/gpu/run.sh results folder into one markdown summary (printed; run.sh writes summary.md).

Run: .venv/bin/python bench/gpu/summarize.py OUT
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

STEPS = ("warp", "gl", "learner", "train")


def table_lines(log: Path) -> list[str]:
    """The markdown table rows and rate lines a step printed."""
    if not log.exists():
        return []
    return [line for line in log.read_text().splitlines() if line.startswith("|") or "frames/s" in line]


def train_lines(logs: Path) -> list[str]:
    """End-to-end frames/s of each training iteration: its frames over its collect + learn seconds."""
    out = []
    for line in logs.read_text().splitlines() if logs.exists() else []:
        r = json.loads(line)
        if "frames" not in r:
            continue
        seconds = r.get("collect_s", 0.0) + r.get("learn_s", 0.0)
        out.append(
            f"- iteration {r['iteration']}: {r['frames']} frames; collect {r.get('collect_fps', 0):.1f} frames/s, "
            f"learn {r.get('learn_fps', 0):.1f} frames/s, end to end {r['frames'] / max(seconds, 1e-9):.1f} frames/s"
        )
    return out


def summary(out: Path) -> str:
    parts = ["# GPU benchmark", "", "```", (out / "machine.txt").read_text().strip(), "```"]
    for name in STEPS:
        lines = table_lines(out / f"{name}.log")
        parts += ["", f"## {name}", "", *(lines or [f"(no table; see {name}.log)"])]
    parts += ["", "## training iterations", "", *(train_lines(out / "train-run" / "logs.jsonl") or ["(none)"])]
    failures = (out / "failures.txt").read_text().strip() if (out / "failures.txt").exists() else ""
    parts += ["", "## failures", "", failures or "none"]
    return "\n".join(parts) + "\n"


if __name__ == "__main__":
    print(summary(Path(sys.argv[1])), end="")
