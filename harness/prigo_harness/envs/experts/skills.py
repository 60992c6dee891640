"""The skills of the suites' plans, each a chain of phases that may start past its beginning.

``pick_place(obj, target[, dx, dy])`` (dx, dy: offset from the target's centre),
``open_drawer(cabinet)``, ``close_drawer(cabinet)``, ``turn(knob, radians)``,
``press(button)``, ``push(obj, dx, dy, dist)``, ``slide(slider, dy)``,
``rotate(obj, radians)``, ``lift(obj, height)``.

Every skill takes ``cont``: the hand is already at work on the step (:meth:`Skills.engaged`:
it holds the object, grips the knob or the door's post, hooks the drawer's handle, rests
behind the block to push), so the skill skips the approach and goes on from there. In a
step taken over mid-episode (:attr:`~.motion.Motion._fresh`), amounts (a push's distance,
a turn's angle, a slide) are what is left of the plan's after what the state shows done
since the start snapshot, and a pick follows its object; otherwise (and below a small
deadband) they are the plan's own, to the bit, so an expert started at a reset acts as the
phase machine always did.
"""

from __future__ import annotations

from typing import Any, Callable, Optional

import numpy as np

from ..scene import TABLE_TOP
from . import state as S
from .motion import CARRY_Z, CLOSE, FAST, FLOOR, OPEN, ROOF_CLEAR, SLOW, Gen, Motion, finger_yaw, quarter, wrap

ENGAGED_TOL = 0.02  # the hand counts as at a skill's working pose within this distance (m)
SLIP = 0.05  # a carried object that has moved this far relative to the hand has slipped out (m)
LEAD = 0.3  # a moving object is grasped where it will be this much later (s): the fingers' closing


class Skills(Motion):
    """The skills; :attr:`_fresh` (:class:`~.motion.Motion`) and :attr:`_watch` belong to
    the expert running them."""

    _watch: Optional[Callable[[], bool]] = None  # the running stage's precondition

    # ------------------------------------------------------------ state
    def _done(self, value: float, deadband: float) -> float:
        """What a taken-over step has already achieved of a quantity (its change since the
        start snapshot); 0 for a step the expert starts itself (a chain's new subtask has
        done nothing yet: its oracle's snapshot is now) and within the state's noise."""
        return value if self._fresh and abs(value) > deadband else 0.0

    def _hook(self, cabinet: str) -> np.ndarray:
        """Behind the drawer's handle bar, where the closed fingers pull from."""
        return self.sim.site(cabinet, "handle_site") + [0.035, 0.0, 0.0]

    def _close_start(self, cabinet: str) -> np.ndarray:
        """In front of the handle, where the closed fingers push the drawer in from."""
        return self.sim.site(cabinet, "handle_site") - [0.04, 0, -0.005]

    def _push_line(self, obj: str, dx: float, dy: float) -> tuple[np.ndarray, np.ndarray]:
        """The push direction and the start point 3 cm behind the object's side, at push height."""
        u = np.array([dx, dy, 0.0]) / np.hypot(dx, dy)
        p = self.sim.pos(obj)
        r = self.sim.mj_objects[obj].horizontal_radius
        return u, np.r_[(p - u * (r + 0.03))[:2], TABLE_TOP[2] + 0.02]

    def engaged(self, step: tuple[Any, ...]) -> bool:
        """Whether the hand is at work on ``step`` in a way the step goes on from."""
        name, obj = step[0], step[1]
        if name in ("pick_place", "lift", "rotate"):
            return S.holds(self.sim, obj)
        if not S.hand_closing(self.sim):
            return False
        if name in ("turn", "slide"):
            return S.grasped(self.sim, obj)
        if name in ("open_drawer", "close_drawer"):
            # Pulling, the fingers rest 1.7 cm behind the handle's bar; pushing, in front of it.
            d = self.sim.eef_pos() - self.sim.site(obj, "handle_site")
            x = (0.005, 0.05) if name == "open_drawer" else (-0.06, -0.01)
            return bool(x[0] < d[0] < x[1] and abs(d[1]) < 0.04 and -0.01 < d[2] < 0.025)
        if name == "push":
            # Anywhere between the start point and the object's side, at push height.
            u, start = self._push_line(obj, step[2], step[3])
            d = self.sim.eef_pos() - start
            along = float(d @ u)
            return -ENGAGED_TOL < along < 0.03 + ENGAGED_TOL and bool(np.linalg.norm(d - along * u) < ENGAGED_TOL)
        return False

    def _holding(self, obj: str) -> Callable[[], bool]:
        """The precondition of carrying ``obj``: the closed hand grasps it, or it still moves
        with the hand (its offset from the hand as when the carry began)."""
        offset = self.sim.pos(obj) - self.sim.eef_pos()

        def ok() -> bool:
            if not S.hand_closing(self.sim):
                return False
            drift = np.linalg.norm(self.sim.pos(obj) - self.sim.eef_pos() - offset)
            return bool(drift < SLIP or S.grasped(self.sim, obj))

        return ok

    # ------------------------------------------------------------ poses
    def _grasp_pose(self, obj: str) -> tuple[np.ndarray, float]:
        k = self.sim.kinds[obj]
        lying = S.lying_grasp(self.sim, obj) if k.grasp in ("box", "bar", "centre") else None
        if lying is not None:  # knocked over (never at a reset): the poses below assume it upright
            return lying[0], finger_yaw(lying[1])
        p = self.sim.pos(obj)
        if k.grasp == "rim":
            # The wall point on the side facing the table's centre line, fingers across the wall.
            side = -np.sign(p[1]) or 1.0
            g = p + np.array([0.0, side * 0.05, k.grasp_dz])
            return g, 0.0
        g = p + np.array([0.0, 0.0, k.grasp_dz])
        g[2] = max(g[2], TABLE_TOP[2] + 0.015)
        if k.grasp == "box":
            return g, quarter(self.sim.yaw(obj))
        if k.grasp == "bar":  # the fingers close along the bar's short local x axis
            return g, finger_yaw(self.sim.yaw(obj) - np.pi / 2)
        return g, 0.0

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

    # ------------------------------------------------------------ skills
    def skill_pick(self, obj: str, lift: float = 0.12) -> Gen:
        if self._fresh:
            yield from self._pick_tracking(obj, lift)
            return
        g, yaw = self._grasp_pose(obj)
        yield from self.gripper(OPEN, 1)
        yield from self.move(g + [0, 0, 0.10], yaw, FAST, tol=0.02)
        yield from self.move(g, yaw, SLOW, tol=0.006, max_steps=40)
        yield from self.gripper(CLOSE, 10)
        yield from self.move(g + [0, 0, lift], yaw, SLOW, tol=0.02, max_steps=40)

    def _pick_tracking(self, obj: str, lift: float) -> Gen:
        """A pick of an object a policy may have left moving (a rolling ball, a bottle still
        falling over): the approach follows its grasp pose, led by its velocity over the
        fingers' closing time; the heading is the one of the grasp's symmetric headings
        nearest the hand's (turning costs about 30 steps per radian); fingers a policy
        left closed open fully before the descent."""
        period = {"box": np.pi / 2, "centre": None}.get(self.sim.kinds[obj].grasp, np.pi)
        adr = self.sim.free_qvel[obj]

        def pose() -> tuple[np.ndarray, float]:
            g, yaw = self._grasp_pose(obj)
            v = np.array(self.sim.sim.data.qvel[adr: adr + 3])
            lying = S.lying_grasp(self.sim, obj) is not None  # across its narrow side: period pi
            return g + np.r_[v[:2], 0.0] * LEAD, self._toward_hand(yaw, np.pi if lying else period)

        yield from self.gripper(OPEN, 1)
        yield from self.move(lambda: pose()[0] + [0, 0, 0.10], lambda: pose()[1], FAST, tol=0.02)
        yield from self.open_fingers(pose()[1])
        yield from self.move(lambda: pose()[0], lambda: pose()[1], SLOW, tol=0.006, max_steps=40)
        yield from self.gripper(CLOSE, 10)
        yield from self.move(self.sim.eef_pos() + [0, 0, lift], self._eef_yaw(), SLOW, tol=0.02, max_steps=40)

    def _toward_hand(self, yaw: float, period: float | None) -> float:
        """The heading equivalent to ``yaw`` under a grasp's symmetry (``period``; ``None``:
        any heading) nearest the hand's, where the wrist can turn to it."""
        cur = self._eef_yaw()
        c = cur if period is None else yaw + period * round(wrap(cur - yaw) / period)
        return c if self._wrist_ok(c) else yaw

    def skill_pick_place(self, obj: str, target: str, dx: float = 0.0, dy: float = 0.0, cont: bool = False) -> Gen:
        if not cont:
            yield from self.skill_pick(obj)
        # Into a drawer the hand turns to heading 0 on the way up, its long side along the
        # drawer's width: turned 45 degrees (a box's grasp) it would reach under the roof.
        carry_yaw = 0.0 if self.sim.kind_of[target] == "cabinet" else self._eef_yaw()
        self._watch = self._holding(obj)
        yield from self.move(lambda: self.sim.eef_pos() * [1, 1, 0] + [0, 0, TABLE_TOP[2] + CARRY_Z], carry_yaw, FAST, 0.02, 30)
        offset = self.sim.pos(obj) - self.sim.eef_pos()
        dest = self._place_point(obj, target) + [dx, dy, 0.0] - offset
        yaw = self._eef_yaw()
        yield from self.move(np.r_[dest[:2], TABLE_TOP[2] + CARRY_Z], yaw, FAST, tol=0.015, max_steps=100)
        # From here the object meets the target (a basket's rim, the drawer's floor): it may
        # shift in the hand without being lost.
        self._watch = None
        yield from self.move(dest, yaw, SLOW, tol=0.01, max_steps=50)
        yield from self.gripper(OPEN, 8)
        yield from self.move(self.sim.eef_pos() + [0, 0, 0.10], yaw, FAST, tol=0.02, max_steps=30)

    def skill_lift(self, obj: str, height: float, cont: bool = False) -> Gen:
        if cont:
            # Raise what the hand holds until it is the plan's height above where it started.
            rise = max(0.0, self.env.start.pos[obj][2] + height + 0.03 - self.sim.pos(obj)[2])
            yield from self.move(self.sim.eef_pos() + [0, 0, rise], self._eef_yaw(), SLOW, tol=0.02, max_steps=40)
        else:
            yield from self.skill_pick(obj, lift=height + 0.03)
        self._watch = self._holding(obj)
        while True:
            yield self._hold()

    def skill_rotate(self, obj: str, radians: float, cont: bool = False) -> Gen:
        turn = radians - self._done(wrap(self.sim.yaw(obj) - self.env.start.yaw[obj]), 0.1)
        if cont:
            # Turn the held block the rest of the way, then set it down where it was grasped.
            p, yaw = self.sim.eef_pos(), self._eef_yaw()
            yield from self.move(p, yaw + turn, SLOW, tol=0.02, max_steps=60)
            down = max(0.0, S.lifted_off(self.sim, obj) - 0.003)
            yield from self.move(self.sim.eef_pos() - [0, 0, down], yaw + turn, SLOW, tol=0.01, max_steps=20)
            yield from self.gripper(OPEN, 8)
            yield from self.move(self.sim.eef_pos() + [0, 0, 0.10], yaw + turn, FAST, tol=0.02, max_steps=30)
            return
        g, yaw = self._grasp_pose(obj)
        yaw = finger_yaw(yaw, turn)
        yield from self.gripper(OPEN, 1)
        yield from self.move(g + [0, 0, 0.10], yaw, FAST, tol=0.02)
        if self._fresh:  # fingers a policy left closed open fully before the descent
            yield from self.open_fingers(yaw)
        yield from self.move(g, yaw, SLOW, tol=0.006, max_steps=40)
        yield from self.gripper(CLOSE, 10)
        yield from self.move(g + [0, 0, 0.02], yaw, SLOW, tol=0.01, max_steps=20)
        yield from self.move(g + [0, 0, 0.02], yaw + turn, SLOW, tol=0.02, max_steps=60)
        yield from self.move(g + [0, 0, 0.003], yaw + turn, SLOW, tol=0.01, max_steps=20)
        yield from self.gripper(OPEN, 8)
        yield from self.move(g + [0, 0, 0.12], yaw + turn, FAST, tol=0.02, max_steps=30)

    def skill_open_drawer(self, cabinet: str, to: float = 0.14, cont: bool = False) -> Gen:
        # Hook the closed fingers behind the handle bar and pull: grasping the bar from
        # above would turn the hand across the cabinet's roof.
        hook = self._hook(cabinet)
        if not cont:
            yield from self.gripper(CLOSE, 1)
            yield from self.move(hook + [0, 0, 0.08], 0.0, FAST, tol=0.02)
            yield from self.move(hook, 0.0, SLOW, tol=0.008, max_steps=40)
        yield from self.move(hook - [to - self.sim.joint(cabinet) + 0.01, 0, 0], 0.0, SLOW, tol=0.01, max_steps=80)
        yield from self.move(self.sim.eef_pos() + [0.03, 0, 0.10], 0.0, FAST, tol=0.02, max_steps=30)

    def skill_close_drawer(self, cabinet: str, cont: bool = False) -> Gen:
        start = self._close_start(cabinet)
        if not cont:
            yield from self.gripper(CLOSE, 1)
            yield from self.move(start + [0, 0, 0.10], 0.0, FAST, tol=0.02)
            yield from self.move(start, 0.0, SLOW, tol=0.01, max_steps=40)
        yield from self.move(start + [self.sim.joint(cabinet) + 0.05, 0, 0], 0.0, SLOW, tol=0.01, max_steps=80)
        yield from self.move(self.sim.eef_pos() + [-0.04, 0, 0.10], 0.0, FAST, tol=0.02, max_steps=30)

    def skill_turn(self, knob: str, radians: float, cont: bool = False) -> Gen:
        turn = radians - self._done(self.sim.joint(knob) - self.env.start.joint[knob], 0.05)
        g = self.sim.site(knob, "grip_site")
        if cont:  # the fingers are round the bar: turn on from the hand's heading
            yaw = self._eef_yaw()
        else:
            # The bar lies along the knob's x axis; the fingers close across it.
            yaw = finger_yaw(self.sim.yaw(knob) + self.sim.joint(knob), turn)
            yield from self.gripper(OPEN, 1)
            yield from self.move(g + [0, 0, 0.08], yaw, FAST, tol=0.02)
            yield from self.move(g, yaw, SLOW, tol=0.006, max_steps=40)
            yield from self.gripper(CLOSE, 10)
        yield from self.move(g, yaw + turn, SLOW, tol=0.01, max_steps=80)
        yield from self.gripper(OPEN, 8)
        yield from self.move(g + [0, 0, 0.10], yaw + turn, FAST, tol=0.02, max_steps=30)

    def skill_press(self, button: str, cont: bool = False) -> Gen:
        top = self.sim.pos(button) + [0, 0, self.sim.kinds[button].height]
        yield from self.gripper(CLOSE, 1)
        yield from self.move(top + [0, 0, 0.08], 0.0, FAST, tol=0.02)
        yield from self.move(top + [0, 0, 0.015], 0.0, SLOW, tol=0.008, max_steps=40)
        yield from self.move(top - [0, 0, 0.035], 0.0, SLOW, tol=0.005, max_steps=25)
        yield from self.move(top + [0, 0, 0.10], 0.0, FAST, tol=0.02, max_steps=30)

    def skill_push(self, obj: str, dx: float, dy: float, dist: float, cont: bool = False) -> Gen:
        u, start = self._push_line(obj, dx, dy)
        todo = dist - self._done(float((self.sim.pos(obj) - self.env.start.pos[obj]) @ u), 0.01)
        # The fingers start 3 cm short of the object, so travel that much further.
        end = start + u * (todo + 0.03)
        yaw = 0.0 if abs(u[0]) > abs(u[1]) else np.pi / 2  # the fingers' wide side faces the push
        if self._hand_free(start, end, yaw) < 1.0 and self._hand_free(start, end, np.pi / 2 - yaw) > self._hand_free(start, end, yaw):
            # Across the push the hand is 21 cm long: next to the sliding door's panel or the
            # cabinet it would catch on them, so turn it along the push if it gets further so.
            # (A slanted hand pushes with a slanted face, and the block slides off sideways.)
            yaw = np.pi / 2 - yaw
        if not cont:
            yield from self.gripper(CLOSE, 1)
            yield from self.move(start + [0, 0, 0.10], yaw, FAST, tol=0.02)
            yield from self.move(start, yaw, SLOW, tol=0.008, max_steps=40)
        yield from self.move(end, yaw, SLOW, tol=0.01, max_steps=80)
        yield from self.move(self.sim.eef_pos() - u * 0.03 + [0, 0, 0.10], yaw, FAST, tol=0.02, max_steps=30)

    def skill_slide(self, slider: str, dy: float, cont: bool = False) -> Gen:
        # The door's joint runs along world y.
        d = dy - self._done(self.sim.joint(slider) - self.env.start.joint[slider], 0.01)
        g = self.sim.site(slider, "grip_site")
        if not cont:
            yield from self.gripper(OPEN, 1)
            yield from self.move(g + [0, 0, 0.08], 0.0, FAST, tol=0.02)
            yield from self.move(g, 0.0, SLOW, tol=0.006, max_steps=40)
            yield from self.gripper(CLOSE, 10)
        yield from self.move(g + [0, d, 0], 0.0, SLOW, tol=0.01, max_steps=80)
        yield from self.gripper(OPEN, 8)
        yield from self.move(self.sim.eef_pos() + [0, 0, 0.10], 0.0, FAST, tol=0.02, max_steps=30)


SKILLS = sorted(n[len("skill_"):] for n in dir(Skills) if n.startswith("skill_"))
