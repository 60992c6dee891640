"""Predicates on the simulator state that an expert decides its stage from.

Everything here reads the simulator (and the env's start snapshot and latches), never an
expert's memory, so a fresh expert judges a state the same way whoever produced it: the
gripper's command from the gripper's own actuator state, what the hand holds from contacts
and positions, what a plan step has achieved from the suite's success predicates.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from .. import predicates as P
from ..scene import TABLE_SIZE, TABLE_TOP, SceneEnv

TIPPED = 0.785  # an object tilted past 45 degrees lies on its side


def hand_closing(sim: SceneEnv) -> bool:
    """Whether the gripper is commanded closed. robosuite's Panda gripper integrates the
    commands' signs into ``current_action`` (0 after a reset, 0.2 per step towards +-1 per
    finger): its sign is the command the fingers follow, whoever sent it."""
    return bool(np.ravel(sim.robots[0].gripper["right"].current_action)[-1] > 0)


def grasped(sim: SceneEnv, name: str) -> bool:
    """Both finger pads touch the object (robosuite's grasp test)."""
    return bool(sim._check_grasp(sim.robots[0].gripper["right"], sim.mj_objects[name]))


def lifted_off(sim: SceneEnv, name: str) -> float:
    """Height of a free object's lowest point above the table top (m)."""
    return float(sim.pos(name)[2] + sim.bottoms[name] - TABLE_TOP[2])


def in_hand(sim: SceneEnv) -> list[str]:
    """Free objects in the closed hand: lifted off the table below it, or squeezed between
    the finger pads (centred on the fingertips: a pushed block touches both pads too, from
    one side, 3 cm off)."""
    if not hand_closing(sim):
        return []
    eef = sim.eef_pos()
    hand = sim.robots[0].gripper["right"]
    held = []
    for n in sim.free_qpos:
        off = np.linalg.norm(sim.pos(n)[:2] - eef[:2])
        lifted = sim.pos(n)[2] + sim.bottoms[n] > TABLE_TOP[2] + 0.02
        if off < 0.05 and lifted or off < 0.015 and sim._check_grasp(hand, sim.mj_objects[n]):
            held.append(n)
    return held


def holds(sim: SceneEnv, name: str) -> bool:
    """Whether the closed hand holds the free object ``name``: as :func:`in_hand`, with a
    bowl's grasp on its wall, 5 cm off its centre."""
    if not hand_closing(sim):
        return False
    off = float(np.linalg.norm(sim.pos(name)[:2] - sim.eef_pos()[:2]))
    centre = 0.05 if sim.kinds[name].grasp == "rim" else 0.0
    if abs(off - centre) < 0.015 and grasped(sim, name):
        return True
    return off < centre + 0.05 and lifted_off(sim, name) > 0.02


def step_goal(env: Any, step: Sequence[Any]) -> list[tuple[Any, ...]]:
    """The success predicates of the task that a plan step achieves: those naming the
    step's object first (a press: the button's and the light's)."""
    preds = env.success_predicates()
    if step[0] == "press":
        return [p for p in preds if p[0] in ("pressed", "light")]
    return [p for p in preds if p[0] != "light" and p[1] == step[1]]


def step_done(env: Any, step: Sequence[Any]) -> bool:
    """Whether a plan step's effect holds now (a step no predicate names never counts as done)."""
    goal = step_goal(env, step)
    return bool(goal) and P.holds(goal, env.sim_env, env.start, env.latches)


def off_table(sim: SceneEnv, name: str) -> bool:
    """A free object fallen off the table: its centre below the table top (an object lying
    on the table keeps its centre above it, whichever way it lies) or beyond its edges."""
    p = sim.pos(name)
    beyond = abs(p[0] - TABLE_TOP[0]) > TABLE_SIZE[0] / 2 or abs(p[1] - TABLE_TOP[1]) > TABLE_SIZE[1] / 2
    return bool(beyond or p[2] < TABLE_TOP[2] - 0.01)


def tilt(sim: SceneEnv, name: str) -> float:
    """Angle between an object's z axis and the world's (rad)."""
    w, x, y, z = sim.quat(name)
    return float(np.arccos(np.clip(1 - 2 * (x * x + y * y), -1.0, 1.0)))


def tipped(sim: SceneEnv, name: str) -> bool:
    """An object lying on its side: tilted past 45 degrees and not the same all round (a
    ball or a cube lies the same on any side)."""
    if tilt(sim, name) <= TIPPED:
        return False
    half = box_frame(sim, name)[1]
    return bool(half.max() - half.min() > 0.005)


def box_frame(sim: SceneEnv, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """An object's bounding box in its own axes: world centre, half-extents, axes (columns)."""
    m, d = sim.sim.model, sim.sim.data
    bid = sim.body_ids[name]
    R = d.xmat[bid].reshape(3, 3)
    pts = []
    for g in range(m.ngeom):
        if m.geom_bodyid[g] != bid or not m.geom_contype[g]:
            continue
        c, h, G = m.geom_aabb[g][:3], m.geom_aabb[g][3:], d.geom_xmat[g].reshape(3, 3)
        for s in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T:
            pts.append(R.T @ (d.geom_xpos[g] + G @ (c + s * h) - d.xpos[bid]))
    pts = np.array(pts)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return d.xpos[bid] + R @ ((lo + hi) / 2), (hi - lo) / 2, R


def lying_grasp(sim: SceneEnv, name: str) -> tuple[np.ndarray, float] | None:
    """A grasp from above of an object tilted past 45 degrees: at its box's centre, the
    fingers closing across the narrower of its two horizontal sides (a lying tower, bottle
    or carton; a cube on another face); ``None`` for one standing upright, or a ball."""
    if tilt(sim, name) <= TIPPED:
        return None
    centre, half, R = box_frame(sim, name)
    if half.max() - half.min() < 0.005 and sim.kinds[name].grasp == "centre":
        return None
    up = int(np.argmax(np.abs(R[2])))
    side = [i for i in range(3) if i != up]
    a = R[:2, min(side, key=lambda i: half[i])]
    g = centre.copy()
    g[2] = max(g[2], TABLE_TOP[2] + 0.015)
    return g, float(np.arctan2(-a[0], a[1]))
