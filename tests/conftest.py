"""Shared test set-up: offscreen EGL rendering, and small ImageNav configs so the suite stays fast on 2 cores."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
