"""Waypoint motion through the OSC_POSE controller: the phases every skill is built from.

A phase is a generator of actions: :meth:`Motion.move` commands the delta from the current
end-effector pose to a waypoint (scaled into the controller's [-1, 1] range, capped in
speed) until the waypoint is reached or the phase times out; :meth:`Motion.gripper`
switches the gripper and holds the pose while the fingers move. The gripper command is
held constant within a phase, so a grasp or release is a single step change, as in
teleoperated LIBERO demos.
"""

from __future__ import annotations

from typing import Any, Callable, Iterator

import numpy as np
from scipy.spatial.transform import Rotation

from ..scene import SceneEnv

POS_SCALE = 0.05  # metres per unit action (OSC_POSE output_max)
ROT_SCALE = 0.5  # radians per unit action
# The end-effector frame pointing straight down with the fingers closing along world y.
R_DOWN = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
OPEN, CLOSE = -1.0, 1.0
CARRY_Z = 0.22  # carrying height above the table (clears the cabinet and basket)
CLEAR_Z = 0.12  # a subtask starts with the hand at least this high above the table
FAST, SLOW = 0.9, 0.35  # speed caps (norm of the translation action)
FLOOR = 0.008  # thickness of the plate, the basket's and the drawer's floors (m)
# The Panda hand's bounding box around the end effector pointing down: half-lengths along
# and across the fingers' closing axis, and its height range above the fingertips (m).
HAND_HALF = (0.105, 0.045)
HAND_Z = (0.022, 0.127)
ROOF_CLEAR = 0.035  # a drawer place point stays this far in front of the cabinet's roof (m)
WRIST_RANGE = 2.9 - 0.4  # the Panda's last joint's limits (+-2.9 rad), less a margin

Action = np.ndarray
Gen = Iterator[Action]


def wrap(a: float) -> float:
    """An angle wrapped to (-pi, pi]."""
    return float(np.angle(np.exp(1j * a)))


def finger_yaw(yaw: float, turn: float = 0.0) -> float:
    """The end-effector yaw equivalent to ``yaw`` (fingers are symmetric under pi) that keeps
    ``yaw + turn`` nearest to the wrist's neutral heading, so the wrist never runs out of range."""
    cands = [wrap(yaw) + k * np.pi for k in (-2, -1, 0, 1, 2)]
    return float(min(cands, key=lambda c: abs(c + turn / 2)))


def rz(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def quarter(yaw: float) -> float:
    """A box's yaw reduced to [-pi/4, pi/4): any face pair is a valid grasp."""
    return float((yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4)


class Motion:
    """Phases on the unwrapped env ``env``; :attr:`grip` is the gripper command the phases
    send (set by :meth:`gripper`, kept by :meth:`move`). :attr:`_fresh`: the phases run in
    a step taken over from a state the expert did not produce (the hand may be turned anyhow)."""

    env: Any
    grip: float
    _fresh: bool = False

    @property
    def sim(self) -> SceneEnv:
        return self.env.sim_env

    def _command(self, target: np.ndarray, yaw: float, speed: float) -> tuple[Action, float, float]:
        pos_err = target - self.sim.eef_pos()
        r_err = Rotation.from_matrix(rz(yaw) @ R_DOWN @ self.sim.eef_mat().T).as_rotvec()
        a_pos = pos_err / POS_SCALE
        n = np.linalg.norm(a_pos)
        if n > speed:
            a_pos *= speed / n
        a_rot = np.clip(r_err / ROT_SCALE, -0.5, 0.5)
        a = np.concatenate([a_pos, a_rot, [self.grip]])
        return a, float(np.linalg.norm(pos_err)), float(np.linalg.norm(r_err))

    def move(
        self, target: np.ndarray | Callable[[], np.ndarray], yaw: float | Callable[[], float], speed: float = FAST,
        tol: float = 0.01, max_steps: int = 80, wrist_check: bool = True,
    ) -> Gen:
        """Tracks ``target`` at heading ``yaw`` (each a value or a function of the state)."""
        if wrist_check and self._fresh and not self._wrist_ok(yaw() if callable(yaw) else yaw):
            # The controller turns the short way, which from a hand a policy left turned far
            # can run the wrist into its limit; the way back to heading 0 cannot. That turn
            # is not checked again: from a wrist out of range even heading 0 may fail the
            # check, and checking it would recurse without end.
            yield from self.move(self.sim.eef_pos(), 0.0, FAST, tol=0.05, max_steps=40, wrist_check=False)
        for _ in range(max_steps):
            goal = target() if callable(target) else target
            a, dp, dr = self._command(np.asarray(goal, dtype=float), yaw() if callable(yaw) else yaw, speed)
            if dp < tol and dr < 0.05:
                return
            yield a

    def _wrist_ok(self, yaw: float) -> bool:
        """Whether turning the short way to heading ``yaw`` keeps the last joint in range (it
        turns against the hand's heading)."""
        q7 = self.sim.sim.data.qpos[self.sim.robots[0]._ref_joint_pos_indexes[-1]]
        return bool(abs(q7 - wrap(yaw - self._eef_yaw())) < WRIST_RANGE)

    def upright(self) -> Gen:
        """Turns a tilted hand (as a policy may leave it) back to pointing down at its
        heading, holding its position: tracking a position and a large tilt at once, the
        controller can drive the hand away from both (an arm stretched low over the table)."""
        hold, yaw = self.sim.eef_pos(), self._eef_yaw()
        if self._command(hold, yaw, SLOW)[2] < 0.15:
            return
        for _ in range(30):
            a, _, dr = self._command(hold, yaw, SLOW)
            if dr < 0.05:
                return
            a[:3] = 0.0
            yield a

    def open_fingers(self, yaw: float) -> Gen:
        """Holds the pose until the fingers' command has run fully open (at most 10 steps)."""
        hold = self.sim.eef_pos()
        for _ in range(10):
            if np.ravel(self.sim.robots[0].gripper["right"].current_action)[-1] <= -1.0 + 1e-9:
                return
            yield self._command(hold, yaw, SLOW)[0]

    def gripper(self, g: float, steps: int = 8) -> Gen:
        """Switches the gripper and holds the pose while the fingers move."""
        self.grip = g
        hold = self.sim.eef_pos()
        yaw = self._eef_yaw()
        for _ in range(steps):
            yield self._command(hold, yaw, SLOW)[0]

    def _hold(self) -> Action:
        return np.array([0, 0, 0, 0, 0, 0, self.grip], dtype=float)

    def _eef_yaw(self) -> float:
        x_axis = self.sim.eef_mat()[:, 0]  # site x is world y at yaw 0
        return float(np.arctan2(-x_axis[0], x_axis[1]))

    def _fixture_boxes(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """World bounding boxes (low, high corners) of the fixtures' collision geoms."""
        m, d = self.sim.sim.model, self.sim.sim.data
        boxes = []
        for name, obj in self.sim.mj_objects.items():
            if self.sim.kinds[name].free:
                continue
            for g in obj.contact_geoms:
                i = m.geom_name2id(g)
                R = d.geom_xmat[i].reshape(3, 3)
                c = d.geom_xpos[i] + R @ m.geom_aabb[i][:3]
                ext = np.abs(R) @ m.geom_aabb[i][3:]
                boxes.append((c - ext, c + ext))
        return boxes

    def _hand_free(self, a: np.ndarray, b: np.ndarray, yaw: float, samples: int = 8) -> float:
        """How far (0..1) the end effector gets from ``a`` towards ``b`` before the hand (not
        the fingers), pointing down at heading ``yaw``, would touch a fixture: the hand's
        box (:data:`HAND_HALF`, :data:`HAND_Z`) against the fixtures' boxes."""
        along = np.array([-np.sin(yaw), np.cos(yaw)])  # the closing axis, the hand's long side
        across = np.array([np.cos(yaw), np.sin(yaw)])
        boxes = self._fixture_boxes()
        for k in range(samples + 1):
            p = a + (b - a) * k / samples
            for lo, hi in boxes:
                if lo[2] >= p[2] + HAND_Z[1] or hi[2] <= p[2] + HAND_Z[0]:
                    continue
                # Separating axes of a rectangle and an axis-aligned box: x, y and the rectangle's own.
                c, r = (lo[:2] + hi[:2]) / 2 - p[:2], (hi[:2] - lo[:2]) / 2
                rect = HAND_HALF[0] * np.abs(along) + HAND_HALF[1] * np.abs(across)
                if np.any(np.abs(c) >= rect + r):
                    continue
                if abs(c @ along) >= HAND_HALF[0] + r @ np.abs(along) or abs(c @ across) >= HAND_HALF[1] + r @ np.abs(across):
                    continue
                return k / samples
        return 1.0
