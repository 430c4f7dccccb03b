"""Torch intra-op threads for work too fine-grained to share between them when idle threads sleep.

The learner's convolutions use every thread it is given (``threads``), but its augmentation works on chunks
of a few images, chains of small ops. With OpenMP's passive waiting (what ``navpipe`` sets, since spinning
threads starve the other processes on a shared machine) each op pays a thread wake-up, and an update on 2
threads ran slower than on 1 (docs/BENCHMARKS.md, "Learner"), so there the augmentation runs on one thread.
Threads that spin (``OMP_WAIT_POLICY=ACTIVE``) or spin a while first (OpenMP's default) wake at once, and there
splitting the same ops over 2 threads made an SSL update 1.1-1.6x faster (docs/BENCHMARKS.md, "Learner: threads
and OpenMP's wait policy").

Which of the two a learner does is its config's ``augment_threads``, never the environment: a learner built in
a notebook runs the same code as one under ``navpipe train``.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager, nullcontext
from contextvars import ContextVar
from typing import Literal

AugmentThreads = Literal["one", "all"]
AUGMENT_THREADS: tuple[AugmentThreads, ...] = ("one", "all")

# What fine_grained_ops does outside any learner (an actor's augmentation, a direct call): the default.
_setting: ContextVar[AugmentThreads] = ContextVar("augment_threads", default="one")


@contextmanager
def one_thread() -> Iterator[None]:
    """Run the torch ops inside on one intra-op thread, then give back the thread count there was."""
    import torch  # here: the configs import this module's names, and a config is checked before torch loads

    threads = torch.get_num_threads()
    if threads == 1:
        yield
        return
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


@contextmanager
def augment_threads(setting: AugmentThreads) -> Iterator[None]:
    """Run :func:`fine_grained_ops` inside on ``setting``'s threads: the learner passes its config's value, so
    the augmentation does not depend on what called the learner."""
    if setting not in AUGMENT_THREADS:
        raise ValueError(f"augment_threads={setting!r} is not one of {list(AUGMENT_THREADS)}")
    token = _setting.set(setting)
    try:
        yield
    finally:
        _setting.reset(token)


def fine_grained_ops() -> AbstractContextManager[None]:
    """Chains of small torch ops: on one intra-op thread ("one", the default), or on all of them ("all")."""
    return one_thread() if _setting.get() == "one" else nullcontext()
