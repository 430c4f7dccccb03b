"""Probe throughput on CPU: probe-set rendering images/s, and probe training images/s per encoder.

    MUJOCO_GL=egl .venv/bin/python bench/bench_probes.py [--threads 2] [--repeats 5] [--views 200]

Rendering: *sampled views* is ``render_scene`` (pose sampling with the label rule + one single-camera render per
view) in an already compiled scene; *bare render* renders the same poses again, so ``sampled / bare`` is what
the label rule costs. *Store write* is the LeRobot shard writer (PNG + ``save_episode``) on the same images.

Training: one step of the linear probe (``RandomResizedCrop`` + flip, frozen encoder forward under ``no_grad``,
linear head forward + backward + Adam) against one step of the supervised reference (the same, but forward +
backward + Adam through the whole encoder). Timings on shared machines are noisy: cases run interleaved,
round-robin, each figure is the fastest of ``--repeats`` rounds, and ratios are within one run.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import torch  # noqa: E402
from timing import fastest
from torch.nn import functional as F  # noqa: E402

from pipeline.models import build_encoder  # noqa: E402
from probes.dataset import ProbeDataConfig, ProbeScene, _write, render_scene, scene_rng  # noqa: E402
from probes.linear import FrozenEncoderClassifier, RandomResizedCropFlip  # noqa: E402
from probes.supervised import EncoderClassifier  # noqa: E402

BATCH = {"small_cnn": 256, "resnet18_half": 64}


def render_cases(views: int, resolution: int) -> tuple[dict[str, Callable[[], object]], ProbeScene]:
    cfg = ProbeDataConfig(resolution=resolution)
    scene = ProbeScene(cfg.scene_ids("train")[0], cfg)
    poses = render_scene(scene, views, scene_rng(0, "train", scene.id)).poses
    round_no = iter(range(1 << 30))

    def sampled() -> object:
        return render_scene(scene, views, scene_rng(next(round_no), "train", scene.id))

    def bare() -> object:
        return [scene.render(float(x), float(y), float(yaw)) for x, y, yaw in poses]

    return {"sampled views": sampled, "bare render": bare}, scene


def store_write(views: int, resolution: int) -> float:
    """Seconds to store ``views`` images (one shard per split, as a probe set is stored), lerobot imported."""
    cfg = ProbeDataConfig(resolution=resolution, train_images=views, val_images=views)
    scene = ProbeScene(cfg.scene_ids("train")[0], cfg)
    part = render_scene(scene, views, scene_rng(0, "train", scene.id))
    scene.close()
    root = Path(tempfile.mkdtemp(prefix="bench-probe-"))
    try:
        _write(root / "warm", cfg, {"train": [part], "val": [part]})  # imports lerobot and datasets
        start = time.perf_counter()
        _write(root / "timed", cfg, {"train": [part], "val": [part]})
        return time.perf_counter() - start
    finally:
        shutil.rmtree(root, ignore_errors=True)


def train_step(name: str, supervised: bool) -> Callable[[], None]:
    torch.manual_seed(0)
    encoder = build_encoder(name, image_size=64)
    model = EncoderClassifier(encoder, 8) if supervised else FrozenEncoderClassifier(encoder, 8)
    params = list(model.parameters()) if supervised else list(model.head.parameters())
    optimizer = torch.optim.Adam(params, lr=1e-3)
    augment = RandomResizedCropFlip(64, (0.08, 1.0), (3 / 4, 4 / 3), 0.5)
    gen = torch.Generator().manual_seed(0)
    images = torch.randint(0, 256, (BATCH[name], 64, 64, 3), dtype=torch.uint8)
    labels = torch.randint(0, 8, (BATCH[name],))
    model.train()

    def step() -> None:
        x = augment(images.permute(0, 3, 1, 2).float().div_(255.0), gen)
        loss = F.cross_entropy(model(x), labels)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    return step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--views", type=int, default=200, help="views per rendering round")
    parser.add_argument("--resolution", type=int, default=64)
    parser.add_argument("--encoders", default="small_cnn,resnet18_half")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"# {platform.machine()}, {os.cpu_count()} CPUs, torch {torch.__version__}, {args.threads} threads")

    cases, scene = render_cases(args.views, args.resolution)
    seconds = fastest(cases, args.repeats)
    scene.close()
    write = store_write(args.views, args.resolution)
    rate = {k: args.views / v for k, v in seconds.items()}
    print(f"\n| {args.resolution}px views | sampled views/s | bare render/s | sampled / bare | store write/s |")
    print("|---|---|---|---|---|")
    print(
        f"| 1 process | {rate['sampled views']:.0f} | {rate['bare render']:.0f} | "
        f"{rate['sampled views'] / rate['bare render']:.2f} | {2 * args.views / write:.0f} |"
    )

    names = args.encoders.split(",")
    steps = {}
    for name in names:
        steps[f"{name} linear"] = train_step(name, supervised=False)
        steps[f"{name} supervised"] = train_step(name, supervised=True)
    seconds = fastest(steps, args.repeats)
    print("\n| encoder (64 px) | linear probe train images/s | supervised train images/s | linear / supervised |")
    print("|---|---|---|---|")
    for name in names:
        linear = BATCH[name] / seconds[f"{name} linear"]
        sup = BATCH[name] / seconds[f"{name} supervised"]
        print(f"| {name} | {linear:.0f} | {sup:.0f} | {linear / sup:.2f} |")
    epochs = 60  # appendix D
    default = ProbeDataConfig()
    linear = BATCH["small_cnn"] / seconds["small_cnn linear"] if "small_cnn" in names else float("nan")
    print(
        f"\nAt these rates a default probe ({default.train_images} images x {epochs} epochs, small_cnn) needs "
        f"{default.train_images * epochs / linear:.0f} s of training, validation passes aside."
    )


if __name__ == "__main__":
    main()
