"""Success predicates: goal conditions over the physical state, written as data in the suites.

A predicate is a tuple ``(name, *args)`` from a suite file. Relational ones (``on``,
``in``) follow LIBERO's BDDL predicates: the object must touch the support and lie
within its footprint. Change predicates (``moved``, ``lifted``, ``rotated``,
``joint_moved``) compare the state with a :class:`Snapshot` taken at the start of the
episode or, for chains, of the subtask, as CALVIN's task oracle does.

Example:
    >>> from prigo_harness.envs.predicates import PREDICATES
    >>> sorted(PREDICATES)[:3]
    ['in', 'joint_above', 'joint_below']
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..errors import ConfigError
from .scene import SceneEnv

PRESS_DEPTH = 0.006  # a button counts as pressed once its cap is this far down (m)
DRAWER_INNER = (0.075, 0.09)  # half-extents of the drawer's floor (m)


@dataclass
class Snapshot:
    """The state a change predicate compares against."""

    pos: Mapping[str, np.ndarray]
    yaw: Mapping[str, float]
    joint: Mapping[str, float]
    light: bool = False
    presses: Mapping[str, int] = field(default_factory=dict)


@dataclass
class Latches:
    """Discrete state the physics does not hold: button press counts and the chain's light."""

    presses: dict[str, int] = field(default_factory=dict)
    down: dict[str, bool] = field(default_factory=dict)
    light: bool = False


def snapshot(env: SceneEnv, latches: Latches) -> Snapshot:
    """Records the state change predicates refer to."""
    return Snapshot(
        pos={n: env.pos(n) for n in env.free_qpos},
        yaw={n: env.yaw(n) for n in env.free_qpos},
        joint={n: env.joint(n) for n in env.joint_qpos},
        light=latches.light,
        presses=dict(latches.presses),
    )


def _on(env: SceneEnv, start: Snapshot, latches: Latches, obj: str, support: str) -> bool:
    d = env.pos(obj) - env.pos(support)
    inner = env.kinds[support].inner
    return bool(np.hypot(d[0], d[1]) < inner and d[2] > -0.01 and env.check_contact(env.mj_objects[obj], env.mj_objects[support]))


def _in(env: SceneEnv, start: Snapshot, latches: Latches, obj: str, container: str) -> bool:
    if env.kind_of[container] == "cabinet":  # inside the drawer, wherever it is
        d = env.pos(obj) - env.body(container, "drawer")
        hx, hy = DRAWER_INNER
        return bool(abs(d[0]) < hx and abs(d[1]) < hy and -0.01 < d[2] < 0.06)
    d = env.pos(obj) - env.pos(container)
    inner = env.kinds[container].inner
    # Tall objects stick out of the basket: compare the object's bottom with the rim.
    bottom = d[2] + env.bottoms[obj]
    inside = abs(d[0]) < inner and abs(d[1]) < inner and -0.02 < bottom < env.kinds[container].height
    return bool(inside and env.check_contact(env.mj_objects[obj], env.mj_objects[container]))


def _joint_above(env: SceneEnv, start: Snapshot, latches: Latches, fixture: str, value: float) -> bool:
    return env.joint(fixture) > value


def _joint_below(env: SceneEnv, start: Snapshot, latches: Latches, fixture: str, value: float) -> bool:
    return env.joint(fixture) < value


def _joint_moved(env: SceneEnv, start: Snapshot, latches: Latches, fixture: str, delta: float) -> bool:
    change = env.joint(fixture) - start.joint[fixture]
    return change >= delta if delta > 0 else change <= delta


def _pressed(env: SceneEnv, start: Snapshot, latches: Latches, button: str) -> bool:
    return latches.presses.get(button, 0) > start.presses.get(button, 0)


def _moved(env: SceneEnv, start: Snapshot, latches: Latches, obj: str, dx: float, dy: float, dist: float) -> bool:
    u = np.array([dx, dy]) / np.hypot(dx, dy)
    d = env.pos(obj)[:2] - start.pos[obj][:2]
    return float(d @ u) >= dist and env.pos(obj)[2] < start.pos[obj][2] + 0.03


def _lifted(env: SceneEnv, start: Snapshot, latches: Latches, obj: str, height: float) -> bool:
    return env.pos(obj)[2] - start.pos[obj][2] >= height


def _rotated(env: SceneEnv, start: Snapshot, latches: Latches, obj: str, degrees: float) -> bool:
    turn = np.degrees(np.angle(np.exp(1j * (env.yaw(obj) - start.yaw[obj]))))
    return turn >= degrees if degrees > 0 else turn <= degrees


def _light(env: SceneEnv, start: Snapshot, latches: Latches, state: str) -> bool:
    return latches.light == (state == "on")


PREDICATES: dict[str, Callable[..., bool]] = {
    "on": _on,
    "in": _in,
    "joint_above": _joint_above,
    "joint_below": _joint_below,
    "joint_moved": _joint_moved,
    "pressed": _pressed,
    "moved": _moved,
    "lifted": _lifted,
    "rotated": _rotated,
    "light": _light,
}


def validate(preds: Sequence[Sequence[Any]], names: Sequence[str]) -> None:
    """Checks predicate names and object arguments against the scene; raises :class:`ConfigError`."""
    for p in preds:
        if p[0] not in PREDICATES:
            raise ConfigError(f"unknown predicate {p[0]!r}; valid predicates: {sorted(PREDICATES)}")
        if p[0] != "light" and p[1] not in names:
            raise ConfigError(f"predicate {list(p)} names {p[1]!r}, which is not in the scene {list(names)}")


def holds(preds: Sequence[Sequence[Any]], env: SceneEnv, start: Snapshot, latches: Latches) -> bool:
    """Whether every predicate of the conjunction ``preds`` holds."""
    return all(PREDICATES[p[0]](env, start, latches, *p[1:]) for p in preds)


def update_latches(env: SceneEnv, latches: Latches, toggles_light: bool) -> None:
    """Counts new button presses (a press is the cap passing :data:`PRESS_DEPTH`); may toggle the light."""
    for n in env.joint_qpos:
        if env.kinds[n].joint != "press":
            continue
        down = env.joint(n) < -PRESS_DEPTH
        if down and not latches.down.get(n, False):
            latches.presses[n] = latches.presses.get(n, 0) + 1
            if toggles_light:
                latches.light = not latches.light
        latches.down[n] = down
