"""navpipe: a data-centric pipeline for visual navigation agents.

Importing the package registers the environments with Gymnasium:
``gymnasium.make("navpipe/ImageNav-v1")`` and ``gymnasium.make("navpipe/IceMaze-v0")``.

It is also the one place that picks MuJoCo's GL backend: offscreen EGL unless ``MUJOCO_GL`` is set. MuJoCo reads
it when it first creates a GL context and PyOpenGL when it is imported, and every module that renders is inside
this package, so this runs before either.

And Mesa's llvmpipe renders in the calling thread (``LP_NUM_THREADS=0``) unless told otherwise: a 64 px panorama
is too small for its worker threads to pay (a quarter to a third slower with them here, docs/BENCHMARKS.md), and
every actor is one process on one core. Mesa reads it when it creates its first context.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
os.environ.setdefault("LP_NUM_THREADS", "0")

from pipeline.envs import register_envs  # noqa: E402

__version__ = "0.1.0"

register_envs()
