"""Camera observations: LIBERO's two views rendered offscreen into each observation.

:class:`CameraObservations` wraps a LIBERO-style or chain env (``envs.make(...,
cameras=("agentview", "wrist"), image_size=128)``, ``run --cameras agentview,wrist``)
and adds, after every reset and step, one image per camera under robosuite's own
observation name: ``agentview_image`` (LIBERO's agentview) and
``robot0_eye_in_hand_image`` (the wrist camera).

The convention is LeRobot's LIBERO env's, which hands robosuite's camera observations
on unchanged (``lerobot/envs/libero.py``: ``pixels["image"]`` and ``pixels["image2"]``):
H x W x 3, ``uint8``, RGB, channels last, and rows in OpenGL order (robosuite's default
``IMAGE_CONVENTION = "opengl"``: the first row is the bottom of the view). LeRobot's
``LiberoProcessorStep`` then turns them by 180 degrees and its
``preprocess_observation`` makes them float CHW in [0, 1]; a policy trained through
LeRobot on LIBERO sees exactly these arrays. They are rendered as robosuite renders its
camera observations (its offscreen context, shadows and multisampling as it sets them),
so they equal ``use_camera_obs=True``'s own (tested). A state-only env renders nothing.

Example:
    >>> from prigo_harness import envs
    >>> env = envs.make("libero_goal", task=0, cameras=("agentview", "wrist"), image_size=32, step_budget=2)
    >>> obs, _ = env.reset(seed=0, options={"init_state": 0})
    >>> obs["agentview_image"].shape, obs["robot0_eye_in_hand_image"].dtype, env.observation_space["agentview_image"].shape
    ((32, 32, 3), dtype('uint8'), (32, 32, 3))
    >>> env.close()
"""

from __future__ import annotations

from typing import Any, Dict, Optional, Sequence, Tuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ..errors import ConfigError, SimulationError
from ..suite_kinds import kind_of
from ..vocabulary import CAMERAS, camera_key as observation_key

#: Image sizes a run may ask for (square, pixels).
IMAGE_SIZES = (16, 512)
DEFAULT_IMAGE_SIZE = 128
#: The image convention, written into the manifest beside the cameras.
CONVENTION = "HWC uint8 RGB, rows in OpenGL order (bottom first), as robosuite's camera observations and LeRobot's LiberoEnv"


def check_cameras(cameras: Sequence[str], image_size: int, suite: Optional[str] = None) -> Tuple[str, ...]:
    """The cameras as a tuple, each once; a ConfigError for an unknown name, a size
    outside :data:`IMAGE_SIZES`, or (with ``suite``) a camera that suite's kind lacks."""
    bad = [c for c in cameras if c not in CAMERAS]
    if bad:
        raise ConfigError(f"unknown camera(s) {bad}; valid: {', '.join(CAMERAS)}")
    if len(set(cameras)) != len(cameras):
        raise ConfigError(f"cameras named twice: {list(cameras)}")
    lo, hi = IMAGE_SIZES
    if not isinstance(image_size, int) or isinstance(image_size, bool) or not lo <= image_size <= hi:
        raise ConfigError(f"image_size must be an integer in {lo}..{hi} pixels, got {image_size!r}")
    if suite is not None:
        own = kind_of(suite).cameras
        if not set(cameras) <= set(own):
            raise ConfigError(f"{suite} renders no camera {sorted(set(cameras) - set(own))} (its cameras: {', '.join(own) or 'none'})")
    return tuple(cameras)


def offscreen_context(sim: Any) -> Any:
    """robosuite's offscreen render context on ``sim``, made as robosuite makes it for its
    camera observations (once per simulator); a SimulationError when no GL can be had."""
    if sim._render_context_offscreen is None:
        from robosuite.utils.binding_utils import MjRenderContextOffscreen

        try:
            sim.add_render_context(MjRenderContextOffscreen(sim, device_id=-1))
        except Exception as e:  # no EGL or OSMesa: a clear error, not a crash later
            raise SimulationError(f"cannot create an offscreen renderer (MUJOCO_GL=egl or osmesa): {type(e).__name__}: {e}") from e
    return sim._render_context_offscreen


class CameraObservations(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Adds each camera's image to the observations of ``env`` (a LIBERO-style suite or
    chain env made by :func:`prigo_harness.envs.make`).

    Args:
        env: the env; its unwrapped form holds robosuite's ``sim_env``.
        cameras: harness camera names (:data:`CAMERAS`).
        image_size: height and width of every image.
    """

    def __init__(self, env: gym.Env, cameras: Sequence[str], image_size: int = DEFAULT_IMAGE_SIZE) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, cameras=tuple(cameras), image_size=image_size)
        gym.ObservationWrapper.__init__(self, env)
        self.cameras = check_cameras(cameras, image_size)
        self.image_size = int(image_size)
        sim_env = getattr(env.unwrapped, "sim_env", None)
        if sim_env is None or not hasattr(sim_env, "sim"):
            raise ConfigError(f"{type(env.unwrapped).__name__} has no robosuite simulator to render cameras from")
        self.sim = sim_env.sim
        names = {self.sim.model.camera_id2name(i) for i in range(self.sim.model.ncam)}
        missing = [c for c in self.cameras if CAMERAS[c] not in names]
        if missing:
            raise ConfigError(f"the scene has no camera {[CAMERAS[c] for c in missing]}")
        offscreen_context(self.sim)
        shape = (self.image_size, self.image_size, 3)
        self.observation_space = spaces.Dict({
            **env.observation_space.spaces,
            **{observation_key(c): spaces.Box(0, 255, shape=shape, dtype=np.uint8) for c in self.cameras},
        })

    def images(self) -> Dict[str, np.ndarray]:
        """Each camera's image of the simulator's current state, by observation key."""
        # robosuite's camera observable with its default "opengl" convention: unflipped.
        return {observation_key(c): self.sim.render(camera_name=CAMERAS[c], width=self.image_size, height=self.image_size)
                for c in self.cameras}

    def observation(self, observation: Dict[str, Any]) -> Dict[str, Any]:
        return {**observation, **self.images()}
