"""navpipe: a data-centric pipeline for visual navigation agents.

Importing the package registers the environments with Gymnasium:
``gymnasium.make("navpipe/ImageNav-v0")`` and ``gymnasium.make("navpipe/IceMaze-v0")``.
"""

from pipeline.envs import register_envs

__version__ = "0.1.0"

register_envs()
