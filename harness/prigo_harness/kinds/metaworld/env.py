"""The Gymnasium environment of one task of a Meta-World suite (``metaworld_mt10``,
``metaworld_mt50``): Meta-World's own env, scene, physics and success signal, behind
the same interface, errors and info keys as the LIBERO-style suites.

Observation: Meta-World's flat (39,) float64 vector (its own ``observation_space``):
hand xyz (3), finger opening in [0, 1] (1), two objects' position + quaternion (14,
zero-padded), the previous frame's 18 values, and the goal xyz (3; MT benchmarks show
the goal). Meta-World's scripted policies and any Meta-World-trained policy read it as is.

Action: 4-D, ``(dx, dy, dz, effort)`` in [-1, 1]: the mocap moves by 1/100 m per unit
(Meta-World clips the delta), the gripper effort +1 closes (the core's layout preset
``metaworld``: no rotation, ``close_positive``, forward = +y). A wrong shape raises
:class:`~prigo_harness.errors.ShapeError`, NaN/inf :class:`~prigo_harness.errors.NonFiniteError`,
before anything reaches MuJoCo.

Episodes: ``reset(options={"init_state": i})`` freezes variation ``i`` of the task (see
:mod:`~prigo_harness.kinds.metaworld.tasks`; Meta-World ignores the reset seed, which
only draws ``i`` when no init state is given). Success is Meta-World's own
``info["success"]``; it terminates the episode (reward 1, as in the other suites;
Meta-World's shaped reward is ``info["metaworld_reward"]``). Episodes truncate at the
step budget, at most Meta-World's ``max_path_length`` (500); a step past the end
raises :class:`~prigo_harness.errors.ConfigError` instead of Meta-World's ValueError.

Example:
    >>> import numpy as np
    >>> from prigo_harness import envs
    >>> env = envs.make("metaworld_mt10", task="reach-v3")
    >>> obs, info = env.reset(seed=0, options={"init_state": 3})
    >>> obs.shape, info["task"], info["step_budget"], info["is_success"], env.unwrapped.stepping
    ((39,), 'reach-v3', 500, False, 'metaworld')
    >>> obs, reward, terminated, truncated, info = env.step(np.zeros(4))
    >>> reward, terminated, truncated, sorted(info["metaworld"])[:3]
    (0.0, False, False, ['grasp_reward', 'grasp_success', 'in_place_reward'])
    >>> env.close()
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import mujoco
import numpy as np

from ...envs.init_states import check_variant
from ...envs.task_env import TaskEnv
from ...errors import ConfigError, SimulationError
from ...vocabulary import DEFAULT_STEPPING
from .tasks import metaworld_task, variation

ACTION_DIM = 4
#: Meta-World's env classes step their own MuJoCo (mocap welds, no controller to port).
STEPPING = "metaworld"
#: Index of the finger opening in the observation (0 closed, 1 open).
OPENING = 3


def observed_width(obs: np.ndarray) -> float:
    """The gripper width the core's ``close_positive`` convention speaks of, read from an
    observation: Meta-World's finger opening, 1 open (effort -1) and 0 closed on nothing
    (effort +1)."""
    return float(obs[OPENING])


def copy_physics(src: Any, dst: Any) -> None:
    """``dst``'s MuJoCo data and episode bookkeeping set to ``src``'s (the raw Meta-World
    envs of one task variation): a scratch copy that steps on as the original would."""
    mujoco.mj_copyData(dst.data, dst.model, src.data)
    dst.curr_path_length = src.curr_path_length
    dst._prev_obs = np.array(src._prev_obs)
    dst._last_stable_obs = None if src._last_stable_obs is None else np.array(src._last_stable_obs)


class MetaWorldEnv(TaskEnv[np.ndarray]):
    """One task of a Meta-World suite (see the module docstring for spaces and episodes).

    Args:
        suite: ``metaworld_mt10`` or ``metaworld_mt50`` (``suites/<suite>.toml``).
        task: task index or Meta-World env name (``pick-place-v3``).
        variant: only ``"nominal"`` (Meta-World has no shifted scenes).
        render: not supported (state observations only).
        step_budget: override the suite's budget, at most ``max_path_length`` (500).
        stepping: ``"auto"`` or the default; Meta-World steps its own physics
            (``robosuite`` stepping does not apply and is refused).
    """

    metadata = {"render_modes": []}
    action_dim = ACTION_DIM
    #: The core's layout preset of this env's actions (the guidance wrapper reads it).
    action_layout = "metaworld"

    def _setup(self, render: bool, stepping: str) -> None:
        from metaworld.env_dict import ALL_V3_ENVIRONMENTS

        if self.suite.benchmark is None:
            raise ConfigError(f"{self.suite.name} is not a Meta-World suite")
        if check_variant(self.variant) != 0:
            raise ConfigError(f"Meta-World suites have only the nominal variant, got {self.variant!r}")
        if render:
            raise ConfigError("Meta-World suites run with state observations only (render=False)")
        if stepping not in ("auto", DEFAULT_STEPPING):
            raise ConfigError(f"Meta-World steps its own physics; stepping {stepping!r} does not apply (use 'auto')")
        self.stepping, self.render_mode = STEPPING, None
        self.raw = ALL_V3_ENVIRONMENTS[self.task_spec.name]()
        #: A second env of the task that draws training variations (:meth:`init_state`).
        self._scratch: Any = None
        limit = int(self.raw.max_path_length)
        if not 1 <= self.step_budget <= limit:
            raise ConfigError(f"step_budget must be in 1..{limit} (Meta-World's max_path_length), got {self.step_budget}")
        self._set_variation(0)
        # After set_task: with the goal visible (MT benchmarks) its bounds are the goal space.
        self.observation_space = self.raw.sawyer_observation_space
        self.action_space = self.raw.action_space
        #: Why the env cannot step now (None while an episode runs).
        self._stopped: str | None = "has not started"
        #: The variation Meta-World's env was last reset to (its task attributes are set then).
        self._reset_to: int | None = None

    def _set_variation(self, index: int) -> None:
        self.raw.set_task(metaworld_task(self.task_spec.name, self.init_state(index)))
        self.init_index = index

    # ------------------------------------------------------------ hooks shared with SuiteEnv
    def init_state(self, index: int) -> np.ndarray:
        """Variation ``index`` of this task: Meta-World's ``rand_vec`` (exactly reproducible).
        Training variations (from ``TRAINING_INIT_START``: demos, DAgger) are not the
        benchmark's: drawn as Meta-World draws its 50 (``metaworld._make_tasks``), by the
        task's own reset with its rejection rules, from a scratch env seeded with
        ``default_rng([suite seed, task, index])``. A vector drawn uniformly from the reset
        space alone can break a rule that the reset then retries forever on a fixed
        vector (``reach-v3``: goal and object at least 0.15 apart)."""
        index = self.suite.check_init_state(index)
        if self.suite.role_of(index) != "training":
            return variation(self.suite.name, self.task_spec.name, index)
        if self._scratch is None:
            from metaworld.env_dict import ALL_V3_ENVIRONMENTS

            self._scratch = ALL_V3_ENVIRONMENTS[self.task_spec.name]()
        env = self._scratch
        env._freeze_rand_vec, env._set_task_called, env.seeded_rand_vec = False, True, True
        seed = int(np.random.default_rng([self.suite.seed, self.task_spec.index, index]).integers(2**31))
        env.seed(seed)  # Meta-World's reset ignores its seed argument
        env.reset()  # draws the vector from env.np_random, rejection rules and all
        return np.array(env._last_rand_vec, dtype=np.float64)

    # ------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Resets to variation ``options["init_state"]`` (default: drawn from the seeded RNG)."""
        super().reset(seed=seed)
        index = self.reset_index(options)
        if index != self.init_index:
            self._set_variation(index)
        obs, _ = self.raw.reset()
        self.steps, self._stopped, self._reset_to = 0, None, index
        return obs, self._info(False, {})

    def step(self, action: np.ndarray) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Applies one action; reward 1 on Meta-World's success (which terminates), else 0.

        Raises:
            ConfigError: no reset yet, or the episode already ended (success, step budget).
            SimulationError: the physics diverged (non-finite joint positions).
        """
        a = self.validate_action(action)
        if self._stopped is not None:
            raise ConfigError(f"the episode {self._stopped}; call reset()")
        obs, shaped, _, _, raw_info = self.raw.step(a)
        if not np.all(np.isfinite(self.raw.data.qpos)):
            self._stopped = "diverged"
            raise SimulationError("the physics diverged (non-finite joint positions)")
        self.steps += 1
        success = bool(raw_info.get("success", 0.0))
        truncated = self.steps >= self.step_budget and not success
        if success:
            self._stopped = "ended on success"
        elif truncated:
            # Meta-World raises on a step past max_path_length; ours refuses any step past the budget.
            self._stopped = f"ended at its step budget {self.step_budget}"
        info = self._info(success, raw_info)
        info["metaworld_reward"] = float(shaped)
        return obs, float(success), success, truncated, info

    def close(self) -> None:
        """Releases the simulator (and the scratch env of training variations)."""
        self.raw.close()
        if self._scratch is not None:
            self._scratch.close()

    # ------------------------------------------------------------ state copies (oracle, demos)
    def sim_state(self) -> np.ndarray:
        """MuJoCo's (time, qpos, qvel, mocap_pos, mocap_quat) now."""
        d = self.raw.data
        return np.concatenate([[d.time], d.qpos, d.qvel, d.mocap_pos.ravel(), d.mocap_quat.ravel()])

    def copy_state_from(self, other: "MetaWorldEnv") -> None:
        """This env's physics and episode progress set to ``other``'s (same suite, task
        and init state), so it steps on as ``other`` would; ``other`` is not touched."""
        if (other.suite.name, other.task_spec.index) != (self.suite.name, self.task_spec.index):
            raise ConfigError("a state copy needs an env of the same suite and task")
        if self._reset_to != other.init_index:
            # Meta-World sets the variation's goal and object attributes at reset.
            if other.init_index != self.init_index:
                self._set_variation(other.init_index)
            self.raw.reset()
            self._reset_to = other.init_index
        copy_physics(other.raw, self.raw)
        self.steps, self._stopped = other.steps, other._stopped

    # ------------------------------------------------------------ helpers
    def _info(self, success: bool, raw_info: dict[str, Any]) -> dict[str, Any]:
        info = self.base_info(success)
        info["metaworld"] = {k: float(v) for k, v in raw_info.items()}
        return info
