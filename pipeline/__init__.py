"""navpipe: a data-centric pipeline for visual navigation agents.

Importing the package registers the environments with Gymnasium:
``gymnasium.make("navpipe/ImageNav-v1")`` and ``gymnasium.make("navpipe/IceMaze-v0")``.

It is also the one place that picks MuJoCo's GL backend: offscreen EGL unless ``MUJOCO_GL`` is set. MuJoCo reads
it when it first creates a GL context and PyOpenGL when it is imported, and every module that renders is inside
this package, so this runs before either.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

from pipeline.envs import register_envs  # noqa: E402

__version__ = "0.1.0"

register_envs()
