"""ImageNav in procedurally generated apartments with typed rooms (the paper's task on MuJoCo).

The names below load the env (and MuJoCo) on first use, so importing a light submodule such as
:mod:`pipeline.envs.imagenav.actions` does not.
"""

from __future__ import annotations

from pipeline.lazy import lazy_exports

_LAZY = {
    "ACTION_NAMES": "pipeline.envs.imagenav.actions",
    "ROOM_TYPES": "pipeline.envs.imagenav.rooms",
    "ImageNavConfig": "pipeline.envs.imagenav.config",
    "ImageNavEnv": "pipeline.envs.imagenav.env",
    "DIFFICULTIES": "pipeline.envs.imagenav.episodes",
    "EpisodeSpec": "pipeline.envs.imagenav.episodes",
}
__all__, __getattr__ = lazy_exports(__name__, _LAZY)
