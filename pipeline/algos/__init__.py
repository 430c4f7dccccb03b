"""The learning algorithms: PPO, the SSL auxiliary loss, imitation, seeded image augmentation and the trainer.

Functions and classes over stored episodes and tensors, with no actor, checkpoint file or run folder in them:
``ppo.py``, ``ssl.py`` and ``augment.py`` are pure tensor functions that know nothing of the store;
``tasks.py`` turns stored fields into network inputs (for the learner and the checkpoint policy alike);
``rewards.py`` recomputes rewards from stored info; ``imitation.py`` builds behaviour-cloning batches from
stored oracle labels; ``trainer.py`` holds the :class:`~pipeline.algos.trainer.Learner`, which collates stored
episodes (``pipeline.store.batches``) and updates on them. The loop that runs them is ``pipeline/training/``
(docs/ARCHITECTURE.md, sections 2 and 4). The configs (``configs.py``) import no torch.

The names below load their module (and torch) on first use, so importing :mod:`.configs` to check a config
does not.
"""

from __future__ import annotations

from pipeline.lazy import lazy_exports

_LAZY = {
    "AugParams": "pipeline.algos.augment",
    "ImageAugment": "pipeline.algos.augment",
    "StrongAugment": "pipeline.algos.augment",
    "WeakAugment": "pipeline.algos.augment",
    "PPOConfig": "pipeline.algos.configs",
    "SSLConfig": "pipeline.algos.configs",
    "compute_gae": "pipeline.algos.ppo",
    "explained_variance": "pipeline.algos.ppo",
    "head_value_loss": "pipeline.algos.ppo",
    "masked_mean": "pipeline.algos.ppo",
    "policy_loss": "pipeline.algos.ppo",
    "total_loss": "pipeline.algos.ppo",
    "value_loss": "pipeline.algos.ppo",
    "MomentumContrast": "pipeline.algos.ssl",
    "ema_update": "pipeline.algos.ssl",
    "info_nce": "pipeline.algos.ssl",
    "ssl_loss": "pipeline.algos.ssl",
}
__all__, __getattr__ = lazy_exports(__name__, _LAZY)
