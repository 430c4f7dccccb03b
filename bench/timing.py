"""Timing helpers shared by the benchmarks (run as scripts: ``python bench/<name>.py`` puts bench/ on sys.path)."""

from __future__ import annotations

import time
from collections.abc import Callable


def fastest(cases: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """Seconds per case: one warm-up round, then the fastest of ``repeats`` interleaved rounds.

    Interleaving gives every case the same share of a noisy, shared machine; the minimum is the least disturbed.
    """
    for fn in cases.values():
        fn()
    best = {label: float("inf") for label in cases}
    for _ in range(repeats):
        for label, fn in cases.items():
            start = time.perf_counter()
            fn()
            best[label] = min(best[label], time.perf_counter() - start)
    return best
