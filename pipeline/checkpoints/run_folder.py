"""What every stage's folder promises: one owner and one writer at a time, a log and its checkpoint committed
together, and a resume that sees one consistent state.

``navpipe train``, ``navpipe relpose`` and ``navpipe relpose-agent`` each keep ``config.yaml``, ``logs.jsonl``
(one JSON line per checkpoint), ``checkpoints/ckpt_<n>/`` and TensorBoard events under ``tb/``; ``navpipe eval``
and ``navpipe probe`` own their ``--out`` folder the same way. The rules:

- **One owner, one writer.** Whatever the stage, a start holds the folder's one ``run.lock`` (``fcntl``, released
  by the kernel if the process dies) for the whole run, with its pid written in it, and first thing under it
  records the stage that owns the folder in ``owner.json`` (written atomically). Another stage's start or
  ``--resume`` is refused naming the owner (and the pid of a live holder), before it writes anything; a second
  start of the same stage is refused naming the holder's pid. A folder an older navpipe wrote has only its
  stage's ``<stage>.lock``: its owner is read from that name. Under the lock, the temporaries of killed checkpoint
  writes are removed, and a start that fails before writing anything removes the folder it made.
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
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

from pipeline.checkpoints.folders import latest_checkpoint, read_meta, remove_checkpoint_temps
from pipeline.errors import NavpipeError

LOG_FILE = "logs.jsonl"
LOCK_FILE = "run.lock"  # the one lock of a stage's folder, whatever the stage
OWNER_FILE = "owner.json"  # {"stage": ...}: which stage owns the folder
STAGE_LOCKS = ("train", "relpose", "relpose-agent")  # an older navpipe's <stage>.lock names its folder's owner
OUT_STAGES = ("eval", "probe")  # stages whose folder is their --out, not a --run
# A start that finds the lock taken waits this long before refusing: a refused start holds it only to read the
# owner, so two starts at once never refuse each other, and the holder has written its pid and owner by then.
LOCK_GRACE_S = 1.0
LOCK_POLL_S = 0.02


def folder_owner(root: Path) -> str | None:
    """The stage that owns ``root``: the one ``owner.json`` names, else the one an older navpipe's lock file
    names; None for a folder no stage has claimed."""
    root = Path(root)
    try:
        text = (root / OWNER_FILE).read_text()
    except (FileNotFoundError, NotADirectoryError):
        text = None
    if text is not None:
        try:
            stage = json.loads(text)["stage"]
        except (ValueError, TypeError, KeyError):
            stage = None
        if not isinstance(stage, str) or not stage:
            raise NavpipeError(
                f'{root / OWNER_FILE} does not name the stage that owns {root}; write {{"stage": "<stage>"}} '
                "back (the stage that made the folder) or pass another folder"
            )
        return stage
    older = [stage for stage in STAGE_LOCKS if (root / f"{stage}.lock").is_file()]
    if len(older) > 1:
        raise NavpipeError(
            f"{root} holds the locks of {' and '.join(older)}: an older navpipe let these stages write into it at "
            "once, so its checkpoints may be any of theirs; start the run again in another folder"
        )
    return older[0] if older else None


def owned(stage: str) -> str:
    """What a folder of ``stage`` holds, in words, for a refusal."""
    return {"eval": "an evaluation (navpipe eval)", "probe": "a probe report (navpipe probe)"}.get(
        stage, f"a navpipe {stage} run"
    )


def folder_flag(stage: str) -> str:
    """The flag that names ``stage``'s folder."""
    return "--out" if stage in OUT_STAGES else "--run"


def check_owner(root: Path, stage: str) -> None:
    """Refuse a folder another stage owns, naming that stage (and the pid of a live holder); reads only."""
    root = Path(root)
    owner = folder_owner(root)
    if owner is None or owner == stage:
        return
    holder = live_holder(root / LOCK_FILE) or live_holder(root / f"{owner}.lock")
    running = f" ({holder} is running it)" if holder else ""
    resume = f", or continue that run with navpipe {owner} --resume {root}" if owner in STAGE_LOCKS else ""
    raise NavpipeError(
        f"{root} holds {owned(owner)}{running}; pass navpipe {stage} another {folder_flag(stage)}{resume}"
    )


def lock_holder(lock: Path) -> str:
    """``pid N`` as the holder of ``lock`` wrote it, for the refusal message (an older holder wrote nothing)."""
    try:
        pid = Path(lock).read_text().strip()
    except OSError:
        pid = ""
    return f"pid {pid}" if pid.isdigit() else "pid unknown"


def live_holder(lock: Path) -> str | None:
    """``pid N`` of a process holding ``lock`` now, None when none does: probed without creating the file."""
    try:
        with open(lock) as f:
            try:
                fcntl.flock(f.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
            except BlockingIOError:
                return lock_holder(lock)
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)
    except (FileNotFoundError, NotADirectoryError, IsADirectoryError):
        pass
    return None


def _flock_within(f: IO[str], deadline: float) -> bool:
    """Take ``f``'s lock, waiting until ``deadline`` (time.monotonic) for a holder to let go."""
    while True:
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(LOCK_POLL_S)


def _held_error(root: Path, stage: str, lock: Path) -> NavpipeError:
    """The refusal of a start that found the folder's lock held: the holder's stage and pid."""
    owner = folder_owner(root) or stage
    if owner == stage:
        return NavpipeError(
            f"another navpipe {stage} ({lock_holder(lock)}) is running on {root}; wait for it to finish or stop it "
            f"(one {stage} per run folder)"
        )
    return NavpipeError(
        f"another navpipe {owner} ({lock_holder(lock)}) is running on {root}, which holds {owned(owner)}; pass "
        f"navpipe {stage} another {folder_flag(stage)}"
    )


@contextlib.contextmanager
def _locked(root: Path, stage: str) -> Iterator[tuple[IO[str], list[Path], bool]]:
    """``root/run.lock`` held, with the folders this start made for it (the deepest first) and whether it made the
    lock file. A lock file a failed start removed while this one waited is no lock: it is made again and taken."""
    deadline = time.monotonic() + LOCK_GRACE_S
    while True:
        made, lock_made = _missing(root), not (root / LOCK_FILE).exists()
        root.mkdir(parents=True, exist_ok=True)
        f = open(root / LOCK_FILE, "a")  # noqa: SIM115 (held past the loop: closed by the `with` below)
        if not _flock_within(f, deadline):
            f.close()
            raise _held_error(root, stage, root / LOCK_FILE)
        try:
            same = os.stat(root / LOCK_FILE).st_ino == os.fstat(f.fileno()).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        f.close()
    with f:
        yield f, made, lock_made


@contextlib.contextmanager
def _older_lock(root: Path, stage: str) -> Iterator[None]:
    """Also hold the stage's own ``<stage>.lock`` where an older navpipe left one, so that a process of that
    version still running on the folder is waited for too; never made where there is none."""
    path = root / f"{stage}.lock"
    if stage not in STAGE_LOCKS or not path.is_file():
        yield
        return
    with open(path, "a") as f:
        if not _flock_within(f, time.monotonic() + LOCK_GRACE_S):
            raise _held_error(root, stage, path)
        yield


def _claim(root: Path, stage: str) -> bool:
    """Record ``stage`` as the folder's owner, atomically, unless one is recorded; whether it was written now."""
    if (root / OWNER_FILE).exists():
        return False
    tmp = root / f".{OWNER_FILE}.{os.getpid()}.tmp"
    try:
        with open(tmp, "w") as f:
            f.write(json.dumps({"stage": stage}) + "\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, root / OWNER_FILE)
    finally:
        tmp.unlink(missing_ok=True)
    return True


def _missing(root: Path) -> list[Path]:
    """``root`` and those of its parents that do not exist, the deepest first (what a start would make)."""
    out = []
    for folder in (root, *root.parents):
        if folder.exists():
            break
        out.append(folder)
    return out


def _unmake(root: Path, before: set[str], made: list[Path], lock_made: bool) -> None:
    """Take back what a failed start made, if it wrote nothing else into the folder (its entries are the ones
    ``before`` names, with the owner record): the record, the lock file it made, the folders it made."""
    if set(os.listdir(root)) - before - {OWNER_FILE}:
        return
    (root / OWNER_FILE).unlink(missing_ok=True)
    if lock_made:
        (root / LOCK_FILE).unlink(missing_ok=True)
    for folder in made:
        try:
            folder.rmdir()
        except OSError:
            return


@contextlib.contextmanager
def run_lock(root: Path, stage: str = "train") -> Iterator[None]:
    """Own ``root`` for ``stage`` while the block runs: its one lock held, the pid written in it and the owner
    recorded, for a refused start to name. Another stage's folder is refused before anything is made in it; a
    start that fails before writing anything leaves no folder, lock file or owner behind."""
    root = Path(root)
    check_owner(root, stage)
    with _locked(root, stage) as (lock, made, lock_made), _older_lock(root, stage):
        check_owner(root, stage)  # again, now that no one else can claim it
        before = set(os.listdir(root))
        claimed = _claim(root, stage)
        lock.truncate(0)
        lock.write(f"{os.getpid()}\n")
        lock.flush()
        try:
            yield
        except BaseException:
            if claimed:
                _unmake(root, before, made, lock_made)
            raise


@contextlib.contextmanager
def held_run(root: Path, stage: str) -> Iterator[None]:
    """The folder owned by the stage, and under its lock the leftovers of killed checkpoint writes removed."""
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
    """Refuse to start a new run in a folder another stage owns, or one that holds a run, naming ``--resume``."""
    root = Path(root)
    check_owner(root, stage)
    if (root / LOG_FILE).exists() or latest_checkpoint(root) is not None:
        raise NavpipeError(
            f"{root} already holds a run (navpipe {folder_owner(root) or stage}); continue it with navpipe "
            f"{folder_owner(root) or stage} --resume {root} or pass another --run"
        )


def check_resumable(root: Path, stage: str) -> None:
    """Refuse ``--resume`` of a folder that holds no run of this stage."""
    root = Path(root)
    check_owner(root, stage)
    if not (root / "config.yaml").is_file():
        raise NavpipeError(f"{root} is not a {stage} run (no config.yaml); start one with navpipe {stage} --run")
