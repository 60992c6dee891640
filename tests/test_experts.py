"""A small sample of the scripted experts (the full 50-state sweep is scripts/expert_report.py)."""

from __future__ import annotations

import pytest

from prigo_harness.envs.experts import Expert
from prigo_harness.envs.gym_env import SuiteEnv

SAMPLE = [
    ("libero_spatial", 0, 1),
    ("libero_object", 2, 0),
    ("libero_goal", 0, 0),  # open drawer (pull)
    ("libero_goal", 2, 1),  # turn knob (rotation)
    ("libero_goal", 4, 2),  # press button
    ("libero_goal", 7, 3),  # push forward
    ("libero_long", 5, 0),
]


def run_expert(env: SuiteEnv, init_state: int, noise: float = 0.0, seed: int = 0) -> tuple[bool, int]:
    _, info = env.reset(options={"init_state": init_state})
    expert = Expert(env, noise=noise, seed=seed)
    for t in range(env.step_budget):
        _, _, term, trunc, info = env.step(expert.act())
        if term or trunc:
            break
    return info["is_success"], t + 1


@pytest.mark.parametrize("suite,task,state", SAMPLE)
def test_expert_succeeds_within_budget(suite, task, state):
    env = SuiteEnv(suite, task)
    ok, steps = run_expert(env, state)
    env.close()
    assert ok, f"{suite}/{env.task_spec.name} init {state} failed after {steps} steps"


def test_noisy_expert_still_succeeds():
    env = SuiteEnv("libero_goal", 6)
    ok, _ = run_expert(env, 0, noise=0.05, seed=1)
    env.close()
    assert ok
