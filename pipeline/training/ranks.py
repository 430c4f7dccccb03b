"""The ranks of a learner that torchrun launched: who they are, their process groups, rank 0's share of the work.

torchrun starts one process per rank and sets ``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``, ``MASTER_ADDR`` and
``MASTER_PORT``; :func:`torchrun_ranks` joins them (``env://``). Tensors go over the default group: gloo for CPU
tensors and, where CUDA exists, nccl for CUDA ones (PyTorch's ``"cpu:gloo,cuda:nccl"``). Coordination (rank 0
collects, evaluates and writes checkpoints and logs while the others wait, and objects such as episode stubs)
goes over a second gloo group. Both have a long timeout: a collection can outlast a collective's default 30
minutes, and if a rank dies torchrun itself ends the others.

Each rank dies with its launcher, torchrun's agent (its parent), since torchrun starts every rank in a session
of its own and a SIGKILLed agent cannot stop them; and each attempt of a torchrun restart joins under keys of
its own in the agent's store, which outlives the attempts (:func:`_join`).
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from datetime import timedelta
from typing import Any, TypeVar

import torch
import torch.distributed as dist

from pipeline.actors.actor import die_with_parent
from pipeline.errors import NavpipeError

T = TypeVar("T")
WAIT = timedelta(hours=24)  # the longest one rank waits for another (a collection or an evaluation on rank 0)
LAUNCHER_CHECK_S = 1.0  # how often a rank checks that its launcher still lives


def torchrun_world_size() -> int:
    """How many ranks torchrun started (1 when this process was not started by torchrun)."""
    return int(os.environ.get("WORLD_SIZE", "1"))


@dataclass
class Ranks:
    """This process's rank among ``world``, and the gloo group its waits and objects go over."""

    rank: int
    world: int
    control: Any  # torch.distributed ProcessGroup (gloo)
    _inside_main: int = 0  # > 0 while rank 0 runs an on_main function (nested calls run directly)

    @property
    def main(self) -> bool:
        return self.rank == 0

    def on_main(self, fn: Callable[[], T]) -> T:
        """Run ``fn`` on rank 0 only and hand its result to every rank; the others wait for it.

        If it raises on rank 0, every other rank raises a NavpipeError with its message instead of waiting for
        ever. Called again from inside ``fn`` (rank 0 only), it just runs the inner function.
        """
        if self._inside_main:
            return fn()
        if self.main:
            self._inside_main += 1
            try:
                box = [("ok", fn())]
            except BaseException as exc:
                dist.broadcast_object_list([("error", f"{type(exc).__name__}: {exc}")], src=0, group=self.control)
                raise
            finally:
                self._inside_main -= 1
        else:
            box = [None]
        dist.broadcast_object_list(box, src=0, group=self.control)
        status, value = box[0]
        if status == "error":
            raise NavpipeError(f"rank 0 failed, so rank {self.rank} stops too: {value}")
        return value

    def all_sum(self, values: torch.Tensor) -> torch.Tensor:
        """The element-wise sum of ``values`` over all ranks (a new tensor; ``values`` is left as it was)."""
        total = values.detach().clone()
        dist.all_reduce(total, op=dist.ReduceOp.SUM)
        return total

    def gather(self, obj: Any) -> list[Any]:
        """Every rank's ``obj``, in rank order (pickled over the gloo group)."""
        out: list[Any] = [None] * self.world
        dist.all_gather_object(out, obj, group=self.control)
        return out

    def broadcast_tensors(self, tensors: list[torch.Tensor]) -> None:
        """Overwrite ``tensors`` in place with rank 0's (weights and buffers start equal on every rank)."""
        for tensor in tensors:
            dist.broadcast(tensor.data, src=0)


@contextlib.contextmanager
def torchrun_ranks() -> Iterator[Ranks]:
    """Join the ranks torchrun started for the block; the process groups are destroyed at its end."""
    for name in ("RANK", "MASTER_ADDR", "MASTER_PORT"):
        if name not in os.environ:
            raise NavpipeError(
                f"WORLD_SIZE is set but {name} is not: launch with `torchrun --nproc-per-node N -m pipeline.cli "
                "train ...`, or unset WORLD_SIZE for one process"
            )
    if torch.cuda.is_available():
        torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", "0")))
        backend = "cpu:gloo,cuda:nccl"
    else:
        backend = "gloo"
    die_with_launcher()
    _join(backend)
    try:
        control = dist.new_group(backend="gloo", timeout=WAIT)
        yield Ranks(rank=dist.get_rank(), world=dist.get_world_size(), control=control)
    finally:
        dist.destroy_process_group()


def die_with_launcher() -> None:
    """End this rank when torchrun's agent, its parent, dies: torchrun starts each rank in a session of its own,
    so a SIGKILLed launcher cannot stop its ranks, and an orphaned rank 0 would hold the run lock to the end.

    ``PR_SET_PDEATHSIG`` kills the rank at once on Linux; a thread checks the parent as well, which covers the
    moment before prctl took effect and systems without it. Outside torchrun (no ``TORCHELASTIC_RUN_ID``) the
    parent is whatever started the rank, which may well exit first, so nothing is done.
    """
    if "TORCHELASTIC_RUN_ID" not in os.environ:
        return
    launcher = os.getppid()
    die_with_parent()
    threading.Thread(target=_watch_launcher, args=(launcher,), name="navpipe-launcher-check", daemon=True).start()


def _watch_launcher(launcher: int) -> None:
    """Exit the whole process once ``launcher`` is no longer its parent (the rank was orphaned)."""
    while os.getppid() == launcher:
        time.sleep(LAUNCHER_CHECK_S)
    rank = os.environ.get("RANK", "?")
    print(f"navpipe train rank {rank}: its torchrun launcher (pid {launcher}) died; stopping", file=sys.stderr)
    sys.stderr.flush()
    os._exit(1)


def _join(backend: str) -> None:
    """Join the default group through a store prefix of this torchrun attempt (``TORCHELASTIC_RESTART_COUNT``).

    torchrun's agent keeps one store for all its restarts (PyTorch 2.11), and the process groups of a restart
    would otherwise read the dead attempt's gloo addresses from it (``Gloo connectFullMesh failed ... Connection
    refused``). Every group made later (the control group too) takes its keys under this prefix.
    """
    store, rank, world = next(dist.rendezvous("env://", timeout=WAIT))
    attempt = os.environ.get("TORCHELASTIC_RESTART_COUNT", "0")
    store = dist.PrefixStore(f"navpipe/attempt_{attempt}", store)
    dist.init_process_group(backend=backend, store=store, rank=rank, world_size=world, timeout=WAIT)
