"""What the README tells a user to write (exports, datasets, runs, outputs) is never offered to git."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
WRITTEN = ["exports/imagenav/meta/info.json", "exports/viz/a.rrd", "datasets/demo/manifest.json", "runs/a/logs.jsonl"]
WRITTEN += ["outputs/report/report.md", "build/lib/pipeline/__init__.py"]  # pip wheel . leaves build/
TRACKED = ["datasets/README.md", "datasets/cards/imagenav.md", "README.md"]


def _ignored(path: str) -> bool:
    """Whether the repository's ignore rules match ``path`` (tracked or not: ``--no-index``)."""
    cmd = ["git", "-C", str(ROOT), "check-ignore", "--quiet", "--no-index", path]
    return subprocess.run(cmd, capture_output=True, timeout=30).returncode == 0


@pytest.mark.skipif(shutil.which("git") is None or not (ROOT / ".git").exists(), reason="needs git and the repo")
def test_the_readmes_outputs_are_ignored_and_its_sources_are_not():
    assert [p for p in WRITTEN if not _ignored(p)] == []
    assert [p for p in TRACKED if _ignored(p)] == []
