"""Print the standard-protocol table of every evaluation under a folder (``runs/protocol/<row>/results.json``),
rows in the order given, with each row's wall time and how its episodes ended.

Usage: python experiments/standard_table.py runs/protocol [ROW ...]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from pipeline.metrics import OUTCOMES, table1_markdown


def main(folder: str, names: list[str]) -> None:
    results = {p.parent.name: json.loads(p.read_text()) for p in sorted(Path(folder).glob("*/results.json"))}
    order = names or list(results)
    played = {results[n]["played"] for n in order}
    if len(played) != 1 or len({results[n]["episodes"] for n in order}) != 1:
        print(f"warning: rows played different episodes: {played}")
    print(f"{played.pop()}, {results[order[0]]['episodes']} episodes; SR / SPL with 95% intervals\n")
    print(table1_markdown({n: results[n]["summary"] for n in order}))
    print("| row | wall (s) | " + " | ".join(OUTCOMES) + " | blocked steps |")
    print("|---|---:|" + "---:|" * (len(OUTCOMES) + 1))
    for n in order:
        rows = results[n]["per_episode"]
        blocked = sum(r["blocked_share"] * r["steps"] for r in rows) / max(1, sum(r["steps"] for r in rows))
        counts = " | ".join(str(results[n]["outcomes"][o]) for o in OUTCOMES)
        print(f"| {n} | {results[n]['wall_s']:.0f} | {counts} | {blocked:.2f} |")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
