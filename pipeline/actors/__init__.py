"""Actors: processes that play an env with a behaviour policy and write every episode to the store.

Public face: :func:`collect` with a :class:`CollectConfig` (what ``navpipe collect`` runs), the
:class:`Policy` protocol (defined in ``pipeline/policy.py``) with :class:`RandomPolicy`, :class:`OraclePolicy`
and :class:`CheckpointPolicy`, and :func:`register_checkpoint_loader`, the hook through which checkpoints become
playable (by default ``pipeline/checkpoints/policy.py``, imported when an actor first plays one).
"""

from pipeline.actors.collect import CollectConfig, CollectResult, collect
from pipeline.actors.policies import CheckpointPolicy, OraclePolicy, RandomPolicy, register_checkpoint_loader
from pipeline.policy import Policy, PolicyOutput

__all__ = [
    "CheckpointPolicy",
    "CollectConfig",
    "CollectResult",
    "OraclePolicy",
    "Policy",
    "PolicyOutput",
    "RandomPolicy",
    "collect",
    "register_checkpoint_loader",
]
