"""Meta-World's own scripted policies as the experts of the Meta-World suites.

``metaworld.policies.ENV_POLICY_MAP[task]().get_action(obs)`` is pure state feedback
on the current observation: it needs no plan or memory, so an expert "takes over"
from any state by construction (the oracle arm relies on it). :class:`MetaWorldExpert`
wraps it like :class:`~prigo_harness.envs.experts.Expert` for the LIBERO suites: the
same ``act(obs)`` and ``intended`` (the action before its exploration noise, which
the demos label), Gaussian noise on the arm dims (xyz) only, never on the gripper.

Example:
    >>> from prigo_harness import envs
    >>> from prigo_harness.rollout import rollout
    >>> env = envs.make("metaworld_mt10", task="drawer-close-v3")
    >>> out = rollout(env, MetaWorldExpert(env, noise=0.05, seed=0), seed=0, init_state=0)
    >>> out.success, out.steps < 200
    (True, True)
    >>> env.close()
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ...errors import ConfigError

#: Arm dims of Meta-World's action (the mocap's xyz delta); index 3 is the gripper effort.
ARM_DIMS = 3


class MetaWorldExpert:
    """Meta-World's scripted policy for the env's task, with exploration noise.

    Args:
        env: a Meta-World suite env (:class:`~prigo_harness.envs.metaworld.MetaWorldEnv`,
            wrapped or not).
        noise: standard deviation of Gaussian noise on the xyz dims (0 = deterministic).
        seed: seed of the noise.
    """

    def __init__(self, env: Any, noise: float = 0.0, seed: int | None = None) -> None:
        from metaworld.policies import ENV_POLICY_MAP

        task = env.unwrapped.task_spec.name
        if task not in ENV_POLICY_MAP:
            raise ConfigError(f"Meta-World ships no scripted policy for {task!r}")
        if noise < 0:
            raise ConfigError(f"expert noise must be >= 0, got {noise}")
        self.policy = ENV_POLICY_MAP[task]()
        self.noise = float(noise)
        self.rng = np.random.default_rng(seed)
        #: The last action before its exploration noise, clipped to the action space
        #: (what the env would execute noise-free): the demos label primitives from it.
        self.intended: np.ndarray | None = None

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The next action (float32, shape (4,)) from the current observation."""
        a = np.clip(np.asarray(self.policy.get_action(obs), dtype=np.float64), -1.0, 1.0)
        self.intended = a.astype(np.float32)
        if self.noise > 0:
            a = a.copy()
            a[:ARM_DIMS] = np.clip(a[:ARM_DIMS] + self.rng.normal(0.0, self.noise, ARM_DIMS), -1.0, 1.0)
        return a.astype(np.float32)
