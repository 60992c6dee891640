"""What every suite kind's Gymnasium env shares: the constructor's arguments, the suite
and task it runs, the action check, the choice of init state at reset and the ``info``
keys every rollout reads.

The LIBERO-style :class:`~prigo_harness.envs.gym_env.SuiteEnv` and
:class:`~prigo_harness.kinds.metaworld.env.MetaWorldEnv` differ in their physics and
observations, not in these; a new kind's env subclasses :class:`TaskEnv` to speak the same
interface (``envs.make``, the rollout, the records): it implements ``_setup`` (and
``reset`` / ``step``), not ``__init__``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, Generic, TypeVar

import gymnasium as gym
import numpy as np
from gymnasium.utils import RecordConstructorArgs

from ..errors import NonFiniteError, ShapeError
from ..vocabulary import DEFAULT_STEPPING
from .spec import SuiteSpec, TaskSpec, load_suite

ObsT = TypeVar("ObsT")


def validate_action(action: Any, dim: int) -> np.ndarray:
    """The action as a float64 ``(dim,)`` array; a wrong shape raises
    :class:`~prigo_harness.errors.ShapeError`, NaN or inf
    :class:`~prigo_harness.errors.NonFiniteError`, before anything reaches MuJoCo."""
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (dim,):
        raise ShapeError(f"action must have shape ({dim},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise NonFiniteError(f"action contains NaN or inf: {a.tolist()}")
    return a


class TaskEnv(gym.Env[ObsT, np.ndarray], RecordConstructorArgs, Generic[ObsT], ABC):
    """One task of a suite: the arguments ``envs.make`` passes to every kind's env.

    Args:
        suite: suite name (``suites/<suite>.toml``).
        task: task index or name.
        variant: ``"nominal"`` or a variant the kind supports.
        render: whether observations carry images (kinds that cannot render refuse it).
        step_budget: override the suite's budget (``None`` keeps the suite's).
        stepping: how the kind steps its physics (see each kind).
    """

    #: Length of the action vector (the subclass's action layout).
    action_dim: int

    def __init__(
        self,
        suite: str,
        task: int | str = 0,
        variant: str = "nominal",
        render: bool = False,
        step_budget: int | None = None,
        stepping: str = DEFAULT_STEPPING,
    ) -> None:
        RecordConstructorArgs.__init__(
            self, suite=suite, task=task, variant=variant, render=render, step_budget=step_budget, stepping=stepping
        )
        self.suite: SuiteSpec = load_suite(suite)
        self.task_spec: TaskSpec = self.suite.task(task)
        self.variant = variant
        self.step_budget = int(step_budget or self.suite.step_budget)
        self.steps = 0
        self.init_index = 0
        self._setup(render, stepping)

    @abstractmethod
    def _setup(self, render: bool, stepping: str) -> None:
        """The kind's own construction (its physics, spaces and checks), after the shared
        part: the one constructor signature every kind's env takes is this class's."""

    def instruction(self) -> str:
        """The language instruction of the current task."""
        return self.task_spec.instruction

    def validate_action(self, action: Any) -> np.ndarray:
        """The action as float64 of this env's length (typed errors otherwise)."""
        return validate_action(action, self.action_dim)

    def reset_index(self, options: dict[str, Any] | None) -> int:
        """The init state a reset goes to: ``options["init_state"]`` (checked against the
        suite's roles), else one drawn from the env's seeded RNG."""
        options = options or {}
        if "init_state" in options:
            return self.suite.check_init_state(options["init_state"])
        return int(self.np_random.integers(self.suite.num_init_states))

    def base_info(self, success: bool) -> dict[str, Any]:
        """The ``info`` keys of every kind (the rollout and the records read them)."""
        return {
            "is_success": bool(success),
            "instruction": self.instruction(),
            "task": self.task_spec.name,
            "suite": self.suite.name,
            "variant": self.variant,
            "init_state": self.init_index,
            "step_budget": self.step_budget,
        }
