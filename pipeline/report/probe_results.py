"""Probe results found for a report: ``navpipe probe``'s ``results.json`` files and the confusion-matrix PNGs
beside them. They are read as JSON rather than through the ``probes`` package, because ``probes`` imports
``pipeline`` and never the reverse."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.errors import NavpipeError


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
