"""An offscreen camera on an episode env's own simulator.

:class:`FrameTap` wraps the env that an episode steps (inside the guidance wrapper) and
grabs one frame after the reset and after every env step, from robosuite's offscreen
render context attached to the env's :class:`MjSim`. Rendering only reads the
simulator state (``mjv_updateScene`` and ``mjr_render`` on the same ``MjData``), so the
episode's physics is the one without a camera; the replay check compares the records.

Frames go to an unlinked temporary file, not a list: two arms of a chain episode (up to
1800 steps each) would hold ~700 MB of 256 x 256 frames in memory.

robosuite picks its EGL context itself (``MUJOCO_GL=egl``; osmesa is not installed
here), so a process that renders needs no display.
"""

from __future__ import annotations

import tempfile
from typing import Any, Optional

import gymnasium as gym
import numpy as np

from ..envs.cameras import offscreen_context

#: The camera the policies' demos use (LIBERO's agentview) and the videos' frame size.
CAMERA = "agentview"
FRAME_SIZE = 256


def attach_renderer(sim: Any) -> Any:
    """robosuite's offscreen render context on ``sim`` (created once per simulator),
    without multisampling, shadows or reflections: on a software EGL (llvmpipe) they
    more than double the cost of a frame and show nothing the videos are for."""
    import mujoco

    if sim._render_context_offscreen is None:
        quality = sim.model._model.vis.quality
        samples, quality.offsamples = quality.offsamples, 0  # read when the GL context is made
        try:
            offscreen_context(sim)
        finally:
            quality.offsamples = samples
        ctx = sim._render_context_offscreen
        ctx.scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        ctx.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
    return sim._render_context_offscreen


class FrameTap(gym.Wrapper):
    """Records a frame after ``reset`` and after each ``step`` of ``env`` (a prigo suite
    or chain env), ``size`` x ``size`` RGB from ``camera``; :meth:`frame` reads one back."""

    def __init__(self, env: gym.Env, camera: str = CAMERA, size: int = FRAME_SIZE) -> None:
        super().__init__(env)
        self.sim = env.unwrapped.sim_env.sim
        attach_renderer(self.sim)
        self.camera, self.size = camera, size
        self.shape = (size, size, 3)
        self._file: Optional[Any] = None
        self.count = 0

    def reset(self, **kwargs: Any):
        out = self.env.reset(**kwargs)
        self._restart()
        self._grab()
        return out

    def step(self, action: Any):
        out = self.env.step(action)
        self._grab()
        return out

    def _restart(self) -> None:
        if self._file is not None:
            self._file.close()
        self._file = tempfile.TemporaryFile(prefix="prigo-frames-")
        self.count = 0

    def _grab(self) -> None:
        img = self.sim.render(width=self.size, height=self.size, camera_name=self.camera)
        # OpenGL's origin is the bottom row; flip to image order.
        self._file.write(np.ascontiguousarray(img[::-1]).tobytes())
        self.count += 1

    def frame(self, i: int) -> np.ndarray:
        """Frame ``i`` (0: after the reset), clamped to the last one (an arm that ended)."""
        i = min(max(i, 0), self.count - 1)
        n = int(np.prod(self.shape))
        self._file.seek(i * n)
        return np.frombuffer(self._file.read(n), dtype=np.uint8).reshape(self.shape)

    def close(self) -> None:
        """Drops the frames; the env itself belongs to the worker, which closes it."""
        if self._file is not None:
            self._file.close()
            self._file = None
