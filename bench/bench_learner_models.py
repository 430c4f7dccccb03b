"""Learner building blocks on CPU: encoder forward+backward images/s, episodic vs per-frame augmentation cost.

    .venv/bin/python bench/bench_learner_models.py [--threads 2] [--repeats 5]

Timings on shared machines are noisy. All cases run interleaved, round-robin, so that a burst of load from other
processes hits every case alike; each figure is the fastest of ``--repeats`` rounds, and the tables give ratios
measured in the same run. The paper reports a 1.9x wall-clock training speed-up from episodic over per-frame
augmentation (section 5.2); we measure the augmentation alone, and per frame of a learner pass (augmentation +
encoder forward+backward).
"""

from __future__ import annotations

import argparse
import platform
from collections.abc import Callable

import torch
from timing import fastest

from pipeline.algos.augment import StrongAugment, WeakAugment
from pipeline.models.encoders import build_encoder

ENCODER_BATCH = {"small_cnn": 256, "resnet18_half": 64}


def encoder_step(name: str) -> Callable[[], None]:
    """Forward + backward of a batch of 64 px uint8 images through the encoder (a learner update)."""
    torch.manual_seed(0)
    encoder = build_encoder(name, image_size=64)
    images = torch.randint(0, 256, (ENCODER_BATCH[name], 3, 64, 64), dtype=torch.uint8)

    def step() -> None:
        encoder.zero_grad(set_to_none=True)
        encoder(images).square().mean().backward()

    return step


def augment_step(aug: WeakAugment | StrongAugment, frames: torch.Tensor, seeds: list[int]) -> Callable[[], None]:
    """Draw parameters from the episodes' seeds and apply them to a (B, T, V, 3, H, W) batch (learner)."""
    num_frames = frames.shape[1]
    return lambda: aug.apply(frames, aug.params_for_episodes(seeds, num_frames))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads (the machine has 2 cores)")
    parser.add_argument("--repeats", type=int, default=5, help="timed rounds; the fastest is reported")
    parser.add_argument("--episodes", type=int, default=4, help="episodes per augmentation batch")
    parser.add_argument("--steps", type=int, default=64, help="steps per episode (Table 3 rollout length 64)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    b, t = args.episodes, args.steps
    frames = torch.randint(0, 256, (b, t, 4, 3, 64, 64), dtype=torch.uint8, generator=torch.Generator().manual_seed(0))
    n_images = b * t * 4
    seeds = list(range(b))
    augments = {
        "weak episodic": WeakAugment("episodic"),
        "weak per-frame (inconsistent)": WeakAugment("inconsistent"),
        "strong episodic (Figure 5 variant)": StrongAugment("episodic"),
        "strong per-frame (as SSL draws it)": StrongAugment("inconsistent"),
    }
    cases: dict[str, Callable[[], object]] = {name: encoder_step(name) for name in ENCODER_BATCH}
    cases.update({label: augment_step(aug, frames, seeds) for label, aug in augments.items()})
    sec = fastest(cases, args.repeats)

    cpu = platform.processor() or platform.machine()
    print(f"# bench_learner_models: torch {torch.__version__}, {args.threads} threads, {cpu}, best of {args.repeats}")
    print()
    print("| encoder (64 px) | batch | fwd+bwd images/s | relative to small_cnn |")
    print("|---|---|---|---|")
    rates = {name: ENCODER_BATCH[name] / sec[name] for name in ENCODER_BATCH}
    for name, rate in rates.items():
        print(f"| {name} | {ENCODER_BATCH[name]} | {rate:,.0f} | {rate / rates['small_cnn']:.3f} |")

    print()
    print(f"| augmentation ({b} episodes x {t} steps x 4 views = {n_images} images) | ms | images/s | ratio |")
    print("|---|---|---|---|")
    for label in augments:
        base = sec["weak episodic"] if label.startswith("weak") else sec["strong episodic (Figure 5 variant)"]
        print(f"| {label} | {1e3 * sec[label]:.1f} | {n_images / sec[label]:,.0f} | {sec[label] / base:.2f} |")

    print()
    print(
        "| learner pass (weak aug + encoder fwd+bwd) | episodic ms per 1k images | per-frame ms per 1k images | ratio |"
    )
    print("|---|---|---|---|")
    aug_epi = sec["weak episodic"] / n_images
    aug_inc = sec["weak per-frame (inconsistent)"] / n_images
    for name, rate in rates.items():
        enc = 1.0 / rate
        epi, inc = 1e6 * (aug_epi + enc), 1e6 * (aug_inc + enc)
        print(f"| {name} | {epi:.1f} | {inc:.1f} | {inc / epi:.2f} |")


if __name__ == "__main__":
    main()
