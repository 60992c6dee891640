"""The oracle target on the Meta-World suites.

Meta-World's scripted policy is state feedback on the current observation, so "a fresh
expert taking over" is the policy itself. :class:`MetaWorldOraclePredictor` copies the
episode's MuJoCo data and frame-stacking memory into a scratch env of the same task
and variation (:meth:`~prigo_harness.envs.metaworld.MetaWorldEnv.copy_state_from`),
lets the policy act from the current observation and steps the scratch env for the
chunk's H steps (noise-free: the intended actions), then labels them with the core's
``metaworld`` layout (no rotation classes) exactly as :class:`OraclePredictor` does.
The episode's env is never touched. Near the end of an episode (Meta-World's 500
steps) the look-ahead stops and its last action stands for the remaining positions.

Example:
    >>> import numpy as np
    >>> from prigo_harness import envs
    >>> env, scratch = envs.make("metaworld_mt10", task=2), envs.make("metaworld_mt10", task=2)
    >>> oracle = MetaWorldOraclePredictor(env, scratch, horizon=16, taxonomy="full")
    >>> obs, info = env.reset(seed=0, options={"init_state": 0})
    >>> oracle.reset(obs)
    >>> p = oracle.predict(obs, info["instruction"])
    >>> p.shape, set(oracle.last_labels.tolist()) <= {0, 1, 2, 3, 4}, oracle.last_labels[:4].tolist()
    ((16, 8), True, [3, 3, 3, 3])
    >>> env.close(); scratch.close()
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ...policies.oracle import OraclePredictor


class MetaWorldOraclePredictor(OraclePredictor):
    """:class:`OraclePredictor` whose look-ahead is Meta-World's scripted policy stepped in a
    scratch copy of the episode's Meta-World env (same arguments)."""

    layout = "metaworld"

    def predict(self, obs: Any, instruction: str) -> np.ndarray:
        """H x C, as :meth:`OraclePredictor.predict`; the look-ahead starts from ``obs``."""
        self._obs = np.asarray(obs, dtype=np.float64)
        return super().predict(obs, instruction)

    def intended_actions(self) -> np.ndarray:
        """H x 4: what the scripted policy does from the current state, in the scratch env."""
        from .expert import MetaWorldExpert

        self.scratch.copy_state_from(self.env)
        raw = self.scratch.raw
        expert = MetaWorldExpert(self.scratch)
        cur = self._obs  # the episode's latest observation: what the copy observes now
        out: list[np.ndarray] = []
        for _ in range(self.horizon):
            if raw.curr_path_length >= raw.max_path_length:
                out.append(out[-1])
                continue
            a = expert.act(cur).astype(np.float64)
            out.append(a)
            cur, *_ = raw.step(a)
        return np.stack(out)
