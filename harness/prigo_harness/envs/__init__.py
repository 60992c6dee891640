"""LIBERO-style suites and CALVIN-like chains on robosuite, as Gymnasium environments.

:func:`make` is the one way the harness builds an env (the runner's workers, the demos,
the reference build, the benchmarks and the stepping verification all use it). Importing
this package also registers one versioned Gymnasium id per suite, with lazy entry points
(nothing heavy is imported until an env is made):

- ``prigo/libero_spatial-v0``, ``prigo/libero_object-v0``, ``prigo/libero_goal-v0``,
  ``prigo/libero_long-v0``: keyword ``task`` (index or name), ``variant``
  (``"nominal"``/``"shifted"``), ``render``, ``step_budget``, ``stepping``;
- ``prigo/chains-v0``: keyword ``chain`` (index into ``suites/chains.json``), ``variant``,
  ``render``, ``step_budget`` (per subtask), ``stepping``;
- ``prigo/metaworld_mt10-v0``, ``prigo/metaworld_mt50-v0``: Meta-World's own envs
  (:mod:`~prigo_harness.kinds.metaworld.env`), keyword ``task`` (index or Meta-World name,
  e.g. ``"pick-place-v3"``), ``step_budget``.

Example:
    >>> import gymnasium as gym
    >>> from prigo_harness import envs
    >>> "prigo/libero_spatial-v0" in gym.registry
    True
    >>> env = envs.make("libero_goal", task="press_the_button", step_budget=5)
    >>> obs, info = env.reset(seed=0, options={"init_state": 0})
    >>> info["task"], info["step_budget"], env.unwrapped.stepping
    ('press_the_button', 5, 'native')
    >>> env.close()
"""

from __future__ import annotations

from typing import Optional, Sequence, Union

import gymnasium as gym

from .. import console
from ..errors import ConfigError
from ..suite_kinds import KINDS, kind_of
from .cameras import DEFAULT_IMAGE_SIZE, CameraObservations, check_cameras
from ..vocabulary import ALL_SUITES, CHAIN_SUITE, DEFAULT_STEPPING, LIBERO_SUITES, METAWORLD_SUITES, SUITES

VERSION = "v0"

# Before any submodule imports robosuite: its INFO and WARNING lines go to the run log.
console.route_robosuite_logs()


def env_id(suite: str) -> str:
    """The registered Gymnasium id of a suite."""
    return f"prigo/{suite}-{VERSION}"


def register_all() -> None:
    """Registers every suite's id (idempotent), with its kind's env class."""
    for kind in KINDS:
        for suite in kind.suites:
            if env_id(suite) not in gym.registry:
                # A chain env is bound to its chain, the others to their suite and task.
                gym.register(id=env_id(suite), entry_point=kind.env, kwargs={} if kind.chained else {"suite": suite})


def make(
    suite: str,
    task: Union[int, str, None] = None,
    *,
    chain: Optional[int] = None,
    variant: str = "nominal",
    stepping: str = DEFAULT_STEPPING,
    step_budget: Optional[int] = None,
    render: bool = False,
    cameras: Sequence[str] = (),
    image_size: int = DEFAULT_IMAGE_SIZE,
) -> gym.Env:
    """The env of one task of a suite, or of one chain (``suite="chains"``).

    Args:
        suite: one of :data:`prigo_harness.vocabulary.ALL_SUITES`.
        task: task index or name (suites; default 0). Not for chains.
        chain: chain index into ``suites/chains.json`` (chains only; default 0).
        variant: ``"nominal"`` or ``"shifted"``.
        stepping: ``"native"`` (the control step in the Rust core), ``"robosuite"``
            or ``"auto"`` (native where supported).
        step_budget: override the suite's budget (per subtask for chains).
        render: add ``agentview_image`` observations (needs ``MUJOCO_GL``).
        cameras: cameras rendered into every observation (``agentview``, ``wrist``;
            :mod:`~prigo_harness.envs.cameras`: LeRobot's LIBERO image convention).
        image_size: their height and width.

    Returns the env made by :func:`gymnasium.make` (with Gymnasium's order and passive
    checks); ``env.unwrapped`` is the :class:`~prigo_harness.envs.gym_env.SuiteEnv`.
    """
    kind = kind_of(suite)
    kwargs = {"variant": variant, "stepping": stepping, "step_budget": step_budget, "render": render}
    cameras = check_cameras(tuple(cameras), image_size, suite) if cameras else ()
    if kind.chained:
        if task is not None:
            raise ConfigError("a chain env takes chain=, not task=")
        env = gym.make(env_id(suite), chain=0 if chain is None else chain, **kwargs)
    else:
        if chain is not None:
            raise ConfigError(f"{suite} takes task=, not chain= (only {CHAIN_SUITE!r} has chains)")
        env = gym.make(env_id(suite), task=0 if task is None else task, **kwargs)
    return CameraObservations(env, cameras, image_size) if cameras else env


register_all()

__all__ = ["LIBERO_SUITES", "CHAIN_SUITE", "SUITES", "METAWORLD_SUITES", "ALL_SUITES", "env_id", "make", "register_all"]
