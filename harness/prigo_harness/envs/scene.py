"""The robosuite environment behind every suite: a Panda at a table with a task's objects.

:class:`SceneEnv` is a :class:`~robosuite.environments.manipulation.manipulation_env.ManipulationEnv`
built like robosuite's ``Lift``: a :class:`~robosuite.models.arenas.TableArena`, the robot
mounted at the table's edge, and a :class:`~robosuite.models.tasks.ManipulationTask`
merging the objects. Instead of robosuite's random placement samplers it applies an
explicit :class:`~prigo_harness.envs.init_states.InitState` on every reset, so an init
state index fixes the whole initial configuration.

Object state is read directly from MuJoCo's arrays (no per-object observables), which
keeps the step cost close to ``Lift``'s.

MuJoCo's failures are the episode's, whichever stepping runs the physics: a fatal MuJoCo
error (``mju_error``, e.g. its stack overflowing) raises :class:`SimulationError` with
MuJoCo's message (:func:`mujoco_error`) and leaves the env needing a reset; MuJoCo's
warnings (contacts or constraints dropped, bad accelerations...) are counted per
episode (:meth:`SceneEnv.mujoco_warnings`).

Example:
    >>> from prigo_harness.envs.spec import load_suite
    >>> from prigo_harness.envs.scene import SceneEnv
    >>> env = SceneEnv(load_suite("libero_goal").task(0).objects)
    >>> env.object_state().shape[0] > 0
    True
"""

from __future__ import annotations

from typing import Any, Sequence

import mujoco
import numpy as np
from robosuite.controllers import load_composite_controller_config
from robosuite.environments.manipulation.manipulation_env import ManipulationEnv
from robosuite.models.arenas import TableArena
from robosuite.models.tasks import ManipulationTask

from ..errors import SimulationError
from ..vocabulary import DEFAULT_STEPPING
from .init_states import InitState
from .native_stepping import NativeStepping, check_stepping
from .objects import Kind, build_object, kind, place_fixture
from .spec import ObjectSpec

TABLE_SIZE = (0.8, 1.2, 0.05)
TABLE_TOP = np.array([0.0, 0.0, 0.8])
CONTROL_FREQ = 20
WARNING_NAMES = tuple(mujoco.mjtWarning(i).name for i in range(mujoco.mjtWarning.mjNWARNING))


def mujoco_error(message: str) -> SimulationError:
    """The error a fatal MuJoCo error becomes: the text of the core's (``stepping::mujoco``),
    so native and robosuite stepping raise the same message."""
    return SimulationError(f"simulation: MuJoCo error: {message.rstrip()}")


class WarningCounts:
    """MuJoCo's warning counters (``mjData.warning[i].number``, one per ``mjtWarning``)
    turned into counts per episode, compared after each step with the step before."""

    def __init__(self) -> None:
        self.episode = np.zeros(len(WARNING_NAMES), dtype=np.int64)
        self.last = np.zeros(len(WARNING_NAMES), dtype=np.int64)
        self.last_bytes: bytes | None = None

    def start(self, data: Any) -> None:
        """A new episode on ``data``, whose counters the reset's ``mj_resetData`` zeroed:
        what the reset itself raised counts in the episode."""
        self.episode[:] = 0
        self.last[:] = 0
        self.last_bytes = None
        self.update(data)

    def update(self, data: Any) -> None:
        now = data.warning.number
        # Runs every step: comparing the raw bytes costs well under 1 us, numpy's
        # comparisons several.
        raw = now.tobytes()
        if raw == self.last_bytes:
            return
        now = np.array(now, dtype=np.int64)  # a copy: `now` is a view of the live mjData
        # MuJoCo zeroes every counter when it resets the data itself (bad qpos, qvel or
        # qacc): a counter below its last value restarted from zero.
        self.episode += np.where(now >= self.last, now - self.last, now)
        self.last, self.last_bytes = now, raw

    def counts(self) -> dict[str, int]:
        """Name (``mjWARN_...``) -> times raised this episode, only those raised."""
        return {n: int(c) for n, c in zip(WARNING_NAMES, self.episode) if c}


def osc_pose_config() -> dict[str, Any]:
    """LIBERO's controller: robosuite's default composite config with an OSC_POSE arm (delta, base frame)."""
    return load_composite_controller_config(controller="BASIC", robot="Panda")


class SceneEnv(ManipulationEnv):
    """A Panda at a table with the objects ``objects``; reset applies :attr:`init_state`.

    Args:
        objects: the scene's objects (free objects and fixtures).
        render: whether to produce ``agentview_image`` observations (offscreen).
        camera_size: image height and width when rendering.
        stepping: ``"native"`` runs the control step in the Rust core
            (:mod:`~prigo_harness.envs.native_stepping`), ``"robosuite"`` in robosuite's
            Python, ``"auto"`` native where it is supported. :attr:`stepping` is the one in use.
    """

    def __init__(
        self, objects: Sequence[ObjectSpec], render: bool = False, camera_size: int = 128, stepping: str = DEFAULT_STEPPING
    ) -> None:
        requested = check_stepping(stepping)
        self.specs: tuple[ObjectSpec, ...] = tuple(objects)
        self.kinds: dict[str, Kind] = {o.name: kind(o.kind) for o in self.specs}
        self.kind_of: dict[str, str] = {o.name: o.kind for o in self.specs}
        self.init_state: InitState | None = None
        self.broken: str | None = None  # why the sim needs a reset before the next step
        self.warnings = WarningCounts()
        super().__init__(
            robots="Panda",
            controller_configs=osc_pose_config(),
            initialization_noise=None,  # the robot always starts in the same joint configuration
            use_camera_obs=render,
            has_renderer=False,
            has_offscreen_renderer=render,
            render_camera=None,
            control_freq=CONTROL_FREQ,
            horizon=10**9,  # the gym wrapper owns the step budget
            ignore_done=True,
            hard_reset=False,  # reloading the model on each reset is slow and changes nothing here
            camera_names="agentview",
            camera_heights=camera_size,
            camera_widths=camera_size,
        )
        self.native: NativeStepping | None = None
        if requested != "robosuite":
            try:
                self.native = NativeStepping(self)
            except SimulationError:  # not supported here: names the reason
                if requested == "native":
                    raise
        self.stepping = "native" if self.native is not None else "robosuite"

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, dict[str, Any]]:
        """One control step; a MuJoCo error raises SimulationError and needs a :meth:`reset`."""
        return self._step(action, observe=True)

    def step_unobserved(self, action: np.ndarray) -> None:
        """One control step whose observation nobody reads (the oracle's look-ahead reads
        the simulator): with native stepping the same physics without the observables'
        work (:meth:`NativeStepping.step`), else an ordinary step."""
        self._step(action, observe=False)

    def _step(self, action: np.ndarray, observe: bool) -> tuple[Any, float, bool, dict[str, Any]]:
        if self.broken is not None:
            raise SimulationError(f"the simulation needs a reset: its last step failed ({self.broken})")
        try:
            out = self.native.step(action, observe) if self.native is not None else super().step(action)
        except mujoco.FatalError as e:  # robosuite stepping: the Python binding's error
            err = mujoco_error(str(e))
            self.mark_broken(str(err))
            raise err from e
        except SimulationError as e:  # native stepping: the core's (already the same text)
            self.mark_broken(str(e))
            raise
        self.warnings.update(self.sim.data._data)
        return out

    def reset(self) -> dict[str, Any]:
        """robosuite's reset (``mj_resetData`` first, so it also repairs a failed step)."""
        try:
            obs = super().reset()
        except mujoco.FatalError as e:
            err = mujoco_error(str(e))
            self.mark_broken(str(err))
            raise err from e
        self.broken = None
        self.warnings.start(self.sim.data._data)
        return obs

    def mark_broken(self, reason: str) -> None:
        """The MjData may be inconsistent (a step failed midway): refuse steps until a reset."""
        self.broken = reason

    def mujoco_warnings(self) -> dict[str, int]:
        """MuJoCo's warnings of this episode (reset included): name -> count, only those raised."""
        return self.warnings.counts()

    # ----------------------------------------------------------------- model
    def _load_model(self) -> None:
        super()._load_model()
        xpos = self.robots[0].robot_model.base_xpos_offset["table"](TABLE_SIZE[0])
        self.robots[0].robot_model.set_base_xpos(xpos)
        arena = TableArena(table_full_size=TABLE_SIZE, table_friction=(1.0, 5e-3, 1e-4), table_offset=TABLE_TOP)
        arena.set_origin([0, 0, 0])
        self.mj_objects = {}
        for spec in self.specs:
            obj = build_object(spec.name, self.kinds[spec.name], spec.color, spec.size)
            if not self.kinds[spec.name].free:
                x, y = spec.pos if spec.pos is not None else (0.0, 0.0)
                place_fixture(obj, TABLE_TOP + np.array([x, y, 0.0]), spec.heading)
            self.mj_objects[spec.name] = obj
        self.model = ManipulationTask(
            mujoco_arena=arena,
            mujoco_robots=[r.robot_model for r in self.robots],
            mujoco_objects=list(self.mj_objects.values()),
        )

    def _setup_references(self) -> None:
        super()._setup_references()
        m = self.sim.model
        self.body_ids = {n: m.body_name2id(o.root_body) for n, o in self.mj_objects.items()}
        self.free_qpos: dict[str, int] = {}
        self.free_qvel: dict[str, int] = {}
        self.joint_qpos: dict[str, int] = {}
        self.joint_qvel: dict[str, int] = {}
        for n, o in self.mj_objects.items():
            k = self.kinds[n]
            if k.free:
                self.free_qpos[n] = m.get_joint_qpos_addr(o.joints[0])[0]
                self.free_qvel[n] = m.get_joint_qvel_addr(o.joints[0])[0]
            elif k.joint:
                jid = m.joint_name2id(f"{o.naming_prefix}{k.joint}")
                self.joint_qpos[n] = int(m.jnt_qposadr[jid])
                self.joint_qvel[n] = int(m.jnt_dofadr[jid])
        self.bottoms = {n: self._collision_bottom(bid) for n, bid in self.body_ids.items()}
        self.eef_site = self.robots[0].eef_site_id["right"]
        self.finger_joints = [m.get_joint_qpos_addr(j) for j in self.robots[0].gripper["right"].joints]

    def _collision_bottom(self, body_id: int) -> float:
        """Lowest point of a body's collision geoms below its origin (m, negative).

        Measured from MuJoCo's bounding boxes rather than taken from robosuite's
        ``bottom_site``, which for some mesh objects (bread) lies below the mesh.
        """
        m = self.sim.model
        lows = [
            m.geom_pos[g][2] + m.geom_aabb[g][2] - m.geom_aabb[g][5]
            for g in range(m.ngeom)
            if m.geom_bodyid[g] == body_id and m.geom_contype[g]
        ]
        return float(min(lows)) if lows else 0.0

    def _reset_internal(self) -> None:
        super()._reset_internal()
        if self.init_state is None:
            return
        d = self.sim.data
        for n, adr in self.free_qpos.items():
            d.qpos[adr : adr + 7] = self.init_state.poses[n]
            d.qvel[self.free_qvel[n] : self.free_qvel[n] + 6] = 0.0
        for n, adr in self.joint_qpos.items():
            d.qpos[adr] = self.init_state.joints.get(n, 0.0)
            d.qvel[self.joint_qvel[n]] = 0.0
        self.sim.forward()

    # robosuite hooks this environment does not use: success and reward live in the gym layer.
    def reward(self, action: np.ndarray | None = None) -> float:
        return 0.0

    def _check_success(self) -> bool:
        return False

    # ------------------------------------------------------------ state access
    def pos(self, name: str) -> np.ndarray:
        """World position of an object's root body."""
        return np.array(self.sim.data.body_xpos[self.body_ids[name]])

    def quat(self, name: str) -> np.ndarray:
        """World orientation (w, x, y, z) of an object's root body."""
        return np.array(self.sim.data.body_xquat[self.body_ids[name]])

    def yaw(self, name: str) -> float:
        """Heading of an object about the world z axis."""
        w, x, y, z = self.quat(name)
        return float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))

    def joint(self, name: str) -> float:
        """Value of a fixture's articulated joint."""
        return float(self.sim.data.qpos[self.joint_qpos[name]])

    def site(self, name: str, site: str) -> np.ndarray:
        """World position of a named site of an object (e.g. ``handle_site``)."""
        sid = self.sim.model.site_name2id(f"{self.mj_objects[name].naming_prefix}{site}")
        return np.array(self.sim.data.site_xpos[sid])

    def body(self, name: str, body: str) -> np.ndarray:
        """World position of a named sub-body of an object (e.g. the cabinet's ``drawer``)."""
        bid = self.sim.model.body_name2id(f"{self.mj_objects[name].naming_prefix}{body}")
        return np.array(self.sim.data.body_xpos[bid])

    def eef_pos(self) -> np.ndarray:
        """World position of the end-effector site."""
        return np.array(self.sim.data.site_xpos[self.eef_site])

    def eef_mat(self) -> np.ndarray:
        """World rotation matrix of the end-effector site."""
        return np.array(self.sim.data.site_xmat[self.eef_site]).reshape(3, 3)

    def gripper_width(self) -> float:
        """Distance between the two finger joints' positions (m)."""
        q = self.sim.data.qpos
        return float(abs(q[self.finger_joints[0]] - q[self.finger_joints[1]]))

    def object_state(self) -> np.ndarray:
        """Flat object state: per free object pos (3) + quat xyzw (4), then each fixture's joint value."""
        parts: list[np.ndarray] = []
        for n in self.free_qpos:
            w, x, y, z = self.quat(n)
            parts += [self.pos(n), np.array([x, y, z, w])]
        parts += [np.array([self.joint(n)]) for n in self.joint_qpos]
        return np.concatenate(parts) if parts else np.zeros(0)

    def object_state_owners(self) -> list[str]:
        """The object each entry of :meth:`object_state` belongs to, in order."""
        return [n for n in self.free_qpos for _ in range(7)] + list(self.joint_qpos)

    def object_state_keys(self) -> list[str]:
        """Names of the entries of :meth:`object_state`, in order."""
        keys: list[str] = []
        for n in self.free_qpos:
            keys += [f"{n}_pos_{a}" for a in "xyz"] + [f"{n}_quat_{a}" for a in "xyzw"]
        keys += [f"{n}_joint" for n in self.joint_qpos]
        return keys
