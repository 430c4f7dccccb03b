"""The learner: PPO functions, the SSL auxiliary loss, seeded image augmentation, the trainer and the loop.

The store is its only input: ``loop.py`` runs a collection per iteration through ``pipeline.actors`` and reads
the iteration's shards back through ``pipeline.store.RolloutDataset``; ``trainer.py`` collates those stored
episodes (``pipeline.store.batches``) and recomputes rewards from their info. ``ppo.py``, ``ssl.py`` and
``augment.py`` are pure tensor functions that know nothing of the store (docs/ARCHITECTURE.md, sections 2 and 4).
"""

from pipeline.learn.augment import AugParams, ImageAugment, StrongAugment, WeakAugment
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
