"""The Gymnasium environment of one task of a LIBERO-style suite.

Observation (a :class:`gymnasium.spaces.Dict`, all float64):

- ``robot0_eef_pos`` (3): end-effector position (m, world frame);
- ``robot0_eef_quat`` (4): end-effector orientation, quaternion x, y, z, w;
- ``robot0_gripper_qpos`` (2): the two finger joint positions (m);
- ``robot0_joint_pos`` (7): arm joint angles (rad);
- ``object_state`` (N): per free object position (3) and quaternion xyzw (4), then each
  fixture's joint value (drawer/slider m, knob rad, button m); the names are in
  :attr:`SuiteEnv.object_state_keys`; the same layout in both variants;
- ``distractor_state`` (7 per distractor) only in the ``shifted`` variant: its distractors'
  position and quaternion (:attr:`SuiteEnv.distractor_state_keys`);
- ``agentview_image`` (H x W x 3 uint8) only when ``render=True``.

Action: 7-D, LIBERO's OSC_POSE delta (dx, dy, dz, droll, dpitch, dyaw) in [-1, 1]
(scaled to 5 cm and 0.5 rad by the controller) and the gripper (-1 open, +1 close),
at 20 Hz. Values outside [-1, 1] are clipped by the controller as in LIBERO; a wrong
shape raises :class:`~prigo_harness.errors.ShapeError` and NaN/inf raises
:class:`~prigo_harness.errors.NonFiniteError` before anything reaches MuJoCo.

Episodes terminate on success and truncate at the suite's step budget.

A MuJoCo error during a step (with either stepping) and physics that diverged raise
:class:`~prigo_harness.errors.SimulationError`; the env then refuses to step until
reset. MuJoCo's warnings of the episode (contacts or constraints dropped, bad
accelerations...) appear in ``info["mujoco_warnings"]`` (``mjWARN_...`` name -> count)
once there is one.

Example:
    >>> from prigo_harness import envs
    >>> env = envs.make("libero_goal", task="open_the_top_drawer_of_the_cabinet")
    >>> obs, info = env.reset(seed=0, options={"init_state": 3})
    >>> info["is_success"], info["step_budget"], env.observation_space.contains(obs)
    (False, 300, True)
    >>> type(env.unwrapped).__name__, len(env.unwrapped.object_state_keys) == obs["object_state"].shape[0]
    ('SuiteEnv', True)
    >>> env.close()
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import numpy as np
from gymnasium import spaces

from ..errors import SimulationError
from . import predicates as P
from .init_states import Footprint, InitState, check_variant, sample_init_state
from .scene import TABLE_TOP, SceneEnv
from .task_env import TaskEnv

ACTION_DIM = 7
PROPRIO = {"robot0_eef_pos": 3, "robot0_eef_quat": 4, "robot0_gripper_qpos": 2, "robot0_joint_pos": 7}


class SuiteEnv(TaskEnv[dict[str, np.ndarray]]):
    """One task of a suite on a robosuite Panda (see the module docstring for spaces).

    Args:
        suite: suite name (``suites/<suite>.toml``).
        task: task index or name.
        variant: ``"nominal"`` or ``"shifted"`` (wider placement, distractors, observation noise).
        render: add ``agentview_image`` observations (needs MUJOCO_GL=egl or osmesa).
        step_budget: override the suite's budget (``None`` keeps LIBERO's).
        stepping: ``"native"`` (the control step in the Rust core, equal to robosuite's to
            ~1e-15), ``"robosuite"`` (robosuite's Python controller) or ``"auto"``
            (native where supported); see :mod:`~prigo_harness.envs.native_stepping`.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}
    action_dim = ACTION_DIM

    def _setup(self, render: bool, stepping: str) -> None:
        variant = self.variant
        self.variant_id = check_variant(variant)
        self.render_mode = "rgb_array" if render else None
        shifted = variant == "shifted"
        objects = self.task_spec.objects + (self.suite.shifted.distractors if shifted else ())
        self.obs_noise = self.suite.shifted.obs_noise if shifted else 0.0
        self.region_grow = self.suite.shifted.region_grow if shifted else 0.0
        self.scene_specs = objects
        self.sim_env = SceneEnv(objects, render=render, stepping=stepping)
        self.stepping = self.sim_env.stepping
        P.validate(self.success_predicates(), [o.name for o in objects])
        self.footprints = {
            n: Footprint(radius=float(o.horizontal_radius), origin_z=-self.sim_env.bottoms[n] + 0.001)
            for n, o in self.sim_env.mj_objects.items()
            if self.sim_env.kinds[n].free
        }
        # A policy sees the task's objects in the layout it was trained on, in both variants:
        # the distractors' poses go to their own key, not into the middle of object_state
        # (the free objects come before the fixtures' joints there).
        keys = self.sim_env.object_state_keys()
        names = {o.name for o in self.suite.shifted.distractors} if shifted else set()
        mine = [owner in names for owner in self.sim_env.object_state_owners()]
        self._task_idx = np.array([i for i, d in enumerate(mine) if not d], dtype=np.int64)
        self._distractor_idx = np.array([i for i, d in enumerate(mine) if d], dtype=np.int64)
        self.object_state_keys = [keys[i] for i in self._task_idx]
        self.distractor_state_keys = [keys[i] for i in self._distractor_idx]
        box = lambda n: spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)  # noqa: E731
        obs_spaces: dict[str, spaces.Space] = {k: box(n) for k, n in PROPRIO.items()}
        obs_spaces["object_state"] = box(len(self.object_state_keys))
        if self.distractor_state_keys:
            obs_spaces["distractor_state"] = box(len(self.distractor_state_keys))
        if render:
            size = self.sim_env.camera_heights[0]
            obs_spaces["agentview_image"] = spaces.Box(0, 255, shape=(size, size, 3), dtype=np.uint8)
        self.observation_space = spaces.Dict(obs_spaces)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(ACTION_DIM,), dtype=np.float32)
        self.latches = P.Latches()
        self.start = P.snapshot(self.sim_env, self.latches)
        self._last_obs: dict[str, np.ndarray] = {}

    # ------------------------------------------------------------ hooks
    def success_predicates(self) -> tuple[tuple[Any, ...], ...]:
        """The conjunction that defines success of the current task."""
        return self.task_spec.success

    def plan(self) -> tuple[tuple[Any, ...], ...]:
        """The expert plan (skills) of the current task."""
        return self.task_spec.plan

    def toggles_light(self) -> bool:
        """Whether a button press toggles the (chain scene's) light."""
        return False

    def extra_info(self) -> dict[str, Any]:
        """Additional ``info`` entries of subclasses."""
        return {}

    # ------------------------------------------------------------ init states
    def init_state(self, index: int) -> InitState:
        """Initial state ``index`` of this task and variant (exactly reproducible); the
        calibration states follow the evaluation ones (``SuiteSpec.total_init_states``),
        the training states start at ``TRAINING_INIT_START`` (``SuiteSpec.check_init_state``)."""
        i = self.suite.check_init_state(index)
        seed = (self.suite.seed, self.task_spec.index, self.variant_id, i)
        return sample_init_state(self.scene_specs, self.footprints, TABLE_TOP, seed, grow=self.region_grow)

    # ------------------------------------------------------------ gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Resets to init state ``options["init_state"]`` (default: drawn from the seeded RNG)."""
        super().reset(seed=seed)
        index = self.reset_index(options)
        self.sim_env.init_state = self.init_state(index)
        self.init_index = index
        raw = self.sim_env.reset()
        self.latches = P.Latches(light=False)
        self.on_reset()
        self.start = P.snapshot(self.sim_env, self.latches)
        self.steps = 0
        obs = self._observe(raw)
        return obs, self._info(False)

    def on_reset(self) -> None:
        """Subclass hook run after the physics reset, before the start snapshot."""

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], SupportsFloat, bool, bool, dict[str, Any]]:
        """Applies one 20 Hz action; reward 1 on success (which terminates), else 0.

        Raises:
            SimulationError: MuJoCo failed (its message; both steppings raise the same),
                the physics diverged, or an earlier step failed and there was no reset since.
        """
        a = self.validate_action(action)
        raw, _, _, _ = self.sim_env.step(a)
        if not np.all(np.isfinite(self.sim_env.sim.data.qpos)):
            msg = "the physics diverged (non-finite joint positions)"
            self.sim_env.mark_broken(msg)
            raise SimulationError(msg)
        self.steps += 1
        P.update_latches(self.sim_env, self.latches, self.toggles_light())
        success = self.evaluate()
        obs = self._observe(raw)
        truncated = self.steps >= self.step_budget and not success
        return obs, float(success), bool(success), bool(truncated), self._info(success)

    def evaluate(self) -> bool:
        """Whether the task is achieved now (subclasses may keep progress across calls)."""
        return P.holds(self.success_predicates(), self.sim_env, self.start, self.latches)

    def render(self) -> np.ndarray | None:
        """The last ``agentview_image`` (rgb_array mode only)."""
        if self.render_mode is None:
            return None
        return self._last_obs["agentview_image"]

    def close(self) -> None:
        """Releases the simulator."""
        self.sim_env.close()

    # ------------------------------------------------------------ helpers
    def _observe(self, raw: dict[str, Any]) -> dict[str, np.ndarray]:
        obs = {k: np.asarray(raw[k], dtype=np.float64).copy() for k in PROPRIO}
        state = self.sim_env.object_state()
        if self.obs_noise > 0:
            state = state + self.np_random.normal(0.0, self.obs_noise, size=state.shape)
        obs["object_state"] = state[self._task_idx]
        if len(self._distractor_idx):
            obs["distractor_state"] = state[self._distractor_idx]
        if self.render_mode is not None:
            # robosuite renders with OpenGL's origin at the bottom; flip to image convention.
            obs["agentview_image"] = np.ascontiguousarray(raw["agentview_image"][::-1])
        self._last_obs = obs
        return obs

    def _info(self, success: bool) -> dict[str, Any]:
        info = self.base_info(success)
        info["light_on"] = self.latches.light
        warnings = self.sim_env.mujoco_warnings()
        if warnings:
            info["mujoco_warnings"] = warnings
        info.update(self.extra_info())
        return info
