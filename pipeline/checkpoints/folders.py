"""Checkpoint folders without their weights: where a run's latest checkpoint is, what a path names, a checkpoint's
``meta.json`` read and checked. No torch here, so a command reads what a checkpoint is (its env, its config) and
refuses bad input before it loads a network; :mod:`.files` reads and writes the weights.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Any

from pipeline.errors import NavpipeError

CHECKPOINT_FORMAT = "navpipe-checkpoint-v1"
WEIGHTS_FILE = "model.safetensors"
# Set to 1 to load a checkpoint whose meta.json records no weights checksum (one written by hand, say); every
# evaluation of it then says its weights were unverified.
ACCEPT_UNVERIFIED = "NAVPIPE_ACCEPT_UNVERIFIED_WEIGHTS"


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


def nearest_sibling(path: Path) -> str:
    """`` (did you mean P?)`` for the existing path beside a missing one whose name is nearest, else empty."""
    import difflib

    parent = path.parent
    names = sorted(p.name for p in parent.iterdir()) if parent.is_dir() else []
    close = difflib.get_close_matches(path.name, names, n=1, cutoff=0.6)
    return f" (did you mean {parent / close[0]}?)" if close else ""


def resolve_checkpoint(path: str | Path) -> Path:
    """Accept a checkpoint folder, a run folder (its latest checkpoint) or a ``model.safetensors`` file; a relative
    path that does not exist may name a shipped model (``imagenav``, ``models/imagenav``), so any cwd works."""
    from pipeline.shipped import local_or_shipped, shipped_hint

    path = local_or_shipped(path, "models")
    if not path.exists():
        raise NavpipeError(
            f"{path} does not exist{nearest_sibling(path)}; pass a checkpoint folder "
            f"(runs/<name>/checkpoints/ckpt_<version>, models/<name>) or a run folder ({shipped_hint('models')})"
        )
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


def check_weights(path: Path, data: bytes, meta: dict[str, Any]) -> bool:
    """Whether ``data``, the bytes of checkpoint ``path``'s weights, match the sha256 its ``meta`` records: True
    when they do; False when it records none and :data:`ACCEPT_UNVERIFIED` is set, so that the caller says so.
    Bytes that differ, or no checksum without that setting, are refused: such weights could be anything."""
    expected = meta.get("weights_sha256")
    if expected is None:
        if os.environ.get(ACCEPT_UNVERIFIED) != "1":
            raise NavpipeError(
                f"{path / 'meta.json'} records no weights_sha256, so {WEIGHTS_FILE} cannot be verified (navpipe "
                f"writes one in every checkpoint); to load it anyway, knowing its weights may be altered, set "
                f"{ACCEPT_UNVERIFIED}=1"
            )
        return False
    if hashlib.sha256(data).hexdigest() != expected:
        problem = "its sha256 differs from the weights_sha256 in meta.json: the bytes were altered"
        raise _damaged(path / WEIGHTS_FILE, problem)
    return True


def weights_record(path: str | Path) -> dict[str, Any]:
    """What an evaluation records of a checkpoint's weights: their sha256 and whether it matched the one in
    meta.json (``verified``), read without torch; refused as :func:`check_weights` refuses."""
    path = resolve_checkpoint(path)
    meta = read_meta(path)
    try:
        data = (path / WEIGHTS_FILE).read_bytes()
    except OSError as exc:
        raise _damaged_by(path / WEIGHTS_FILE, exc) from None
    verified = check_weights(path, data, meta)
    return {"sha256": hashlib.sha256(data).hexdigest(), "verified": verified}
