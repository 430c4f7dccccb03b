"""Checkpoint folders without their weights: where a run's latest checkpoint is, what a path names, a checkpoint's
``meta.json`` read and checked. No torch here, so a command reads what a checkpoint is (its env, its config) and
refuses bad input before it loads a network; :mod:`.files` reads and writes the weights.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from pipeline.errors import NavpipeError

CHECKPOINT_FORMAT = "navpipe-checkpoint-v1"
WEIGHTS_FILE = "model.safetensors"


TMP_CHECKPOINT_PREFIXES = (".tmp-ckpt_", ".latest-")  # what save_checkpoint writes before its renames


def remove_checkpoint_temps(run_dir: str | Path) -> list[Path]:
    """Delete what killed checkpoint writes left (call only while holding the run's lock: none is live then)."""
    root = Path(run_dir) / "checkpoints"
    if not root.is_dir():
        return []
    found = sorted(p for p in root.iterdir() if p.name.startswith(TMP_CHECKPOINT_PREFIXES))
    for path in found:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
    return found


def latest_checkpoint(run_dir: str | Path) -> Path | None:
    """The run's current checkpoint folder, or None before the first one."""
    pointer = Path(run_dir) / "checkpoints" / "latest"
    if not pointer.is_file():
        return None
    return pointer.parent / pointer.read_text().strip()


def resolve_checkpoint(path: str | Path) -> Path:
    """Accept a checkpoint folder, a run folder (its latest checkpoint) or a ``model.safetensors`` file."""
    path = Path(path)
    if path.is_file() and path.name == "model.safetensors":
        path = path.parent
    if (path / "checkpoints" / "latest").is_file():
        path = latest_checkpoint(path)
    if not (path / "meta.json").is_file() or not (path / "model.safetensors").is_file():
        raise NavpipeError(
            f"{path} is not a navpipe checkpoint (expected meta.json and model.safetensors); pass a folder "
            "written by `navpipe train` (runs/<name>/checkpoints/ckpt_<version>) or the run folder itself"
        )
    return path


def _damaged(file: Path, problem: str) -> NavpipeError:
    return NavpipeError(
        f"{file} is damaged ({problem}); use another checkpoint of the run (an earlier ckpt_<version>, or point "
        "checkpoints/latest at one) or restore it from a copy"
    )


def _damaged_by(file: Path, exc: BaseException) -> NavpipeError:
    """``_damaged`` with the first line of a library's exception (or its type when it says nothing)."""
    return _damaged(file, str(exc).splitlines()[0] if str(exc) else type(exc).__name__)


def read_meta(path: str | Path) -> dict[str, Any]:
    """A checkpoint's ``meta.json``, checked enough that every later field access is safe."""
    file = Path(path) / "meta.json"
    try:
        meta = json.loads(file.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise _damaged(file, f"cannot be read: {exc}") from None
    except json.JSONDecodeError as exc:
        raise _damaged(file, f"not valid JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise _damaged(file, f"it must hold a JSON object, not {type(meta).__name__}")
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise NavpipeError(f"{file}: checkpoint format {meta.get('format')!r} is not {CHECKPOINT_FORMAT!r}")
    if isinstance(meta.get("version"), bool) or not isinstance(meta.get("version"), int):
        raise _damaged(file, f"version must be a whole number, got {meta.get('version')!r}")
    if not isinstance(meta.get("agent_kwargs", {}), dict) or not isinstance(meta.get("config", {}), dict):
        raise _damaged(file, "agent_kwargs and config must be JSON objects")
    return meta
