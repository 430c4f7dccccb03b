"""Keep large freed blocks in the process's heap, for training loops that allocate the same big tensors every step.

glibc's malloc maps every block above its mmap threshold (32 MB at most, by default) straight from the kernel and
hands it back when freed. A step whose tensors are tens of MB each (the relative-pose all-pairs batch: thousands
of pairs times 64 channels times 32 columns) then has the kernel map and zero fresh pages for each of them, every
step: there it was most of the step's time in the kernel and made the step 1.6x slower (docs/BENCHMARKS.md,
"Relative-pose training"). Raising the mmap and trim thresholds keeps those blocks for reuse; the price is that
memory freed stays with the process until it exits, which a training run does not mind.
"""

from __future__ import annotations

import ctypes
import ctypes.util

M_TRIM_THRESHOLD = -1  # glibc's mallopt parameters (malloc.h)
M_MMAP_THRESHOLD = -3


def keep_freed_blocks(threshold_bytes: int = 1 << 30) -> bool:
    """Serve blocks up to ``threshold_bytes`` from the heap and never trim it below that; True where the C
    library is glibc and took the setting, False elsewhere (the allocator then stays as it was)."""
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    mallopt = getattr(ctypes.CDLL(name), "mallopt", None)
    if mallopt is None:  # not glibc (musl, macOS)
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, threshold_bytes)) and bool(mallopt(M_TRIM_THRESHOLD, threshold_bytes))
