"""What every training stage's run folder promises: one writer at a time, a log and its checkpoint committed
together, and a resume that sees one consistent state.

``navpipe train``, ``navpipe relpose`` and ``navpipe relpose-agent`` each keep ``config.yaml``, ``logs.jsonl``
(one JSON line per checkpoint), ``checkpoints/ckpt_<n>/`` and TensorBoard events under ``tb/``. The rules:

- **One writer.** A stage holds ``<stage>.lock`` in the folder (``fcntl``, released by the kernel if the process
  dies) for the whole run, with its pid written in it, so a second start is refused naming the holder. Under the
  lock, the temporaries of killed checkpoint writes are removed.
- **Checkpoint first, then its log line.** A checkpoint carries the line it will be logged with (``meta["log"]``).
  A kill between the two leaves a checkpoint whose line is missing, and the resume writes it from there; a line
  never exists without its checkpoint.
- **A line a kill cut short** (no final newline) is dropped on resume, so the next line starts clean.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pipeline.checkpoints.folders import latest_checkpoint, read_meta, remove_checkpoint_temps
from pipeline.errors import NavpipeError

LOG_FILE = "logs.jsonl"


@contextlib.contextmanager
def run_lock(root: Path, stage: str = "train") -> Iterator[None]:
    """Hold ``root/<stage>.lock``: one process of the stage per run folder; it writes its pid in the file, so a
    refused start can name the process to wait for or stop."""
    root = Path(root)
    with open(root / f"{stage}.lock", "a") as f:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise NavpipeError(
                f"another navpipe {stage} ({lock_holder(root / f'{stage}.lock')}) is running on {root}; wait for "
                f"it to finish or stop it (one {stage} per run folder)"
            ) from None
        f.truncate(0)
        f.write(f"{os.getpid()}\n")
        f.flush()
        yield


def lock_holder(lock: Path) -> str:
    """``pid N`` as the holder of ``lock`` wrote it, for the refusal message (an older holder wrote nothing)."""
    pid = lock.read_text().strip()
    return f"pid {pid}" if pid.isdigit() else "pid unknown"


@contextlib.contextmanager
def held_run(root: Path, stage: str) -> Iterator[None]:
    """The stage's lock, and under it the leftovers of killed checkpoint writes removed."""
    with run_lock(root, stage):
        remove_checkpoint_temps(root)
        yield


def append_log(
    root: Path, record: dict[str, Any], writer: Any = None, step_key: str = "version", counters: tuple[str, ...] = ()
) -> None:
    """Append ``record`` to ``logs.jsonl`` (fsynced), and its numbers to TensorBoard keyed by ``step_key`` (the
    stage's own clock: frames for train, gradient steps for relpose), leaving out ``counters`` (indices that are
    no curve)."""
    with open(Path(root) / LOG_FILE, "a") as f:
        f.write(json.dumps(record) + "\n")
        f.flush()
        os.fsync(f.fileno())
    if writer is not None:
        for key, value in record.items():
            if isinstance(value, int | float) and not isinstance(value, bool) and key not in (step_key, *counters):
                writer.add_scalar(key, value, record[step_key])
        writer.flush()


def logged(root: Path, key: str = "version") -> set[int]:
    """The ``key`` values ``logs.jsonl`` records; a line a kill cut short is dropped first."""
    path = Path(root) / LOG_FILE
    if not path.is_file():
        return set()
    text = path.read_text()
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
        path.write_text(text)
    return {int(json.loads(line)[key]) for line in text.splitlines() if line.strip()}


def unlogged_record(root: Path, key: str = "version") -> dict[str, Any] | None:
    """The latest checkpoint's line if a kill came between writing the checkpoint and logging it, else None."""
    checkpoint = latest_checkpoint(root)
    if checkpoint is None:
        return None
    record = read_meta(checkpoint).get("log")
    if isinstance(record, dict) and int(record[key]) not in logged(root, key):
        return record
    return None


def tensorboard(root: Path, folder: str = "tb") -> Any:
    """A TensorBoard writer under ``root/<folder>`` (None where tensorboard is missing: the logs are the record)."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        return None
    return SummaryWriter(str(Path(root) / folder))


def exact_state(opt: Any, rng: Any) -> dict[str, Any]:
    """What an exact resume restores beside the weights: the optimizer's state and both generators' (a stage
    adds its own counters to the dict it saves as trainer state)."""
    import torch

    return {"optimizer": opt.state_dict(), "numpy_rng": rng.bit_generator.state, "torch_rng": torch.get_rng_state()}


def restore_state(checkpoint: Path, module: Any, opt: Any, rng: Any) -> dict[str, Any]:
    """Load ``checkpoint``'s weights into ``module`` and its trainer state into ``opt`` and the generators;
    returns that saved state, whose stage-own fields the caller reads."""
    import torch

    from pipeline.checkpoints.files import load_agent, load_trainer_state

    module.load_state_dict(load_agent(checkpoint)[0].state_dict())
    saved = load_trainer_state(checkpoint)
    if saved is None:
        raise NavpipeError(f"{checkpoint} holds no trainer state (trainer.pt), so the run cannot resume exactly")
    opt.load_state_dict(saved["optimizer"])
    rng.bit_generator.state = saved["numpy_rng"]
    torch.set_rng_state(saved["torch_rng"])
    return saved


def check_new_run(root: Path, stage: str) -> None:
    """Refuse to start a new run in a folder that holds one, naming ``--resume``."""
    root = Path(root)
    if (root / LOG_FILE).exists() or latest_checkpoint(root) is not None:
        raise NavpipeError(f"{root} already holds a {stage} run; continue it with --resume or pass another --run")


def check_resumable(root: Path, stage: str) -> None:
    """Refuse ``--resume`` of a folder that holds no run of this stage."""
    root = Path(root)
    if not (root / "config.yaml").is_file():
        raise NavpipeError(f"{root} is not a {stage} run (no config.yaml); start one with navpipe {stage} --run")
