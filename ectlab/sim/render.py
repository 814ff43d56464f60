"""Offscreen RGB rendering with one OpenGL context per thread, shared by every model.

``mujoco.Renderer`` creates a GL context per instance. Under software EGL (Mesa llvmpipe,
the CPU-only machines this project runs on) that costs about 0.15 CPU-s per renderer, in
the first ``MjrContext`` a fresh context builds, and every ``render`` of a different
renderer switches the current context, which flushes it. The lockstep rollouts build an
env (and so a renderer) for every scene whose objects differ from the last one, so an RL
update of 512 episodes paid over a minute for contexts alone.

:class:`SharedContextRenderer` draws exactly what ``mujoco.Renderer`` draws for RGB
(``update_scene(data, camera)``, ``render()``, ``close()``; the same ``MjvScene``,
``MjvOption``, font scale and vertical flip) but makes its ``MjrContext`` in a context
kept for the thread: per model only the ``MjrContext`` (textures, offscreen buffer) is
built, about 2 ms. Each ``MjrContext`` has its own offscreen framebuffer, so ``render``
binds it before drawing. tests/test_sim.py checks the images against ``mujoco.Renderer``
byte for byte.
"""
from __future__ import annotations

import threading

import mujoco
import numpy as np

_local = threading.local()


def shared_gl_context():
    """The GL context of the calling thread (made on first use, kept until exit)."""
    ctx = getattr(_local, "context", None)
    if ctx is None:
        from mujoco.rendering.classic import gl_context
        if getattr(gl_context, "GLContext", None) is None:
            raise RuntimeError("no OpenGL backend for offscreen rendering: set MUJOCO_GL=egl")
        ctx = gl_context.GLContext(1, 1)     # EGL ignores the size; MjrContext owns the buffers
        _local.context = ctx
    return ctx


class SharedContextRenderer:
    """RGB frames of ``model`` at ``height`` x ``width`` pixels, in the thread's shared context."""

    def __init__(self, model: mujoco.MjModel, height: int, width: int, max_geom: int = 10000,
                 font_scale: mujoco.mjtFontScale = mujoco.mjtFontScale.mjFONTSCALE_150):
        g = model.vis.global_
        if width > g.offwidth or height > g.offheight:
            raise ValueError(f"image {width}x{height} px is larger than the model's offscreen buffer "
                             f"{g.offwidth}x{g.offheight} (visual/global offwidth, offheight)")
        self._model = model
        self._width, self._height = int(width), int(height)
        self._scene = mujoco.MjvScene(model=model, maxgeom=max_geom)
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._rect = mujoco.MjrRect(0, 0, self._width, self._height)
        self._gl = shared_gl_context()
        self._gl.make_current()
        self._con = mujoco.MjrContext(model, font_scale.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._con)

    def update_scene(self, data: mujoco.MjData, camera: int | str) -> None:
        """The scene of ``data`` seen from a model camera (name or id)."""
        cam = camera
        if isinstance(cam, str):
            cam = mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_CAMERA.value, cam)
            if cam == -1:
                raise ValueError(f'the camera "{camera}" does not exist')
        if not 0 <= cam < self._model.ncam:
            raise ValueError(f"camera id {cam} is out of range [0, {self._model.ncam})")
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = cam
        mujoco.mjv_updateScene(self._model, data, self._option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL.value, self._scene)

    def render(self) -> np.ndarray:
        """(H, W, 3) uint8, rows top to bottom (a new array)."""
        if self._con is None:
            raise RuntimeError("render called after close")
        self._gl.make_current()
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._con)
        buf = np.empty((self._height, self._width, 3), dtype=np.uint8)
        mujoco.mjr_render(self._rect, self._scene, self._con)
        mujoco.mjr_readPixels(buf, None, self._rect, self._con)
        return np.ascontiguousarray(buf[::-1])

    def close(self) -> None:
        """Free this model's ``MjrContext``; the shared GL context stays."""
        if self._con is not None:
            with self._gl.as_current():
                self._con.free()
            self._con = None

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass
