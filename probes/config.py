"""The probe job's configs: the probe set (:class:`ProbeDataConfig`), how a probe trains (:class:`ProbeConfig`)
and the job (:class:`ProbeJobConfig`). Plain dataclasses that import no torch, so ``navpipe probe`` checks its
config and refuses bad input before it loads a network or renders a view.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal

from pipeline.config import ConfigError, to_dict
from pipeline.envs.imagenav.apartment import LayoutConfig
from pipeline.envs.imagenav.config import ImageNavConfig
from pipeline.store.dataset import dataset_root

SCENE_SPLIT = {"train": "train", "val": "test"}  # probe split -> ImageNav scene split it is drawn from
RENDERERS = ("gl", "warp")


@dataclass(frozen=True)
class ProbeConfig:
    """How one probe (or the supervised reference) is trained; defaults are appendix D's."""

    epochs: int = 60  # appendix D
    lr: float = 1e-3  # appendix D, Adam
    batch_size: int = 256
    weight_decay: float = 0.0
    crop_scale: tuple[float, float] = (0.08, 1.0)  # torchvision's RandomResizedCrop defaults (appendix D)
    crop_ratio: tuple[float, float] = (3 / 4, 4 / 3)
    flip_prob: float = 0.5  # torchvision's RandomHorizontalFlip default
    patience: int = 15  # epochs without a better validation top-1 before stopping; 0 runs every epoch
    trials: int = 1  # the paper averages 3 evaluation trials (Table 2); 1 on this CPU
    seed: int = 0
    threads: int = 2  # the development machines have 2 cores, shared

    def __post_init__(self) -> None:
        checks = [
            (self.epochs >= 1, f"probe.epochs={self.epochs} must be at least 1 (paper: 60)"),
            (self.lr > 0, f"probe.lr={self.lr} must be positive (paper: 1e-3)"),
            (self.batch_size >= 1, f"probe.batch_size={self.batch_size} must be at least 1"),
            (0 < self.crop_scale[0] <= self.crop_scale[1] <= 1, f"probe.crop_scale={self.crop_scale} is off"),
            (0 < self.crop_ratio[0] <= self.crop_ratio[1], f"probe.crop_ratio={self.crop_ratio} is off"),
            (0 <= self.flip_prob <= 1, f"probe.flip_prob={self.flip_prob} must be in [0, 1]"),
            (self.patience >= 0, f"probe.patience={self.patience} must be 0 (off) or more"),
            (self.trials >= 1, f"probe.trials={self.trials} must be at least 1"),
            (self.threads >= 1, f"probe.threads={self.threads} must be at least 1"),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(message)


@dataclass(frozen=True)
class ProbeDataConfig:
    """What defines a probe set. Defaults fit the 2-core CPU: ~4000 + 1000 views at 64 px render in ~15 s."""

    # Fields added after probe sets were first written, with the value that means what a config meant before the
    # field existed: the stored config leaves them out at that value (:meth:`stored`), so the manifest, its
    # compat hash and probe.json of a default set are the same bytes as before (as ImageNavConfig.LATER_FIELDS).
    LATER_FIELDS: ClassVar[dict[str, Any]] = {"renderer": "gl"}

    name: str = "imagenav-probe-v1"  # folder under ``root``; a path with a slash is used as is
    root: str = "datasets"
    seed: int = 0
    resolution: int = 64  # ImageNav's CPU resolution (paper: 128)
    train_images: int = 4000  # paper: 275k Places365 images (appendix E); sized for this machine
    val_images: int = 1000  # paper: 5.5k
    min_inside: float = 1.5  # metres the centre ray must travel inside the labelled room
    eye_height: float = 1.25  # ImageNav's camera height
    agent_radius: float = 0.18  # positions the ImageNav agent could stand at
    scene_seed: int = 0  # the ImageNav scenes: same seed and counts as the env, so the same apartments
    num_train_scenes: int = 72
    num_test_scenes: int = 14
    layout: LayoutConfig = field(default_factory=LayoutConfig)
    renderer: Literal["gl", "warp"] = "gl"  # RENDERERS; last, so stored configs keep their key order

    def __post_init__(self) -> None:
        checks = [
            (8 <= self.resolution <= 512, f"data.resolution={self.resolution} must be in [8, 512] pixels"),
            (self.train_images >= 1, f"data.train_images={self.train_images} must be at least 1"),
            (self.val_images >= 1, f"data.val_images={self.val_images} must be at least 1"),
            (0.2 <= self.min_inside <= 5.0, f"data.min_inside={self.min_inside} m must be in [0.2, 5]"),
            (0.2 <= self.eye_height < self.layout.wall_height, f"data.eye_height={self.eye_height} m is off"),
            (self.num_train_scenes >= 1, f"data.num_train_scenes={self.num_train_scenes} must be at least 1"),
            (self.num_test_scenes >= 1, f"data.num_test_scenes={self.num_test_scenes} must be at least 1"),
            (bool(self.name.strip()), "data.name must not be empty"),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(message)
        if self.renderer not in RENDERERS:
            raise ConfigError(f"data.renderer={self.renderer!r} is not one of {list(RENDERERS)}")

    def stored(self) -> dict[str, Any]:
        """The config as the manifest and probe.json record it: :attr:`LATER_FIELDS` at their old value left
        out, so a set built before such a field existed keeps its config, hash and name."""
        full = to_dict(self)
        return {k: v for k, v in full.items() if k not in self.LATER_FIELDS or v != self.LATER_FIELDS[k]}

    def imagenav(self) -> ImageNavConfig:
        """The ImageNav config whose scenes we draw from (its train/test scene ids are disjoint)."""
        return ImageNavConfig(
            resolution=self.resolution,
            eye_height=self.eye_height,
            agent_radius=self.agent_radius,
            scene_seed=self.scene_seed,
            num_train_scenes=self.num_train_scenes,
            num_test_scenes=self.num_test_scenes,
            layout=self.layout,
            renderer=self.renderer,
        )

    def scene_ids(self, split: str) -> list[int]:
        return list(self.imagenav().scene_ids(SCENE_SPLIT[split]))

    def images(self, split: str) -> int:
        return self.train_images if split == "train" else self.val_images

    def path(self) -> Path:
        return dataset_root(self.name, self.root)


@dataclass(frozen=True)
class ProbeJobConfig:
    """A ``navpipe probe`` job: which data, how to train the probes, which architecture for the built rows."""

    data: ProbeDataConfig = field(default_factory=ProbeDataConfig)
    probe: ProbeConfig = field(default_factory=ProbeConfig)
    encoder: str | None = None  # None: the checkpoints' own encoder (small_cnn when no checkpoint is given)
    baseline: str | None = None  # row name the top-1 gain is measured against; None: first checkpoint row
    out: str = "outputs/probe"
