"""Torch intra-op threads for work too fine-grained to share between them when idle threads sleep.

The learner's convolutions use every thread it is given (``threads``), but its augmentation works on chunks
of a few images, chains of small ops. With OpenMP's passive waiting (navpipe's default, since spinning threads
starve the other processes on a shared machine) each op pays a thread wake-up, and an update on 2 threads ran
slower than on 1 (docs/BENCHMARKS.md, "Learner"), so there the augmentation runs on one thread. Threads that
spin (``OMP_WAIT_POLICY=ACTIVE``) or spin a while first (OpenMP's default) wake at once, and there splitting
the same ops over 2 threads made an SSL update 1.1-1.6x faster (docs/BENCHMARKS.md, "Fourth session").
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager, nullcontext

import torch


def threads_wait_passively() -> bool:
    """Whether OpenMP's idle threads sleep: ``OMP_WAIT_POLICY`` as the process started with it (OpenMP reads it
    once, when torch loads; navpipe's CLI sets PASSIVE unless it is set)."""
    return os.environ.get("OMP_WAIT_POLICY", "").strip().upper() == "PASSIVE"


@contextmanager
def one_thread() -> Iterator[None]:
    """Run the torch ops inside on one intra-op thread, then give back the thread count there was."""
    threads = torch.get_num_threads()
    if threads == 1:
        yield
        return
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def fine_grained_ops() -> AbstractContextManager[None]:
    """Chains of small torch ops: on one intra-op thread when idle threads sleep, on all of them otherwise."""
    return one_thread() if threads_wait_passively() else nullcontext()
