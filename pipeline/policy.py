"""What every behaviour policy is: the protocol the actors play and the output each step returns.

It sits below both its users, the actors' policies (``pipeline/actors/policies.py``) and the checkpoint
policy (``pipeline/checkpoints/policy.py``), so neither imports the other for it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np


@dataclass
class PolicyOutput:
    """Per sub-env: ``actions`` (batched like the action space), ``log_probs`` and ``values`` (float32, (N,))."""

    actions: np.ndarray
    log_probs: np.ndarray
    values: np.ndarray


class Policy(Protocol):
    """Acts on the batched observation of an actor's vector env; ``reset(i, seed)`` starts sub-env ``i``'s
    next episode (a recurrent policy clears its state, a stochastic one reseeds from the episode's seed).

    Optional hooks the actors call when a policy has them: ``bind_env(env_config)`` once, before the first
    episode, with the config the envs play (a policy that dead-reckons reads the env's turn and step there), and
    ``executed(actions)`` after each step with the actions the envs took (another policy's, in a mixture)."""

    name: str  # "random", "oracle", or the checkpoint path
    version: int  # stored as policy.version; the learner's iteration for checkpoints, 0 otherwise

    def reset(self, env_index: int, seed: int, augmentation_seed: int = 0) -> None: ...
    def act(self, obs: dict[str, np.ndarray], infos: list[dict[str, Any]]) -> PolicyOutput: ...
