"""SSL's strong augmentation: the batched ``ImageAugment.apply`` against its per-image reference, same draws.

Run: .venv/bin/python bench/bench_augment.py [--panoramas 32] [--repeats 5] [--threads 1]

One SSL step augments every view of ``--panoramas`` panoramas twice, each view with its own draw (StrongAugment,
per frame). Cases, interleaved (bench/timing.py: fastest of ``--repeats`` rounds):
- ``per-image reference``: ``augment_one`` image by image (a Python loop, what a per-image pipeline costs);
- ``batched apply``: one ``apply`` call (one crop-resize for the batch, the colour jitter in 16 calls);
- ``crop-resize only``: the batch's crops, one ``F.interpolate`` per image vs ``resized_crops`` in one call.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import torch
from timing import fastest
from torch.nn import functional as F

from pipeline.algos.augment import StrongAugment, resized_crops


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--panoramas", type=int, default=32, help="ssl.batch_size (default 32)")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    aug = StrongAugment("inconsistent")
    g = torch.Generator().manual_seed(0)
    images = torch.randint(0, 256, (args.panoramas, 4, 3, 64, 64), dtype=torch.uint8, generator=g)
    params = [aug.sample((args.panoramas, 4), g) for _ in range(2)]
    x = images.float().div(255.0).flatten(0, 1)
    flat = [p.reshape(args.panoramas * 4) for p in params]

    def reference() -> None:
        for p in flat:
            for i in range(len(x)):
                aug.augment_one(x[i], p[i])

    def batched() -> None:
        for p in params:
            aug.apply(images, p)

    def crops_loop() -> None:
        for i, (top, left, h, w) in enumerate(flat[0].crop.tolist()):
            patch = x[i : i + 1, :, top : top + h, left : left + w]
            F.interpolate(patch, size=(64, 64), mode="bilinear", align_corners=False, antialias=True)

    def crops_batched() -> None:
        resized_crops(x, flat[0].crop, 64)

    seconds = fastest(
        {"reference": reference, "batched": batched, "crops_loop": crops_loop, "crops_batched": crops_batched},
        args.repeats,
    )
    n = 2 * len(x)
    print(
        f"# strong augmentation, {time.strftime('%Y-%m-%d')}, {platform.node()}, {os.cpu_count()} CPUs, "
        f"{args.threads} torch thread(s), {args.panoramas} panoramas x 4 views x 2 copies = {n} images per SSL step"
    )
    print("| case | ms per SSL step | images/s | speed-up |")
    print("|---|---:|---:|---:|")
    rows = [
        ("per-image reference (augment_one loop)", "reference", "reference", n),
        ("batched apply", "batched", "reference", n),
        ("crop-resize: one interpolate per image (one copy)", "crops_loop", "crops_loop", n // 2),
        ("crop-resize: resized_crops, one call (one copy)", "crops_batched", "crops_loop", n // 2),
    ]
    for label, key, base, count in rows:
        s = seconds[key]
        print(f"| {label} | {s * 1e3:.1f} | {count / s:.0f} | {seconds[base] / s:.2f} |")


if __name__ == "__main__":
    main()
