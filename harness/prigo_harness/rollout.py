"""One episode loop for everything that steps an env: the benchmark's workers (a policy
behind :class:`~prigo_harness.policies.wrapper.PrimitiveGuidanceWrapper`, guided or
not), the scripted demos and the stepping verification (an expert), the reference
build's success check and the benchmarks.

:func:`rollout` resets the env to an init state with a seed, asks the actor for each
action until the episode terminates or truncates, and hands every step to the optional
hooks; it returns an :class:`Outcome`. The actor is ``None`` for a guidance wrapper (its
action is the next chunk's initial noise, which it draws itself from the reset seed),
or anything with ``act(obs)`` (the scripted :class:`~prigo_harness.envs.experts.Expert`),
or a plain callable ``obs -> action``.

Example:
    >>> import numpy as np
    >>> from prigo_harness import envs
    >>> from prigo_harness.rollout import rollout
    >>> env = envs.make("libero_goal", task=0, step_budget=3)
    >>> out = rollout(env, lambda obs: np.zeros(7), seed=0, init_state=1)
    >>> out.steps, out.success, out.truncated, out.info["init_state"]
    (3, False, True, 1)
    >>> env.close()
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Dict, Optional, Union

from .errors import ConfigError

Obs = Dict[str, Any]


@dataclass(frozen=True)
class Transition:
    """One step: the observation the action was chosen from and what the env answered."""

    obs: Obs
    action: Any
    reward: float
    next_obs: Obs
    terminated: bool
    truncated: bool
    info: Dict[str, Any]


@dataclass
class Outcome:
    """How an episode ended."""

    steps: int
    """Env steps taken (wrapper steps for a guidance wrapper: one per chunk)."""
    reward: float
    """Sum of the rewards (suites: 1 on success; chains: 1 per completed subtask)."""
    terminated: bool
    truncated: bool
    info: Dict[str, Any] = field(default_factory=dict)
    """The last step's info (the reset's if no step was taken)."""

    @property
    def success(self) -> bool:
        return bool(self.info.get("is_success", False))


Actor = Union[None, Callable[[Obs], Any], Any]


def _policy(actor: Actor) -> Callable[[Obs], Any]:
    if actor is None:
        return lambda obs: None
    act = getattr(actor, "act", None)
    if callable(act):
        return act
    if callable(actor):
        return actor
    raise ConfigError(f"an actor must be None, have act(obs) or be callable; got {type(actor).__name__}")


def rollout(
    env: Any,
    actor: Actor = None,
    *,
    seed: Optional[int],
    init_state: Optional[int] = None,
    chain: Optional[int] = None,
    max_steps: Optional[int] = None,
    before_step: Optional[Callable[[Obs, Any], None]] = None,
    on_step: Optional[Callable[[Transition], None]] = None,
) -> Outcome:
    """Runs one episode of ``env`` from ``reset(seed=seed, options={"init_state": ...})``.

    Args:
        env: a Gymnasium env (or wrapper) of this package.
        actor: ``None``, an object with ``act(obs)``, or a callable ``obs -> action``.
        seed: the reset seed (env, and a wrapper's noise stream).
        init_state: the init-state index (``None``: the env draws one from ``seed``).
        chain: the chain a chains env runs (``None``: the one it was made for).
        max_steps: stop after this many steps even if the episode goes on (benchmarks).
        before_step: called with (obs, action) before each step (e.g. to record the
            simulator state the action is applied to).
        on_step: called with each :class:`Transition` after the step.
    """
    act = _policy(actor)
    options = {k: v for k, v in (("init_state", init_state), ("chain", chain)) if v is not None}
    obs, info = env.reset(seed=seed, options=options or None)
    steps, total = 0, 0.0
    terminated = truncated = False
    while not (terminated or truncated) and (max_steps is None or steps < max_steps):
        action = act(obs)
        if before_step is not None:
            before_step(obs, action)
        next_obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        total += float(reward)
        if on_step is not None:
            on_step(Transition(obs, action, float(reward), next_obs, bool(terminated), bool(truncated), info))
        obs = next_obs
    return Outcome(steps, total, bool(terminated), bool(truncated), info)
