"""LIBERO-style suites and CALVIN-like chains on robosuite, as Gymnasium environments.

Importing this package registers one versioned id per suite, with lazy entry points
(nothing heavy is imported until :func:`gymnasium.make`):

- ``prigo/libero_spatial-v0``, ``prigo/libero_object-v0``, ``prigo/libero_goal-v0``,
  ``prigo/libero_long-v0``: keyword ``task`` (index or name), ``variant``
  (``"nominal"``/``"shifted"``), ``render``, ``step_budget``;
- ``prigo/chains-v0``: keyword ``chain`` (index into ``suites/chains.json``), ``variant``,
  ``render``, ``step_budget`` (per subtask).

Example:
    >>> import gymnasium as gym
    >>> import prigo_harness.envs
    >>> "prigo/libero_spatial-v0" in gym.registry
    True
"""

from __future__ import annotations

import gymnasium as gym

LIBERO_SUITES = ("libero_spatial", "libero_object", "libero_goal", "libero_long")
CHAIN_SUITE = "chains"
VERSION = "v0"


def env_id(suite: str) -> str:
    """The registered Gymnasium id of a suite."""
    return f"prigo/{suite}-{VERSION}"


def register_all() -> None:
    """Registers every suite's id (idempotent)."""
    for suite in LIBERO_SUITES:
        if env_id(suite) not in gym.registry:
            gym.register(id=env_id(suite), entry_point="prigo_harness.envs.gym_env:SuiteEnv", kwargs={"suite": suite})
    if env_id(CHAIN_SUITE) not in gym.registry:
        gym.register(id=env_id(CHAIN_SUITE), entry_point="prigo_harness.envs.chains:ChainEnv")


register_all()

__all__ = ["LIBERO_SUITES", "CHAIN_SUITE", "env_id", "register_all"]
