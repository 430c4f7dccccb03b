"""The learning algorithms: PPO, the SSL auxiliary loss, imitation, seeded image augmentation and the trainer.

Functions and classes over stored episodes and tensors, with no actor, checkpoint file or run folder in them:
``ppo.py``, ``ssl.py`` and ``augment.py`` are pure tensor functions that know nothing of the store;
``tasks.py`` turns stored fields into network inputs (for the learner and the checkpoint policy alike);
``rewards.py`` recomputes rewards from stored info; ``imitation.py`` builds behaviour-cloning batches from
stored oracle labels; ``trainer.py`` holds the :class:`~pipeline.algos.trainer.Learner`, which collates stored
episodes (``pipeline.store.batches``) and updates on them. The loop that runs them is ``pipeline/training/``
(docs/ARCHITECTURE.md, sections 2 and 4).
"""

from pipeline.algos.augment import AugParams, ImageAugment, StrongAugment, WeakAugment
from pipeline.algos.ppo import (
    PPOConfig,
    compute_gae,
    explained_variance,
    head_value_loss,
    masked_mean,
    policy_loss,
    total_loss,
    value_loss,
)
from pipeline.algos.ssl import MomentumContrast, SSLConfig, ema_update, info_nce, ssl_loss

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
