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


def vector_steps_per_second(envs, probs, seconds: float, warmup: int = 1) -> float:
    """Sub-env steps/s of a Gymnasium vector env under random actions drawn with odds ``probs``: reset with
    seed 0, ``warmup`` untimed steps, then steps for ``seconds``. The caller closes ``envs``."""
    import numpy as np

    n = envs.num_envs
    rng = np.random.default_rng(0)
    envs.reset(seed=0)
    for _ in range(warmup):
        envs.step(rng.choice(len(probs), size=n, p=probs))
    count, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        envs.step(rng.choice(len(probs), size=n, p=probs))
        count += n
    return count / (time.perf_counter() - start)
