"""Privileged-state scripted experts: waypoints tracked through the OSC_POSE controller.

An expert reads the true object poses and joint values from the simulator and executes
the task's ``plan`` (a list of skills from the suite file) as a chain of waypoint
phases. Each phase commands the delta from the current end-effector pose to a waypoint,
scaled into the controller's [-1, 1] range and capped in speed, until the waypoint is
reached or the phase times out. The gripper command is held constant within a phase,
so a grasp or release is a single step change, as in teleoperated LIBERO demos.

Skills: ``pick_place(obj, target[, dx, dy])`` (dx, dy: offset from the target's centre), ``open_drawer(cabinet)``, ``close_drawer(cabinet)``,
``turn(knob, radians)``, ``press(button)``, ``push(obj, dx, dy, dist)``,
``slide(slider, dy)``, ``rotate(obj, radians)``, ``lift(obj, height)``.

In a chain the task oracle ends a subtask mid-skill, as soon as it holds, so each subtask's
plan starts from wherever the last one left the hand: it first lets go of what the hand
holds (a lifted or half-rotated block, the sliding door's post), rises clear and turns the
hand back to heading 0 (:meth:`Expert.put_down`, :meth:`Expert.clear`); at an episode's
start both do nothing.

Optional Gaussian noise on the six arm dimensions (never on the gripper, whose changes
are the grasp/release events) makes demonstrations diverse.

Example:
    >>> from prigo_harness import envs
    >>> from prigo_harness.envs.experts import Expert
    >>> from prigo_harness.rollout import rollout
    >>> env = envs.make("libero_goal", task="press_the_button")
    >>> out = rollout(env, Expert(env.unwrapped), seed=None, init_state=0)
    >>> out.success, out.steps
    (True, 54)
    >>> env.close()
"""

from __future__ import annotations

from typing import Any, Callable, Iterator

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import ConfigError
from .scene import TABLE_TOP, SceneEnv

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


class Expert:
    """A scripted expert for the task (or chain subtask) that ``env`` currently poses.

    Args:
        env: the unwrapped :class:`~prigo_harness.envs.gym_env.SuiteEnv` (or chain env).
        noise: standard deviation of Gaussian noise on the arm actions (0 = deterministic).
        seed: seed of the noise.
    """

    def __init__(self, env: Any, noise: float = 0.0, seed: int | None = None) -> None:
        self.env = env
        self.noise = float(noise)
        self.rng = np.random.default_rng(seed)
        self.grip = OPEN
        self._plan: tuple[tuple[Any, ...], ...] | None = None
        self._gen: Gen | None = None

    @property
    def sim(self) -> SceneEnv:
        return self.env.sim_env

    # ---------------------------------------------------------------- public
    def act(self, obs: Any = None) -> np.ndarray:
        """The next action (float32, shape (7,)); idles once the plan is done."""
        plan = self.env.plan()
        if plan is not self._plan:
            self._plan, self._gen = plan, self._run(plan)
        try:
            a = next(self._gen)
        except StopIteration:
            a = self._hold()
        if self.noise > 0:
            a = a.copy()
            a[:6] = np.clip(a[:6] + self.rng.normal(0.0, self.noise, 6), -1.0, 1.0)
        return a.astype(np.float32)

    # ------------------------------------------------------------- motion
    def _command(self, target: np.ndarray, yaw: float, speed: float) -> tuple[Action, float, float]:
        pos_err = target - self.sim.eef_pos()
        r_err = Rotation.from_matrix(_rz(yaw) @ R_DOWN @ self.sim.eef_mat().T).as_rotvec()
        a_pos = pos_err / POS_SCALE
        n = np.linalg.norm(a_pos)
        if n > speed:
            a_pos *= speed / n
        a_rot = np.clip(r_err / ROT_SCALE, -0.5, 0.5)
        a = np.concatenate([a_pos, a_rot, [self.grip]])
        return a, float(np.linalg.norm(pos_err)), float(np.linalg.norm(r_err))

    def move(
        self, target: np.ndarray | Callable[[], np.ndarray], yaw: float, speed: float = FAST,
        tol: float = 0.01, max_steps: int = 80,
    ) -> Gen:
        """Tracks ``target`` (a point or a function of the state) at heading ``yaw``."""
        for _ in range(max_steps):
            goal = target() if callable(target) else target
            a, dp, dr = self._command(np.asarray(goal, dtype=float), yaw, speed)
            if dp < tol and dr < 0.05:
                return
            yield a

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

    # -------------------------------------------------------------- skills
    def _run(self, plan: tuple[tuple[Any, ...], ...]) -> Gen:
        # In a chain the oracle ends a subtask mid-skill, as soon as it holds: the hand may
        # still hold a block (a lift, or a rotation past 60 degrees) or rest against the
        # block or handle it pushed or pulled.
        yield from self.put_down()
        yield from self.clear()
        for step in plan:
            skill = getattr(self, f"skill_{step[0]}", None)
            if skill is None:
                raise ConfigError(f"unknown expert skill {step[0]!r}; valid: {sorted(SKILLS)}")
            yield from skill(*step[1:])

    def _held(self) -> list[str]:
        """Free objects in the closed hand: lifted off the table below it, or squeezed between
        the finger pads (centred on the fingertips: a pushed block touches both pads too, from
        one side, 3 cm off)."""
        if self.grip != CLOSE:
            return []
        eef = self.sim.eef_pos()
        hand = self.sim.robots[0].gripper["right"]
        held = []
        for n in self.sim.free_qpos:
            off = np.linalg.norm(self.sim.pos(n)[:2] - eef[:2])
            lifted = self.sim.pos(n)[2] + self.sim.bottoms[n] > TABLE_TOP[2] + 0.02
            if off < 0.05 and lifted or off < 0.015 and self.sim._check_grasp(hand, self.sim.mj_objects[n]):
                held.append(n)
        return held

    def put_down(self) -> Gen:
        """Sets a held object back on the table below the hand and opens the gripper.

        A rotation is held only 2 cm above the table, so a grasp counts by finger contact too:
        left closed, the hand would carry the block through the next subtask. A grasped
        fixture (the sliding door's post) is let go where it is.
        """
        hand = self.sim.robots[0].gripper["right"]
        if self.grip == CLOSE and any(
            self.sim._check_grasp(hand, o) for n, o in self.sim.mj_objects.items() if not self.sim.kinds[n].free
        ):
            # A slide ends with the fingers still round the door's post.
            yield from self.gripper(OPEN, 8)
            return
        held = self._held()
        if not held:
            return
        n = held[0]
        eef = self.sim.eef_pos()
        drop = max(0.0, self.sim.pos(n)[2] + self.sim.bottoms[n] - TABLE_TOP[2] - 0.005)
        yaw = self._eef_yaw()
        yield from self.move(eef - [0, 0, drop], yaw, SLOW, tol=0.008, max_steps=40)
        yield from self.gripper(OPEN, 8)
        yield from self.move(self.sim.eef_pos() + [0, 0, 0.08], yaw, FAST, tol=0.02, max_steps=30)

    def clear(self) -> Gen:
        """Rises straight up from a hand left low (at a pushed block, behind a handle), so the
        next approach, a straight line to a point above its start, does not sweep through it;
        then turns the hand back to heading 0, where every skill starts at an episode's start.

        A rotation ends with the hand turned up to 2.3 rad; the controller turns along the
        shorter way to the next skill's heading, which from there can run the wrist into its
        joint limit (pi/2 from -1.9 rad goes through -pi), while the way back to 0 cannot.
        """
        eef = self.sim.eef_pos()
        top = np.r_[eef[:2], max(eef[2], TABLE_TOP[2] + CLEAR_Z)]
        if eef[2] < top[2] - 0.01:
            yield from self.move(top, self._eef_yaw(), FAST, tol=0.02, max_steps=30)
        if abs(self._eef_yaw()) > 0.1:
            yield from self.move(top, 0.0, FAST, tol=0.02, max_steps=30)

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

    def _grasp_pose(self, obj: str) -> tuple[np.ndarray, float]:
        k = self.sim.kinds[obj]
        p = self.sim.pos(obj)
        if k.grasp == "rim":
            # The wall point on the side facing the table's centre line, fingers across the wall.
            side = -np.sign(p[1]) or 1.0
            g = p + np.array([0.0, side * 0.05, k.grasp_dz])
            return g, 0.0
        g = p + np.array([0.0, 0.0, k.grasp_dz])
        g[2] = max(g[2], TABLE_TOP[2] + 0.015)
        if k.grasp == "box":
            return g, _quarter(self.sim.yaw(obj))
        if k.grasp == "bar":  # the fingers close along the bar's short local x axis
            return g, finger_yaw(self.sim.yaw(obj) - np.pi / 2)
        return g, 0.0

    def skill_pick(self, obj: str, lift: float = 0.12) -> Gen:
        g, yaw = self._grasp_pose(obj)
        yield from self.gripper(OPEN, 1)
        yield from self.move(g + [0, 0, 0.10], yaw, FAST, tol=0.02)
        yield from self.move(g, yaw, SLOW, tol=0.006, max_steps=40)
        yield from self.gripper(CLOSE, 10)
        yield from self.move(g + [0, 0, lift], yaw, SLOW, tol=0.02, max_steps=40)

    def _place_point(self, obj: str, target: str) -> np.ndarray:
        if self.sim.kind_of[target] == "cabinet":
            base = self.sim.body(target, "drawer") + [0.0, 0.0, FLOOR]
            # A chain's open_drawer ends once the drawer is 8 cm out, with the middle of its
            # floor still under the roof: place in the part in front of the roof, where the hand fits.
            m, d = self.sim.sim.model, self.sim.sim.data
            roof = m.geom_name2id(f"{self.sim.mj_objects[target].naming_prefix}roof")
            front = d.geom_xpos[roof][0] - (np.abs(d.geom_xmat[roof].reshape(3, 3)) @ m.geom_size[roof])[0]
            base[0] = min(base[0], front - ROOF_CLEAR)
        else:
            base = self.sim.pos(target) + [0.0, 0.0, FLOOR]
        lift_off = -self.sim.bottoms[obj]
        return base + [0.0, 0.0, lift_off + 0.015]

    def skill_pick_place(self, obj: str, target: str, dx: float = 0.0, dy: float = 0.0) -> Gen:
        yield from self.skill_pick(obj)
        # Into a drawer the hand turns to heading 0 on the way up, its long side along the
        # drawer's width: turned 45 degrees (a box's grasp) it would reach under the roof.
        carry_yaw = 0.0 if self.sim.kind_of[target] == "cabinet" else self._eef_yaw()
        yield from self.move(lambda: self.sim.eef_pos() * [1, 1, 0] + [0, 0, TABLE_TOP[2] + CARRY_Z], carry_yaw, FAST, 0.02, 30)
        offset = self.sim.pos(obj) - self.sim.eef_pos()
        dest = self._place_point(obj, target) + [dx, dy, 0.0] - offset
        yaw = self._eef_yaw()
        yield from self.move(np.r_[dest[:2], TABLE_TOP[2] + CARRY_Z], yaw, FAST, tol=0.015, max_steps=100)
        yield from self.move(dest, yaw, SLOW, tol=0.01, max_steps=50)
        yield from self.gripper(OPEN, 8)
        yield from self.move(self.sim.eef_pos() + [0, 0, 0.10], yaw, FAST, tol=0.02, max_steps=30)

    def skill_lift(self, obj: str, height: float) -> Gen:
        yield from self.skill_pick(obj, lift=height + 0.03)
        while True:
            yield self._hold()

    def skill_rotate(self, obj: str, radians: float) -> Gen:
        g, yaw = self._grasp_pose(obj)
        yaw = finger_yaw(yaw, radians)
        yield from self.gripper(OPEN, 1)
        yield from self.move(g + [0, 0, 0.10], yaw, FAST, tol=0.02)
        yield from self.move(g, yaw, SLOW, tol=0.006, max_steps=40)
        yield from self.gripper(CLOSE, 10)
        yield from self.move(g + [0, 0, 0.02], yaw, SLOW, tol=0.01, max_steps=20)
        yield from self.move(g + [0, 0, 0.02], yaw + radians, SLOW, tol=0.02, max_steps=60)
        yield from self.move(g + [0, 0, 0.003], yaw + radians, SLOW, tol=0.01, max_steps=20)
        yield from self.gripper(OPEN, 8)
        yield from self.move(g + [0, 0, 0.12], yaw + radians, FAST, tol=0.02, max_steps=30)

    def skill_open_drawer(self, cabinet: str, to: float = 0.14) -> Gen:
        # Hook the closed fingers behind the handle bar and pull: grasping the bar from
        # above would turn the hand across the cabinet's roof.
        h = self.sim.site(cabinet, "handle_site")
        hook = h + [0.035, 0.0, 0.0]
        yield from self.gripper(CLOSE, 1)
        yield from self.move(hook + [0, 0, 0.08], 0.0, FAST, tol=0.02)
        yield from self.move(hook, 0.0, SLOW, tol=0.008, max_steps=40)
        yield from self.move(hook - [to - self.sim.joint(cabinet) + 0.01, 0, 0], 0.0, SLOW, tol=0.01, max_steps=80)
        yield from self.move(self.sim.eef_pos() + [0.03, 0, 0.10], 0.0, FAST, tol=0.02, max_steps=30)

    def skill_close_drawer(self, cabinet: str) -> Gen:
        h = self.sim.site(cabinet, "handle_site")
        start = h - [0.04, 0, -0.005]
        yield from self.gripper(CLOSE, 1)
        yield from self.move(start + [0, 0, 0.10], 0.0, FAST, tol=0.02)
        yield from self.move(start, 0.0, SLOW, tol=0.01, max_steps=40)
        yield from self.move(start + [self.sim.joint(cabinet) + 0.05, 0, 0], 0.0, SLOW, tol=0.01, max_steps=80)
        yield from self.move(self.sim.eef_pos() + [-0.04, 0, 0.10], 0.0, FAST, tol=0.02, max_steps=30)

    def skill_turn(self, knob: str, radians: float) -> Gen:
        g = self.sim.site(knob, "grip_site")
        # The bar lies along the knob's x axis; the fingers close across it.
        yaw = finger_yaw(self.sim.yaw(knob) + self.sim.joint(knob), radians)
        yield from self.gripper(OPEN, 1)
        yield from self.move(g + [0, 0, 0.08], yaw, FAST, tol=0.02)
        yield from self.move(g, yaw, SLOW, tol=0.006, max_steps=40)
        yield from self.gripper(CLOSE, 10)
        yield from self.move(g, yaw + radians, SLOW, tol=0.01, max_steps=80)
        yield from self.gripper(OPEN, 8)
        yield from self.move(g + [0, 0, 0.10], yaw + radians, FAST, tol=0.02, max_steps=30)

    def skill_press(self, button: str) -> Gen:
        top = self.sim.pos(button) + [0, 0, self.sim.kinds[button].height]
        yield from self.gripper(CLOSE, 1)
        yield from self.move(top + [0, 0, 0.08], 0.0, FAST, tol=0.02)
        yield from self.move(top + [0, 0, 0.015], 0.0, SLOW, tol=0.008, max_steps=40)
        yield from self.move(top - [0, 0, 0.035], 0.0, SLOW, tol=0.005, max_steps=25)
        yield from self.move(top + [0, 0, 0.10], 0.0, FAST, tol=0.02, max_steps=30)

    def skill_push(self, obj: str, dx: float, dy: float, dist: float) -> Gen:
        u = np.array([dx, dy, 0.0]) / np.hypot(dx, dy)
        p = self.sim.pos(obj)
        r = self.sim.mj_objects[obj].horizontal_radius
        z = TABLE_TOP[2] + 0.02
        start = np.r_[(p - u * (r + 0.03))[:2], z]
        # The fingers start 3 cm short of the object, so travel that much further.
        end = start + u * (dist + 0.03)
        yaw = 0.0 if abs(u[0]) > abs(u[1]) else np.pi / 2  # the fingers' wide side faces the push
        if self._hand_free(start, end, yaw) < 1.0 and self._hand_free(start, end, np.pi / 2 - yaw) > self._hand_free(start, end, yaw):
            # Across the push the hand is 21 cm long: next to the sliding door's panel or the
            # cabinet it would catch on them, so turn it along the push if it gets further so.
            # (A slanted hand pushes with a slanted face, and the block slides off sideways.)
            yaw = np.pi / 2 - yaw
        yield from self.gripper(CLOSE, 1)
        yield from self.move(start + [0, 0, 0.10], yaw, FAST, tol=0.02)
        yield from self.move(start, yaw, SLOW, tol=0.008, max_steps=40)
        yield from self.move(end, yaw, SLOW, tol=0.01, max_steps=80)
        yield from self.move(self.sim.eef_pos() - u * 0.03 + [0, 0, 0.10], yaw, FAST, tol=0.02, max_steps=30)

    def skill_slide(self, slider: str, dy: float) -> Gen:
        g = self.sim.site(slider, "grip_site")
        yield from self.gripper(OPEN, 1)
        yield from self.move(g + [0, 0, 0.08], 0.0, FAST, tol=0.02)
        yield from self.move(g, 0.0, SLOW, tol=0.006, max_steps=40)
        yield from self.gripper(CLOSE, 10)
        yield from self.move(g + [0, dy, 0], 0.0, SLOW, tol=0.01, max_steps=80)
        yield from self.gripper(OPEN, 8)
        yield from self.move(self.sim.eef_pos() + [0, 0, 0.10], 0.0, FAST, tol=0.02, max_steps=30)


def _rz(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _quarter(yaw: float) -> float:
    """A box's yaw reduced to [-pi/4, pi/4): any face pair is a valid grasp."""
    return float((yaw + np.pi / 4) % (np.pi / 2) - np.pi / 4)


SKILLS = sorted(n[len("skill_"):] for n in dir(Expert) if n.startswith("skill_"))
