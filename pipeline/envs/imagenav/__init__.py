"""ImageNav in procedurally generated apartments with typed rooms (the paper's task on MuJoCo)."""

from pipeline.envs.imagenav.env import ACTION_NAMES, ROOM_TYPES, ImageNavConfig, ImageNavEnv
from pipeline.envs.imagenav.episodes import DIFFICULTIES, EpisodeSpec

__all__ = ["ACTION_NAMES", "DIFFICULTIES", "ROOM_TYPES", "EpisodeSpec", "ImageNavConfig", "ImageNavEnv"]
