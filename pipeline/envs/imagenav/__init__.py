"""ImageNav in procedurally generated apartments with typed rooms (the paper's task on MuJoCo).

The names below load the env (and MuJoCo) on first use, so importing a light submodule such as
:mod:`pipeline.envs.imagenav.actions` does not.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "ACTION_NAMES": "pipeline.envs.imagenav.actions",
    "ROOM_TYPES": "pipeline.envs.imagenav.rooms",
    "ImageNavConfig": "pipeline.envs.imagenav.config",
    "ImageNavEnv": "pipeline.envs.imagenav.env",
    "DIFFICULTIES": "pipeline.envs.imagenav.episodes",
    "EpisodeSpec": "pipeline.envs.imagenav.episodes",
}
__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_LAZY[name]), name)
