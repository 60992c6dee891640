"""A small sample of the scripted experts (the full 50-state sweep is
``python -m prigo_harness expert-report``)."""

from __future__ import annotations

import pytest

from prigo_harness import envs
from prigo_harness.envs.experts import Expert
from prigo_harness.rollout import rollout

SAMPLE = [
    ("libero_spatial", 0, 1),
    ("libero_object", 2, 0),
    ("libero_goal", 0, 0),  # open drawer (pull)
    ("libero_goal", 2, 1),  # turn knob (rotation)
    ("libero_goal", 4, 2),  # press button
    ("libero_goal", 7, 3),  # push forward
    ("libero_long", 5, 0),
]


def run_expert(env, init_state: int, noise: float = 0.0, seed: int = 0) -> tuple[bool, int]:
    out = rollout(env, Expert(env.unwrapped, noise=noise, seed=seed), seed=None, init_state=init_state)
    return out.success, out.steps


@pytest.mark.parametrize("suite,task,state", SAMPLE)
def test_expert_succeeds_within_budget(suite, task, state):
    env = envs.make(suite, task)
    ok, steps = run_expert(env, state)
    env.close()
    assert ok, f"{suite}/{env.unwrapped.task_spec.name} init {state} failed after {steps} steps"


def test_noisy_expert_still_succeeds():
    env = envs.make("libero_goal", 6)
    ok, _ = run_expert(env, 0, noise=0.05, seed=1)
    env.close()
    assert ok
