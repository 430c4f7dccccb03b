"""Batched ray-cast rendering with MuJoCo Warp: many worlds of one model in one kernel launch, on CPU or CUDA.

The GL renderer (:mod:`pipeline.envs.rendering`) draws one world per call; here each *world* of a Warp model is
one agent pose (the model's mocap body), so a whole vector env's panoramas of one scene are one launch. Settings
follow the GL path: textures, materials and the headlight on, shadows and the skybox off; the output is the same
``(views, H, W, 3)`` uint8 layout, rows top-down.

Two facts measured here shape the code (docs/BENCHMARKS.md):

- MuJoCo Warp compiles one render kernel per distinct static configuration, ~2 s each on the CPU backend (cached
  on disk afterwards), and the clip planes (``znear``/``zfar`` times the model's extent) are part of it. Each
  apartment has its own extent, so every scene would compile its own kernel; the Warp copy of a model gets clip
  planes that do not depend on the extent, and all scenes share one kernel.
- Setting up a scene (model upload, BVH, textures) costs ~50-100 ms; growing the number of worlds rebuilds the
  per-world buffers, so capacity grows in powers of two.
"""

from __future__ import annotations

import math
from types import ModuleType
from typing import Any

import mujoco
import numpy as np

from pipeline.config import ConfigError

INSTALL_HINT = "install the Warp extra: .venv/bin/pip install -e '.[warp]' (scripts/setup.sh does it)"


def import_warp() -> tuple[ModuleType, ModuleType]:
    """``(warp, mujoco_warp)``, imported on first use so the GL path never pays for them; one clear error if
    they are missing."""
    try:
        import warp as wp

        wp.config.log_level = wp.LOG_WARNING  # Warp logs its device table and every kernel load otherwise
        import mujoco_warp as mjw
    except (ImportError, OSError) as exc:  # OSError: a wheel whose native library cannot load here
        raise ConfigError(f"renderer=warp needs mujoco-warp and warp-lang ({exc}); {INSTALL_HINT}") from None
    return wp, mjw


def warp_available() -> bool:
    """Whether the Warp renderer can run here (for tests that skip without it)."""
    try:
        import_warp()
    except ConfigError:
        return False
    return True


def warp_device(device: str) -> str:
    """Warp's name for a torch-style device string: ``cpu``, ``cuda`` or ``cuda:N``."""
    device = str(device)
    if device == "cpu" or device.startswith("cuda"):
        return device
    raise ConfigError(f"device={device!r} is not one Warp renders on; use cpu, cuda or cuda:N")


def warp_model(mjcf: str) -> mujoco.MjModel:
    """The model of ``mjcf`` with clip planes that do not depend on its extent, so that every scene shares one
    compiled render kernel. The near plane keeps its distance in metres (it only scales the rays); the far one
    is off (GL's, 3x the extent, never clips inside an apartment)."""
    model = mujoco.MjModel.from_xml_string(mjcf)
    near = round(float(model.vis.map.znear * model.stat.extent), 3)  # the MJCF rounds znear / extent
    model.stat.extent = 1.0
    model.vis.map.znear, model.vis.map.zfar = near, 0.0  # Warp clips at zfar * extent only when it is > 0
    return model


def mocap_poses(poses: np.ndarray, eye_height: float) -> tuple[np.ndarray, np.ndarray]:
    """The agent body's mocap position (k, 3) and (w, x, y, z) quaternion (k, 4) for (x, y, yaw) rows: the
    same pose :meth:`pipeline.envs.imagenav.env.Scene.render` gives the GL renderer."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    pos = np.column_stack([poses[:, 0], poses[:, 1], np.full(len(poses), eye_height)])
    quat = np.zeros((len(poses), 4))
    quat[:, 0], quat[:, 3] = np.cos(poses[:, 2] / 2), np.sin(poses[:, 2] / 2)
    return pos, quat


class WarpMultiCameraRenderer:
    """Renders the named cameras of one model for a batch of mocap poses:
    ``render(mocap_pos, mocap_quat) -> (k, n_cams, H, W, 3)`` uint8, one launch for the whole batch.

    Warp state is created on the first render, so an env holding this object can be built, pickled or forked
    first (as with the GL renderer).
    """

    def __init__(self, mjcf: str, camera_names: list[str], width: int, height: int, device: str = "cpu"):
        if width <= 0 or height <= 0:
            raise ValueError(f"render size must be positive, got {width}x{height}")
        self.mjcf = mjcf
        self.camera_names = list(camera_names)
        self.width, self.height = int(width), int(height)
        self.device = warp_device(device)
        import_warp()  # a missing Warp install fails here, when the env is built, not at its first render
        self.capacity = 0  # worlds the current buffers hold
        self._state: dict[str, Any] | None = None

    def _setup(self, nworld: int) -> None:
        """Upload the model once; (re)build the per-world data and render context for ``nworld`` worlds."""
        wp, mjw = import_warp()
        with wp.ScopedDevice(self.device):
            if self._state is None:
                mjm = warp_model(self.mjcf)
                self._state = {"mjm": mjm, "m": mjw.put_model(mjm)}
            mjm = self._state["mjm"]
            self._state["d"] = mjw.make_data(mjm, nworld=nworld)
            self._state["rc"] = mjw.create_render_context(
                mjm,
                nworld=nworld,
                cam_res=(self.width, self.height),
                render_rgb=True,
                render_depth=False,
                render_seg=False,
                use_textures=True,
                use_shadows=False,
                render_skybox=False,
                cam_active=self.camera_names,
            )
        self.capacity = nworld

    def _launch(self, mocap_pos: np.ndarray, mocap_quat: np.ndarray):
        """Set the first k worlds' mocap poses (the rest repeat the last one), run kinematics and render."""
        wp, mjw = import_warp()
        k = len(mocap_pos)
        if k == 0:
            raise ValueError("render needs at least one pose")
        if k > self.capacity:
            self._setup(1 << math.ceil(math.log2(k)))
        st = self._state
        pad = self.capacity - k
        pos = np.concatenate([mocap_pos, np.repeat(mocap_pos[-1:], pad, 0)]).astype(np.float32)
        quat = np.concatenate([mocap_quat, np.repeat(mocap_quat[-1:], pad, 0)]).astype(np.float32)
        with wp.ScopedDevice(self.device):
            st["d"].mocap_pos.assign(pos.reshape(self.capacity, 1, 3))
            st["d"].mocap_quat.assign(quat.reshape(self.capacity, 1, 4))
            mjw.kinematics(st["m"], st["d"])
            mjw.camlight(st["m"], st["d"])
            mjw.render(st["m"], st["d"], st["rc"])
        return st["rc"].rgb_data

    def _shape(self, k: int) -> tuple[int, ...]:
        return (k, len(self.camera_names), self.height, self.width, 4)

    def render(self, mocap_pos: np.ndarray, mocap_quat: np.ndarray) -> np.ndarray:
        """Views of every pose as a numpy array (copied to the host if the renderer runs on CUDA)."""
        k = len(mocap_pos)
        packed = self._launch(np.asarray(mocap_pos), np.asarray(mocap_quat)).numpy()[:k]
        # Pixels are packed 0xAARRGGBB, little-endian in memory: bytes B, G, R, A.
        return np.ascontiguousarray(packed.view(np.uint8).reshape(self._shape(k))[..., 2::-1])

    def render_torch(self, mocap_pos: np.ndarray, mocap_quat: np.ndarray):
        """Views of every pose as a uint8 torch tensor on the render device (no host copy on CUDA)."""
        import torch
        import warp as wp

        k = len(mocap_pos)
        packed = wp.to_torch(self._launch(np.asarray(mocap_pos), np.asarray(mocap_quat)))[:k]
        rgba = packed.view(torch.uint8).reshape(self._shape(k))
        return rgba[..., [2, 1, 0]].contiguous()

    def close(self) -> None:
        self._state = None
        self.capacity = 0
