"""Offscreen MuJoCo rendering of several cameras into one framebuffer with a single read-back.

Measured on the 2-core CPU machines (docs/BENCHMARKS.md): shadows make Mesa's llvmpipe ~15x slower and
multisampling costs more again, while each ``mjr_render`` call has a fixed cost and the read-back a fixed cost
too. So: shadows, reflections and skybox off, no multisampling, the views of one step tiled side by side in one
framebuffer and read back with one ``mjr_readPixels``.
"""

from __future__ import annotations

import os
import threading

import mujoco
import numpy as np

# MUJOCO_GL (EGL offscreen by default) is set in pipeline/__init__.py, which runs before this module.

# How finely MuJoCo's GL renderer tessellates geoms: a cylinder is numslices x numstacks quads, each box face
# numquads x numquads (MuJoCo's defaults: 28, 16, 4). At 64 px on llvmpipe these triangles, not the pixels, set
# a panorama's cost (docs/BENCHMARKS.md, "ImageNav: renderers"); "low" draws far fewer for nearly the same
# image. Warp's ray caster intersects the exact shapes and ignores this.
GEOM_DETAIL = {"full": "", "low": ' numslices="8" numstacks="4" numquads="1"'}


def visual_xml(geom_detail: str = "full") -> str:
    """The <quality> element for a geom detail level (``GEOM_DETAIL``)."""
    if geom_detail not in GEOM_DETAIL:
        raise ValueError(f"geom_detail={geom_detail!r} is not one of {list(GEOM_DETAIL)}")
    return f'<quality offsamples="0" shadowsize="0"{GEOM_DETAIL[geom_detail]}/>'


# Visual settings every navpipe scene uses (no multisampling, no shadow map): add to the model's <visual> block.
FAST_VISUAL_XML = visual_xml()


# One OpenGL context per process and thread, keyed by (pid, thread) so that a forked child makes its own, and so
# that a thread rendering beside the main one (the trainer's collection ahead, overlap: true) has its own: an EGL
# context is current in one thread at a time.
_GL: dict[tuple[int, int], object] = {}


def shared_gl_context():
    """This thread's GL context, made current. Creating one costs ~50 ms, the first MjrContext ~100 ms more
    (shader compilation); later MjrContexts for other models cost ~6 ms, so envs that switch scenes share it."""
    from mujoco.gl_context import GLContext

    key = (os.getpid(), threading.get_ident())
    if key not in _GL:
        _GL[key] = GLContext(64, 64)  # offscreen rendering goes to MuJoCo's own framebuffer, not this surface
    _GL[key].make_current()
    return _GL[key]


class MultiCameraRenderer:
    """Renders a fixed list of model cameras at one resolution: ``render(data) -> (n_cams, H, W, 3) uint8``.

    GL state is created lazily on the first render, so an env holding this object can be built, pickled into a
    vector-env worker or forked before any OpenGL state exists.
    """

    def __init__(self, model: mujoco.MjModel, camera_ids: list[int], width: int, height: int):
        if width <= 0 or height <= 0:
            raise ValueError(f"render size must be positive, got {width}x{height}")
        self.model = model
        self.camera_ids = list(camera_ids)
        self.width, self.height = int(width), int(height)
        self._con: mujoco.MjrContext | None = None
        self._buffer = np.empty((self.height, self.width * len(self.camera_ids), 3), np.uint8)

    def _setup(self) -> None:
        total_w = self.width * len(self.camera_ids)
        # The offscreen buffer must hold the tiled views; the model's <global offwidth/offheight> sets its size.
        self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, total_w)
        self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, self.height)
        shared_gl_context()
        self._con = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._scene = mujoco.MjvScene(self.model, maxgeom=self.model.ngeom + 16)
        for flag in (
            mujoco.mjtRndFlag.mjRND_SHADOW,
            mujoco.mjtRndFlag.mjRND_REFLECTION,
            mujoco.mjtRndFlag.mjRND_SKYBOX,
        ):
            self._scene.flags[flag] = 0
        self._option = mujoco.MjvOption()
        self._perturb = mujoco.MjvPerturb()
        self._cameras = []
        for cam_id in self.camera_ids:
            cam = mujoco.MjvCamera()
            cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = cam_id
            self._cameras.append(cam)
        self._viewports = [
            mujoco.MjrRect(i * self.width, 0, self.width, self.height) for i in range(len(self._cameras))
        ]
        self._full = mujoco.MjrRect(0, 0, total_w, self.height)

    def render(self, data: mujoco.MjData, out: np.ndarray | None = None) -> np.ndarray:
        """Render every camera at the poses in ``data`` (kinematics must be current)."""
        if self._con is None:
            self._setup()
        else:
            shared_gl_context()
            # Renderers share the GL context: bind our own framebuffer, another renderer may have bound its.
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        mujoco.mjv_updateScene(
            self.model,
            data,
            self._option,
            self._perturb,
            self._cameras[0],
            mujoco.mjtCatBit.mjCAT_ALL,
            self._scene,
        )
        scene = self._scene
        headlight = scene.lights[0] if scene.nlight and scene.lights[0].headlight else None
        for cam, viewport in zip(self._cameras, self._viewports, strict=True):
            mujoco.mjv_updateCamera(self.model, data, cam, scene)
            if headlight is not None:  # mjv_updateScene aimed the headlight along the first camera only
                headlight.pos[:] = scene.camera[0].pos
                headlight.dir[:] = scene.camera[0].forward
            mujoco.mjr_render(viewport, scene, self._con)
        mujoco.mjr_readPixels(self._buffer, None, self._full, self._con)
        n = len(self._cameras)
        # OpenGL rows run bottom-up; split the strip into views and flip each upright.
        views = self._buffer[::-1].reshape(self.height, n, self.width, 3).transpose(1, 0, 2, 3)
        if out is None:
            return np.ascontiguousarray(views)
        out[...] = views
        return out

    def close(self) -> None:
        if self._con is not None:
            shared_gl_context()
            self._con.free()
            self._con = None

    def __del__(self) -> None:
        # At interpreter shutdown GL, and even module globals such as contextlib, may already be gone.
        try:  # noqa: SIM105
            self.close()
        except Exception:  # noqa: BLE001
            pass
