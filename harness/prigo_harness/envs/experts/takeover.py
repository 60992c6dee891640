"""Takeover: a policy runs the first ``k`` steps of an episode, then a fresh expert,
constructed on the state the policy reached, finishes it in the same env.

The policy phase is the benchmark's unguided arm (the policy behind
:class:`~prigo_harness.policies.wrapper.PrimitiveGuidanceWrapper`, reset with the
episode's seed and init state); the expert phase goes on with the same env through
:class:`Resume`, so the env's step budget counts both phases. Each episode ends as one of:

- ``policy``: the policy succeeded before step ``k`` (the env terminated; chains: the
  whole chain);
- ``impossible``: the policy made the task impossible (:func:`impossible` names why, or
  its steps broke the simulation);
- ``success`` / ``failure``: the expert's outcome within the remaining budget (chains: of
  the subtask current at step ``k``).

Example (libero_goal's button, the shipped FP policy for 40 steps, then the expert):
    >>> from prigo_harness import envs
    >>> from prigo_harness.policies import checkpoints
    >>> from prigo_harness.policies.native import NativeChunkPolicy
    >>> policy = NativeChunkPolicy(checkpoints.load_policy("libero_goal", "fp"))
    >>> env = envs.make("libero_goal", task="press_the_button")
    >>> r = takeover(env, policy, k=40, seed=0, init_state=0)
    >>> r.policy_steps, r.outcome in ("policy", "success")
    (40, True)
    >>> env.close()
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional

import gymnasium as gym

from ...errors import SimulationError
from ...rollout import Transition, rollout
from . import state as S
from .expert import Expert

CONTAINERS = ("plate", "basket", "bowl")
OUTCOMES = ("policy", "impossible", "success", "failure")


@dataclass(frozen=True)
class Takeover:
    """How one takeover episode ended (see the module docstring)."""

    outcome: str
    policy_steps: int
    """Env steps the policy took (``k``, fewer if it succeeded earlier)."""
    steps: int
    """Env steps of the episode (chains: of the subtask taken over) at its end."""
    reason: str = ""
    """Why it is impossible, or what a failed expert left (e.g. a tipped-over object)."""
    subtasks_before: int = 0
    """Chains: subtasks the policy completed before the takeover."""
    task: str = ""
    """The task taken over (chains: the subtask current at step ``k``)."""


class Resume(gym.Wrapper):
    """``env`` as it is: :meth:`reset` returns the last observation and info instead of
    resetting, so :func:`~prigo_harness.rollout.rollout` goes on with an episode another
    actor began. With ``until_reward`` the episode ends at the first reward (a chain's
    subtask completed)."""

    def __init__(self, env: gym.Env, obs: Any, info: dict, until_reward: bool = False) -> None:
        super().__init__(env)
        self._obs, self._info, self.until_reward = obs, info, until_reward

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None) -> tuple[Any, dict]:
        return self._obs, self._info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated or (self.until_reward and float(reward) > 0), truncated, info


def named_objects(env: Any) -> list[str]:
    """The free objects the task's plan moves or places onto or into."""
    sim = env.sim_env
    names = [a for step in env.plan() for a in step[1:3] if isinstance(a, str)]
    return [n for n in dict.fromkeys(names) if n in sim.free_qpos]


def impossible(env: Any) -> str:
    """Why the task can no longer be achieved ('' if it can): an object its plan names
    fell off the table (its centre below the table top, or beyond the table's edges), or a
    plate, basket or bowl it names is tipped over (a bowl to carry too: its rim grasp
    assumes it upright)."""
    sim = env.sim_env
    for n in named_objects(env):
        if S.off_table(sim, n):
            return f"{n} off the table"
        if sim.kind_of[n] in CONTAINERS and S.tipped(sim, n):
            return f"{n} tipped over"
    return ""


def _tipped(env: Any) -> str:
    sim = env.sim_env
    return ", ".join(f"{n} tipped over" for n in named_objects(env) if S.tipped(sim, n))


def takeover_steps(seed: int, max_takeover: float, budget: int, n_action_steps: int) -> int:
    """The policy's steps before the expert takes over in a DAgger episode: a whole number
    of chunks, drawn from the episode's own ``seed`` (so a rerun draws the same), uniform
    from one chunk up to ``max_takeover`` of the step budget.

    >>> takeover_steps(3, 0.6, 300, 8) % 8, 8 <= takeover_steps(3, 0.6, 300, 8) <= 0.6 * 300
    (0, True)
    """
    import numpy as np

    chunks = max(1, int(max_takeover * budget) // n_action_steps)
    return n_action_steps * (1 + int(np.random.default_rng(seed).integers(chunks)))


def takeover(env: gym.Env, policy: Any, k: int, seed: int, init_state: int, n_action_steps: int = 8) -> Takeover:
    """One takeover episode of ``env`` (from :func:`prigo_harness.envs.make`): ``policy`` (a
    chunk policy, unguided) for ``k`` env steps (a multiple of ``n_action_steps``), then a
    noise-free :class:`~prigo_harness.envs.experts.Expert` to the end of the budget."""
    from ...policies.wrapper import PrimitiveGuidanceWrapper

    raw = env.unwrapped
    chain = hasattr(raw, "subtask_index")
    w = PrimitiveGuidanceWrapper(env, policy, None, None, n_action_steps)
    last: dict[str, Any] = {"steps": 0}

    def keep(t: Transition) -> None:
        last["obs"], last["info"] = t.next_obs, t.info
        last["steps"] += len(t.info["executed_actions"])  # a chunk stops early at the episode's end

    try:
        out = rollout(w, seed=seed, init_state=init_state, max_steps=-(-k // n_action_steps), on_step=keep)
    except SimulationError as e:  # the policy broke the physics: nothing left to take over
        return Takeover("impossible", last["steps"], raw.steps, f"simulation error: {e}")
    policy_steps, before = last["steps"], int(raw.subtask_index) if chain else 0
    task = raw.current.name if chain else raw.task_spec.name
    if out.terminated:
        return Takeover("policy", policy_steps, raw.steps, "", before, task)
    why = impossible(raw)
    if why:
        return Takeover("impossible", policy_steps, raw.steps, why, before, task)
    try:
        res = rollout(Resume(env, last["obs"], last["info"], until_reward=chain), Expert(raw), seed=None)
    except SimulationError as e:  # the expert's motion broke the physics: its failure
        return Takeover("failure", policy_steps, raw.steps, f"simulation error: {e}", before, task)
    ok = res.reward > 0 if chain else res.success
    return Takeover("success" if ok else "failure", policy_steps, raw.steps, "" if ok else _tipped(raw), before, task)
