"""The expert: decides from the state where in its plan it is, then runs the skills' phases."""

from __future__ import annotations

from typing import Any

import numpy as np

from ...errors import ConfigError
from ..scene import TABLE_TOP
from . import state as S
from .motion import CLEAR_Z, CLOSE, FAST, OPEN, SLOW, Gen
from .skills import SKILLS, Skills

SETTLE = 20  # steps a finished plan waits for the scene to settle before it looks again


class Expert(Skills):
    """A scripted expert for the task (or chain subtask) that ``env`` currently poses, from
    whatever state the env is in.

    Args:
        env: the unwrapped :class:`~prigo_harness.envs.gym_env.SuiteEnv` (or chain env).
        noise: standard deviation of Gaussian noise on the arm actions (0 = deterministic).
        seed: seed of the noise.
        takeover: whether the expert takes over an episode under way (``None``: whether its
            first action comes after steps of the episode, or of a chain). Then it goes on
            from what the hand is doing (:meth:`engaged`), works from a hand left anyhow
            (a pick follows a moving object, closed fingers open fully before a descent,
            the wrist is kept in range) and decides its stage again when the running stage's
            precondition breaks (a carried object slipped out of the hand) or the plan ran
            out undone. Started at a reset it runs the phases the experts always ran, so
            the demos stay the same: a recovery would turn a failed demo attempt (which
            the demo writer retries from the next init state) into a different demo.
    """

    def __init__(self, env: Any, noise: float = 0.0, seed: int | None = None, takeover: bool | None = None) -> None:
        self.env = env
        self.noise = float(noise)
        self.rng = np.random.default_rng(seed)
        self.takeover = takeover
        self.grip = OPEN
        self._plan: tuple[tuple[Any, ...], ...] | None = None
        self._gen: Gen | None = None
        self._idle = 0
        #: The last action before its exploration noise (what the expert meant to do):
        #: the demos label primitives from it, so the labels carry no noise.
        self.intended: np.ndarray | None = None

    # ---------------------------------------------------------------- public
    def act(self, obs: Any = None) -> np.ndarray:
        """The next action (float32, shape (7,)); idles once the plan is done."""
        plan = self.env.plan()
        if self._plan is None:
            # The state is read at the first action, not at construction: rollout() makes
            # the expert before it resets the env.
            self.grip = CLOSE if S.hand_closing(self.sim) else OPEN
            if self.takeover is None:
                self.takeover = self.env.steps > 0 or getattr(self.env, "subtask_index", 0) > 0
        if plan is not self._plan:
            # The first plan is taken over from the state as it is; a chain's next one
            # starts where this expert's last subtask left the hand.
            self._gen = self._run(plan, fresh=self._plan is None)
            self._plan = plan
        elif self.takeover and self._watch is not None and not self._watch():
            self._gen = self._run(plan, fresh=True)  # the object slipped out of the hand
        a = next(self._gen, None)
        if a is None:
            self._idle += 1
            if self.takeover and self._idle > SETTLE and not all(S.step_done(self.env, s) for s in plan):
                # The plan ran out but the scene says it is not done (a block set down
                # beside the plate): decide again from the state.
                self._gen = self._run(plan, fresh=True)
                a = next(self._gen, None)
            a = self._hold() if a is None else a
        else:
            self._idle = 0
        self.intended = a.astype(np.float32)
        if self.noise > 0:
            a = a.copy()
            a[:6] = np.clip(a[:6] + self.rng.normal(0.0, self.noise, 6), -1.0, 1.0)
        return a.astype(np.float32)

    def stage(self) -> tuple[int, bool] | None:
        """Where a fresh expert would start: (index of the first plan step whose effect does
        not hold, whether the hand is already at work on it), or ``None`` if all hold."""
        for i, step in enumerate(self.env.plan()):
            if not S.step_done(self.env, step):
                return i, self.engaged(step)
        return None

    # ------------------------------------------------------------- plan
    def _run(self, plan: tuple[tuple[Any, ...], ...], fresh: bool) -> Gen:
        """The plan from the first step whose effect does not hold.

        Before it the hand lets go of what it holds and rises clear (:meth:`put_down`,
        :meth:`clear`), unless the step goes on from what the hand does: only for a
        ``fresh`` plan (the first, or one decided again) of an expert that takes over. In a
        chain the oracle ends a subtask mid-skill, and what the hand holds then, a lifted or
        half-rotated block or the sliding door's post, belongs to the last subtask.
        """
        self._watch = None
        self._idle = 0
        first = True
        for step in plan:
            skill = getattr(self, f"skill_{step[0]}", None)
            if skill is None:
                raise ConfigError(f"unknown expert skill {step[0]!r}; valid: {SKILLS}")
            if S.step_done(self.env, step):
                continue
            cont = False
            if first:
                # Only the step taken over measures what was done before it (Skills._done).
                self._fresh = fresh and bool(self.takeover)
                cont = self._fresh and self.engaged(step)
                if self._fresh and (not cont or step[0] in ("pick_place", "lift")):
                    yield from self.upright()
                if not cont:
                    yield from self.put_down()
                    yield from self.clear()
                first = False
            yield from skill(*step[1:], cont=cont)
            self._fresh = False
            self._watch = None

    def put_down(self) -> Gen:
        """Sets a held object back on the table below the hand and opens the gripper.

        A rotation is held only 2 cm above the table, so a grasp counts by finger contact too:
        left closed, the hand would carry the block through the next subtask. A grasped
        fixture (the sliding door's post) is let go where it is.
        """
        hand = self.sim.robots[0].gripper["right"]
        if S.hand_closing(self.sim) and any(
            self.sim._check_grasp(hand, o) for n, o in self.sim.mj_objects.items() if not self.sim.kinds[n].free
        ):
            # A slide ends with the fingers still round the door's post.
            yield from self.gripper(OPEN, 8)
            return
        held = S.in_hand(self.sim)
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
        # Taken over, the hand keeps its heading: each move turns back to 0 first only where
        # the short way to its heading would run the wrist out of range (Motion.move).
        if abs(self._eef_yaw()) > 0.1 and not self._fresh:
            yield from self.move(top, 0.0, FAST, tol=0.02, max_steps=30)
