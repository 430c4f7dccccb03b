"""Torch intra-op threads for work too fine-grained to share between them.

The learner's convolutions use every thread it is given (``threads``), but its augmentation works on chunks
of a few images, chains of small ops: with 2 threads and OpenMP's passive waiting (navpipe's default, since
spinning threads starve the other processes on a shared machine) each op pays a thread wake-up, and an update
on 2 threads ran slower than on 1 (docs/BENCHMARKS.md, "Learner").
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch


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
