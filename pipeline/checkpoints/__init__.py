"""Checkpoints: the folder format, and a checkpoint played as a behaviour policy.

- :mod:`.files`: a checkpoint folder written atomically, found (``latest``), read and verified, and the agent,
  encoder or trainer state rebuilt from it;
- :mod:`.policy`: :func:`~pipeline.checkpoints.policy.load_policy`, the actors' checkpoint loader.

It sits below the actors, which import :mod:`.policy` only inside the function that first plays a checkpoint
(so actors load without torch), and below the training loop and relpose's training stage, which write
checkpoints; it imports ``pipeline/algos/`` for the augmentation and task inputs the learner replays, and
relpose's controller, which plays a relpose checkpoint (docs/ARCHITECTURE.md section 2).
"""
