"""Learner building blocks on CPU: encoder forward+backward images/s, episodic vs per-frame augmentation cost.

    .venv/bin/python bench/bench_learner_models.py [--threads 2] [--repeats 5]

Timings on shared machines are noisy: each figure is the fastest of ``--repeats`` runs (the least disturbed by
other processes), and the tables give ratios measured in the same run. The paper reports a 1.9x wall-clock
training speed-up from episodic over per-frame augmentation (section 5.2); we measure the augmentation alone,
and per frame of a learner pass (augmentation + encoder forward+backward).
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable

import torch

from pipeline.learn.augment import StrongAugment, WeakAugment
from pipeline.models.encoders import build_encoder


def timed(fn: Callable[[], object], repeats: int, warmup: int = 1) -> float:
    """Fastest seconds of ``fn()`` over ``repeats`` runs after ``warmup`` runs."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def encoder_images_per_s(name: str, batch: int, repeats: int) -> float:
    """Forward + backward of a batch of 64 px uint8 images through the encoder (a learner update)."""
    torch.manual_seed(0)
    encoder = build_encoder(name, image_size=64)
    images = torch.randint(0, 256, (batch, 3, 64, 64), dtype=torch.uint8)

    def step() -> None:
        encoder.zero_grad(set_to_none=True)
        encoder(images).square().mean().backward()

    return batch / timed(step, repeats)


def augment_seconds(aug: WeakAugment | StrongAugment, frames: torch.Tensor, seeds: list[int], repeats: int) -> float:
    """Draw parameters from the episodes' seeds and apply them to a (B, T, V, 3, H, W) batch (learner)."""
    num_frames = frames.shape[1]
    return timed(lambda: aug.apply(frames, aug.params_for_episodes(seeds, num_frames)), repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads (the machine has 2 cores)")
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per figure; the median is reported")
    parser.add_argument("--episodes", type=int, default=4, help="episodes per augmentation batch")
    parser.add_argument("--steps", type=int, default=64, help="steps per episode (Table 3 rollout length 64)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    cpu = platform.processor() or platform.machine()
    print(f"# bench_learner_models: torch {torch.__version__}, {args.threads} threads, {cpu}")
    print()
    print("| encoder (64 px) | batch | fwd+bwd images/s | relative to small_cnn |")
    print("|---|---|---|---|")
    rates = {}
    batches = {"small_cnn": 256, "resnet18_half": 64}
    for name, batch in batches.items():
        rates[name] = encoder_images_per_s(name, batch, args.repeats)
    for name, rate in rates.items():
        print(f"| {name} | {batches[name]} | {rate:,.0f} | {rate / rates['small_cnn']:.3f} |")

    g = torch.Generator().manual_seed(0)
    b, t = args.episodes, args.steps
    frames = torch.randint(0, 256, (b, t, 4, 3, 64, 64), dtype=torch.uint8, generator=g)
    n_images = b * t * 4
    seeds = list(range(b))
    print()
    print(
        f"| augmentation ({b} episodes x {t} steps x 4 views = {n_images} images) | ms | images/s | "
        "per-frame / episodic |"
    )
    print("|---|---|---|---|")
    results = {}
    for label, aug in (
        ("weak episodic", WeakAugment("episodic")),
        ("weak per-frame (inconsistent)", WeakAugment("inconsistent")),
        ("strong episodic (Figure 5 variant)", StrongAugment("episodic")),
        ("strong per-frame (as SSL draws it)", StrongAugment("inconsistent")),
    ):
        results[label] = augment_seconds(aug, frames, seeds, args.repeats)
    for label, sec in results.items():
        base = results["weak episodic"] if label.startswith("weak") else results["strong episodic (Figure 5 variant)"]
        print(f"| {label} | {1e3 * sec:.1f} | {n_images / sec:,.0f} | {sec / base:.2f} |")

    print()
    print(
        "| learner pass (weak aug + encoder fwd+bwd) | episodic ms per 1k images | per-frame ms per 1k images "
        "| per-frame / episodic |"
    )
    print("|---|---|---|---|")
    aug_epi = results["weak episodic"] / n_images
    aug_inc = results["weak per-frame (inconsistent)"] / n_images
    for name, rate in rates.items():
        enc = 1.0 / rate
        print(
            f"| {name} | {1e3 * 1e3 * (aug_epi + enc):.1f} | {1e3 * 1e3 * (aug_inc + enc):.1f} | "
            f"{(aug_inc + enc) / (aug_epi + enc):.2f} |"
        )


if __name__ == "__main__":
    main()
