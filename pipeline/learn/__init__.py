"""Learner building blocks: PPO functions, the SSL auxiliary loss and seeded image augmentation.

The training loop that reads shards and calls these lives with the CLI; these modules know nothing of the
store.
"""

from pipeline.learn.augment import AugParams, ImageAugment, StrongAugment, WeakAugment, build_augment
from pipeline.learn.ppo import (
    PPOConfig,
    compute_gae,
    explained_variance,
    head_value_loss,
    masked_mean,
    policy_loss,
    total_loss,
    value_loss,
)
from pipeline.learn.ssl import MomentumContrast, SSLConfig, ema_update, info_nce, ssl_loss

__all__ = [
    "AugParams",
    "ImageAugment",
    "MomentumContrast",
    "PPOConfig",
    "SSLConfig",
    "StrongAugment",
    "WeakAugment",
    "build_augment",
    "compute_gae",
    "ema_update",
    "explained_variance",
    "head_value_loss",
    "info_nce",
    "masked_mean",
    "policy_loss",
    "ssl_loss",
    "total_loss",
    "value_loss",
]
