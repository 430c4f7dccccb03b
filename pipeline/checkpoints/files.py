"""Policy checkpoints: written atomically by the training loops, read by actors, ``navpipe eval`` and probes.

A checkpoint is a folder ``<run>/checkpoints/ckpt_<version>/`` holding

- ``model.safetensors``: the agent's weights (safetensors: loading runs no pickled code),
- ``meta.json``: format, policy version, the agent class and the keyword arguments that rebuild it (encoder name
  included, so probes can load just the encoder), frames seen, the run config, and ``weights_sha256``, the
  sha256 of ``model.safetensors``, verified on every load as a shard's files are (a checkpoint without it loads
  only under ``NAVPIPE_ACCEPT_UNVERIFIED_WEIGHTS=1``, and an evaluation of it says its weights were unverified),
- ``trainer.pt`` (optional): optimizer and RNG states for ``--resume``, loaded with ``weights_only=True``.

Both are written from the CPU whatever device the learner trained on, so a checkpoint of a GPU run loads on a
machine without one, and a run resumes on another device than the one it started on.

It is written under a temporary name, fsynced and renamed, then ``<run>/checkpoints/latest`` is replaced
atomically, so a reader never sees a half-written checkpoint and a crash leaves the previous one current.
"""

from __future__ import annotations

import errno
import hashlib
import io
import json
import os
import pickle
import re
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load, save

from pipeline.checkpoints.folders import (  # the folder's rules, read without torch
    ACCEPT_UNVERIFIED,  # noqa: F401  (importable from here too)
    CHECKPOINT_FORMAT,
    WEIGHTS_FILE,
    _damaged,
    _damaged_by,
    check_weights,
    read_meta,
    resolve_checkpoint,
)
from pipeline.errors import NavpipeError
from pipeline.store.manifest import fsync_path


@dataclass
class Checkpoint:
    path: Path
    meta: dict[str, Any]
    state_dict: dict[str, torch.Tensor]

    @property
    def version(self) -> int:
        return int(self.meta["version"])


def _agent_classes() -> dict[str, type]:
    from pipeline.models import AGENT_CLASSES

    return AGENT_CLASSES


def _write_bytes_synced(path: Path, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def on_cpu(state: Any) -> Any:
    """``state`` with every tensor in its dicts, lists and tuples on the CPU: a trainer state written by a learner on
    a GPU then loads on a machine without one, and a resume on any device moves it from there."""
    if isinstance(state, torch.Tensor):
        return state.detach().cpu()
    if isinstance(state, dict):
        return {key: on_cpu(value) for key, value in state.items()}
    if isinstance(state, list | tuple):
        return type(state)(on_cpu(value) for value in state)
    return state


def checkpoint_dir(run_dir: str | Path, version: int) -> Path:
    """Checkpoint ``version``'s folder in a run (the name save_checkpoint gives it)."""
    return Path(run_dir) / "checkpoints" / f"ckpt_{version:06d}"


def save_checkpoint(
    run_dir: str | Path,
    version: int,
    agent: torch.nn.Module,
    *,
    config: dict[str, Any] | None = None,
    frames: int = 0,
    trainer_state: dict[str, Any] | None = None,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write checkpoint ``version`` of ``agent`` and make it the run's latest; returns its folder. A write that
    fails (a full disk) leaves the previous checkpoint current and raises one NavpipeError saying so."""
    root = Path(run_dir) / "checkpoints"
    tmp = root / f".tmp-ckpt_{version:06d}-{os.getpid()}"
    try:
        return _publish_checkpoint(root, tmp, version, agent, config, frames, trainer_state, extra)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        hint = "free space on that disk" if exc.errno == errno.ENOSPC else "make the run folder writable"
        raise NavpipeError(
            f"cannot write checkpoint {version} under {root}: {exc.strerror or exc}; {hint}, then continue with "
            f"navpipe train --resume {Path(run_dir)}"
        ) from None


def _publish_checkpoint(
    root: Path,
    tmp: Path,
    version: int,
    agent: torch.nn.Module,
    config: dict[str, Any] | None,
    frames: int,
    trainer_state: dict[str, Any] | None,
    extra: dict[str, Any] | None,
) -> Path:
    """save_checkpoint's writes. Each file is serialised in memory first, so a full disk is an OSError of the
    write itself (torch.save straight to a file reports it as a bare ``basic_ios::clear``)."""
    root.mkdir(parents=True, exist_ok=True)
    final = root / f"ckpt_{version:06d}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    weights = save({k: v.detach().cpu().contiguous() for k, v in agent.state_dict().items()})
    _write_bytes_synced(tmp / WEIGHTS_FILE, weights)
    meta = {
        "format": CHECKPOINT_FORMAT,
        "version": int(version),
        "agent": type(agent).__name__,
        "agent_kwargs": getattr(agent, "kwargs", {}),
        "frames": int(frames),
        "config": config or {},
        "weights_sha256": hashlib.sha256(weights).hexdigest(),
        **(extra or {}),
    }
    _write_bytes_synced(tmp / "meta.json", json.dumps(meta, indent=2, sort_keys=True).encode())
    if trainer_state is not None:
        buffer = io.BytesIO()
        torch.save(on_cpu(trainer_state), buffer)
        _write_bytes_synced(tmp / "trainer.pt", buffer.getvalue())
    fsync_path(tmp)
    if final.exists():  # re-publishing a version (resume after a crash between rename and `latest`)
        shutil.rmtree(final)
    os.rename(tmp, final)
    latest_tmp = root / f".latest-{os.getpid()}"
    _write_bytes_synced(latest_tmp, final.name.encode())
    os.replace(latest_tmp, root / "latest")
    fsync_path(root)
    return final


def load_checkpoint(path: str | Path) -> Checkpoint:
    """A checkpoint's meta and weights, the weights verified against the sha256 its meta.json records; one that
    records none is refused unless :data:`ACCEPT_UNVERIFIED` is set, since its weights could be anything."""
    path = resolve_checkpoint(path)
    meta = read_meta(path)
    file = path / WEIGHTS_FILE
    try:
        data = file.read_bytes()
    except OSError as exc:
        raise _damaged_by(file, exc) from None
    check_weights(path, data, meta)  # refuses what it cannot verify, unless ACCEPT_UNVERIFIED is set
    try:
        state_dict = load(data)
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise _damaged_by(file, exc) from None
    return Checkpoint(path, meta, state_dict)


def rebuild_agent(meta: dict[str, Any], source: Path | None = None) -> torch.nn.Module:
    """Rebuild the agent class recorded in ``meta`` (``source``: the meta.json named in errors)."""
    where = f"{source}: " if source is not None else ""
    classes = _agent_classes()
    if meta.get("agent") not in classes:
        raise NavpipeError(f"{where}checkpoint agent {meta.get('agent')!r} is not one of {sorted(classes)}")
    try:
        return classes[meta["agent"]](**meta.get("agent_kwargs", {}))
    except TypeError as exc:
        raise NavpipeError(f"{where}agent_kwargs do not fit a {meta['agent']} ({exc}); the file was edited") from None
    except NavpipeError as exc:
        raise NavpipeError(f"{where}{exc}") from None


def load_agent(path: str | Path) -> tuple[torch.nn.Module, Checkpoint]:
    """Rebuild the agent a checkpoint was saved from and load its weights (strictly: no key may differ)."""
    ckpt = load_checkpoint(path)
    agent = rebuild_agent(ckpt.meta, ckpt.path / "meta.json")
    try:
        agent.load_state_dict(ckpt.state_dict, strict=True)
    except RuntimeError:
        problem = state_dict_mismatch(agent.state_dict(), ckpt.state_dict)
        raise NavpipeError(
            f"{ckpt.path}: weights do not fit a {ckpt.meta['agent']} built from its meta.json ({problem}); the "
            "checkpoint's files do not belong together: use another checkpoint or restore it from a copy"
        ) from None
    agent.eval()
    return agent, ckpt


def _first(keys: set[str], limit: int = 3) -> str:
    names = sorted(keys)
    return ", ".join(names[:limit]) + (f" and {len(names) - limit} more" if len(names) > limit else "")


def state_dict_mismatch(expected: dict[str, torch.Tensor], found: dict[str, torch.Tensor]) -> str:
    """In a few words, how ``found`` differs from ``expected``: the first few missing, unexpected and
    wrongly-shaped keys (torch's own message is a line per key)."""
    missing, unexpected = set(expected) - set(found), set(found) - set(expected)
    shapes = {k for k in set(expected) & set(found) if expected[k].shape != found[k].shape}
    parts = [
        *([f"missing {_first(missing)}"] if missing else []),
        *([f"unexpected {_first(unexpected)}"] if unexpected else []),
        *([f"other shapes of {_first(shapes)}"] if shapes else []),
    ]
    return "; ".join(parts) or "tensors differ"


def load_trainer_state(path: str | Path) -> dict[str, Any] | None:
    """Optimizer and RNG states for ``--resume``; weights-only, so a file with pickled objects runs no code."""
    file = resolve_checkpoint(path) / "trainer.pt"
    if not file.is_file():
        return None
    try:
        state = torch.load(file, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        found = re.search(r"GLOBAL (\S+)", str(exc))
        if found is None:
            raise _damaged(file, "not a torch state file") from None
        raise NavpipeError(
            f"{file} holds not only tensors but a pickled object ({found.group(1)}), which a weights-only load "
            "refuses (no code was run). navpipe never writes one, so the file was replaced: delete it to resume "
            "without the optimizer state, or restore the checkpoint from a trusted copy"
        ) from None
    except (EOFError, OSError, RuntimeError, ValueError) as exc:
        raise _damaged_by(file, exc) from None
    if not isinstance(state, dict):
        raise _damaged(file, f"it must hold a dict of states, not {type(state).__name__}")
    return state


def load_encoder(path: str | Path, expect: str | None = None) -> tuple[torch.nn.Module, dict[str, Any]]:
    """The visual encoder of a checkpoint, by the name recorded in it; probes freeze and read it.

    Raises a NavpipeError naming the problem for a checkpoint without an encoder or with another architecture
    than ``expect``.
    """
    from pipeline.models import build_encoder

    ckpt = load_checkpoint(path)
    kwargs = ckpt.meta.get("agent_kwargs", {})
    if ckpt.meta.get("agent") == "RelPoseNet":  # its strip encoder, read one view at a time
        kwargs = {
            **kwargs,
            "encoder": "relpose_strip",
            "encoder_kwargs": {"dim": kwargs["dim"], "width": kwargs["width"]},
        }
    name = kwargs.get("encoder")
    prefix = "encoder."
    weights = {k[len(prefix) :]: v for k, v in ckpt.state_dict.items() if k.startswith(prefix)}
    if not name or not weights:
        raise NavpipeError(f"{ckpt.path}: this checkpoint has no visual encoder (agent {ckpt.meta.get('agent')})")
    if expect is not None and name != expect:
        raise NavpipeError(f"{ckpt.path}: encoder is {name!r}, not {expect!r}; probe it with --encoder {name}")
    extra = kwargs.get("encoder_kwargs") or {}  # None or {}: the encoder's defaults
    spec = {"name": name, "image_size": kwargs.get("image_size", 64), **extra}
    encoder = build_encoder(name, image_size=spec["image_size"], **extra)
    try:
        encoder.load_state_dict(weights, strict=True)
    except RuntimeError:
        problem = state_dict_mismatch(encoder.state_dict(), weights)
        raise NavpipeError(f"{ckpt.path}: encoder weights do not fit {name!r} ({problem})") from None
    return encoder, spec
