"""Native stepping: robosuite's control step (OSC_POSE arm, Panda gripper, 25 physics
substeps) run in the Rust core on the same MuJoCo instance, with robosuite keeping the
observables, the episode bookkeeping and everything after the physics.

robosuite 1.5.2's ``MujocoEnv.step`` (``lite_physics=True``) runs, per substep,
``mj_step1``, ``robot.control`` (the goal is set on the first substep), ``mj_step2`` and
``_update_observables``. The native step runs the first three in Rust
(:class:`prigo_harness._core.NativeStepper`). Observables sample the simulator only on
the substep where their sampling period comes due, so the substeps are cut into at most
a few native runs ending exactly there; ``_update_observables`` runs once at the end of
each run (where the sensors are read) and the substeps before it only advance the
observables' timers (:meth:`NativeStepping.advance_timers`): every observation equals the
one robosuite stepping would give.

After each step the controller objects get what robosuite would have left in them (the
OSC goal, the last torques, the gripper's ``current_action``), so ``reset`` and any
robosuite code reading them stay consistent. robosuite's proprioceptive history
buffers (``recent_qpos``, ``recent_ee_pose`` ...), which no observable of the suites
reads, are not filled.

A fatal MuJoCo error inside a native substep is caught in C around the MuJoCo call (the
core's ``stepping::mujoco``: MuJoCo's thread-local error handler, as its Python bindings
use it) and raised as :class:`SimulationError` with MuJoCo's message, the same as
robosuite stepping raises (:func:`~prigo_harness.envs.scene.mujoco_error`); the step is
then abandoned midway and :class:`~prigo_harness.envs.scene.SceneEnv` asks for a reset.

Example:
    >>> from prigo_harness.envs.spec import load_suite
    >>> from prigo_harness.envs.scene import SceneEnv
    >>> env = SceneEnv(load_suite("libero_goal").task(0).objects, stepping="native")
    >>> _ = env.reset()
    >>> obs, *_ = env.step(np.zeros(7))
    >>> env.stepping
    'native'
"""

from __future__ import annotations

from typing import Any, Optional

import numpy as np

from ..errors import ConfigError, SimulationError
from ..vocabulary import ENV_STEPPINGS



def check_stepping(stepping: str) -> str:
    """``stepping`` if it is one of :data:`~prigo_harness.vocabulary.ENV_STEPPINGS`, else a ConfigError naming them."""
    if stepping not in ENV_STEPPINGS:
        raise ConfigError(f"unknown stepping {stepping!r}; valid: {', '.join(ENV_STEPPINGS)}")
    return stepping


def unsupported_reason(env: Any) -> Optional[str]:
    """Why the native step cannot reproduce ``env``'s robosuite step, or None if it can."""
    from robosuite.controllers.composite.composite_controller import CompositeController
    from robosuite.controllers.parts.arm.osc import OperationalSpaceController
    from robosuite.controllers.parts.gripper.simple_grip import SimpleGripController
    from robosuite.models.grippers.panda_gripper import PandaGripper

    if not env.lite_physics:
        return "lite_physics=False (robosuite then calls mj_forward per substep)"
    if env.viewer is not None or env.has_renderer:
        return "an on-screen renderer is attached"
    if len(env.robots) != 1:
        return f"{len(env.robots)} robots (native stepping drives one arm)"
    robot = env.robots[0]
    if type(robot.composite_controller) is not CompositeController:
        return f"composite controller {type(robot.composite_controller).__name__} (only BASIC)"
    parts = robot.part_controllers
    if set(parts) != {"right", "right_gripper"} or not all(robot._enabled_parts.get(p) for p in parts):
        return f"controller parts {sorted(parts)} (only one arm and its gripper)"
    arm, grip = parts["right"], parts["right_gripper"]
    if type(arm) is not OperationalSpaceController:
        return f"arm controller {type(arm).__name__} (only OSC_POSE)"
    checks = {
        "7 arm joints": arm.joint_dim == 7,
        "delta input": arm.input_type == "delta",
        "base input frame": arm.input_ref_frame == "base",
        "fixed impedance": arm.impedance_mode == "fixed",
        "orientation control": arm.use_ori,
        "uncoupled position/orientation": arm.uncoupling,
        "no interpolators": arm.interpolator_pos is None and arm.interpolator_ori is None,
        "no position or orientation limits": arm.position_limits is None and arm.orientation_limits is None,
        "'achieved' goal update": arm._goal_update_mode == "achieved",
    }
    failed = [k for k, ok in checks.items() if not ok]
    if failed:
        return "OSC settings not supported natively: needs " + ", ".join(failed)
    if type(robot.gripper["right"]) is not PandaGripper or type(grip) is not SimpleGripController:
        return "gripper is not robosuite's PandaGripper with SimpleGripController"
    unit = lambda v: np.allclose(v, 1.0)  # noqa: E731
    if (grip.interpolator is not None or not grip.use_action_scaling or not unit(grip.input_max) or not unit(-grip.input_min)
            or not unit(grip.output_max) or not unit(-grip.output_min)):
        return "gripper controller with an interpolator or a non-unit action range"
    return None


def stepper_kwargs(env: Any) -> dict[str, Any]:
    """The keyword arguments of :class:`prigo_harness._core.NativeStepper` for ``env``'s
    robot: its indices in the model and its controllers' gains and ranges."""
    robot = env.robots[0]
    arm = robot.part_controllers["right"]
    m = env.sim.model
    floats = lambda v: [float(x) for x in v]  # noqa: E731
    ints = lambda v: [int(x) for x in v]  # noqa: E731
    return dict(
        qpos_index=ints(arm.qpos_index), qvel_index=ints(arm.qvel_index),
        arm_actuators=ints(robot._ref_actuators_indexes_dict["right"]),
        gripper_actuators=ints(robot._ref_actuators_indexes_dict["right_gripper"]),
        eef_site=int(m.site_name2id(arm.ref_name)),
        base_site=int(m.site_name2id(f"{arm.naming_prefix}{arm.part_name}_center")),
        kp=floats(arm.kp), kd=floats(arm.kd),
        input_min=floats(arm.input_min), input_max=floats(arm.input_max),
        output_min=floats(arm.output_min), output_max=floats(arm.output_max),
        nullspace_kp=10.0,  # control_utils.nullspace_torques' default joint_kp
        gripper_signs=[-1.0, 1.0], gripper_speed=float(robot.gripper["right"].speed),
    )


def _tick(t: float, sampled: bool, period: float, dt: float) -> tuple[float, bool, bool]:
    """One substep of ``Observable.update``'s timer arithmetic without a delay model (the
    same float operations): the new (time since the last sample, sampled) and whether the
    observable reads its sensor on this substep."""
    t += dt
    reads = False
    if not sampled and period >= t:
        reads = sampled = True
    if t >= period:
        reads = reads or not sampled
        t %= period
        sampled = False
    return t, sampled, reads


class NativeStepping:
    """The native control step of one robosuite env (see the module docstring).

    Args:
        env: a robosuite ``MujocoEnv`` that :func:`unsupported_reason` accepts.

    Raises:
        SimulationError: the env's configuration or MuJoCo build is not supported.
    """

    def __init__(self, env: Any) -> None:
        reason = unsupported_reason(env)
        if reason is not None:
            raise SimulationError(f"native stepping is not available: {reason}")
        from robosuite.utils.observables import NO_DELAY

        self.env = env
        self.no_delay = NO_DELAY
        self.substeps = int(env.control_timestep / env.model_timestep)
        self._bound: tuple[Any, Any] = (None, None)
        self.stepper: Any = None

    def _bind(self) -> Any:
        """The stepper for the env's current sim and controller (rebuilt if robosuite replaced either)."""
        from .. import _core

        env = self.env
        arm = env.robots[0].part_controllers["right"]
        data = env.sim.data._data
        # Compared by identity; holding them keeps a replaced pair from being reused.
        if self.stepper is None or self._bound[0] is not data or self._bound[1] is not arm:
            self.stepper = _core.NativeStepper(env.sim.model._model, data, **stepper_kwargs(env))
            self._bound = (data, arm)
        return self.stepper

    def segments(self) -> list[int]:
        """Substep counts of the native runs: each ends on a substep where some observable samples.

        Replays ``Observable.update``'s timer arithmetic (same float operations) without
        reading sensors; an observable with a delay model makes every substep its own run.
        """
        n, dt = self.substeps, self.env.model_timestep
        obs = [o for o in self.env._observables.values() if o._enabled]
        if any(o._delayer is not self.no_delay for o in obs):
            return [1] * n
        due: set[int] = set()
        for t, sampled, period in {(o._time_since_last_sample, o._sampled, o._sampling_timestep) for o in obs}:
            for i in range(n):
                t, sampled, reads = _tick(t, sampled, period, dt)
                if reads:
                    due.add(i)
        cuts = sorted(due | {n - 1})
        return [b - a for a, b in zip([-1] + cuts[:-1], cuts)]

    def advance_timers(self, k: int) -> None:
        """The observables' part of ``k`` substeps on which none of them samples (the
        substeps inside a segment): ``Observable.update``'s timer arithmetic alone, the
        same float operations, without reading a sensor. Robosuite would call every
        observable at each of them (25 calls per env step for one observation)."""
        if k <= 0:
            return
        dt = self.env.model_timestep
        # Observables in the same timer state end in the same state: the arithmetic runs
        # once per distinct state (usually one: every observable samples at the control
        # rate) instead of once per observable, on the same floats.
        groups: dict[tuple[float, bool, float], list[Any]] = {}
        for o in self.env._observables.values():
            if o._enabled:
                groups.setdefault((o._time_since_last_sample, o._sampled, o._sampling_timestep), []).append(o)
        for (t, sampled, period), members in groups.items():
            for _ in range(k):  # never a substep that reads: segments() ends a run there
                t, sampled, _ = _tick(t, sampled, period, dt)
            for o in members:
                o._time_since_last_sample, o._sampled = t, sampled

    def step(self, action: np.ndarray, observe: bool = True) -> tuple[Optional[dict[str, Any]], float, bool, dict[str, Any]]:
        """``MujocoEnv.step`` with the physics and control loop run natively.

        ``observe=False`` (a look-ahead that reads the simulator, never an observation)
        runs the substeps in one native run and neither updates the observables nor
        builds the observation (None): the physics is the same, the observables' timers
        stand still.

        Raises:
            SimulationError: MuJoCo failed in a substep (the env is then mid-step).
        """
        env = self.env
        if env.done:
            raise ValueError("executing action in terminated episode")
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (env.action_dim,):
            raise ValueError(f"environment got invalid action dimension -- expected {env.action_dim}, got {action.shape}")
        env.timestep += 1
        robot = env.robots[0]
        arm, gripper = robot.part_controllers["right"], robot.gripper["right"]
        stepper = self._bind()
        # current_action starts as zeros(dof=1) and becomes per finger after the first command.
        fingers = np.broadcast_to(np.asarray(gripper.current_action, dtype=np.float64), (2,))
        # After a reset robosuite's controller skips its first update and computes the
        # first substep from the state it cached then; hand that state over.
        cached = None if arm.new_update else np.concatenate([
            np.ravel(v) for v in (arm.ref_pos, arm.ref_ori_mat, arm.ref_pos_vel, arm.ref_ori_vel, arm.J_pos, arm.J_ori,
                                  arm.mass_matrix, arm.joint_pos, arm.joint_vel)
        ]).tolist()
        stepper.set_action(action.tolist(), [float(v) for v in arm.initial_joint], fingers.tolist(), cached)
        if not observe:
            stepper.substeps(self.substeps)
        else:
            for k in self.segments():
                stepper.substeps(k)
                self.advance_timers(k - 1)
                env._update_observables()
        arm.goal_pos, arm.goal_ori = stepper.goal()
        arm.torques = stepper.torques()
        arm.new_update = True
        gripper.current_action = stepper.gripper_action()
        env.cur_time += env.control_timestep
        reward, done, info = env._post_action(action)
        return (env._get_observations() if observe else None), reward, done, info
