"""IceMaze (seed 2): a velocity-commanded quadruped in a two-hallway maze where one hallway holds an icy ramp
that looks exactly like the floor. Registered as ``navpipe/IceMaze-v0``."""

from pipeline.envs.icemaze.env import IceMazeConfig, IceMazeEnv

__all__ = ["IceMazeConfig", "IceMazeEnv"]
