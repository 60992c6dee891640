"""The scripted experts: a small sample of their success from reset (the full 50-state sweep
is ``python -m prigo_harness expert-report``), the actions from a reset (those of the phase
machine the experts were before they decided their stage from the state), and experts
taking over states they did not produce."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from prigo_harness import envs
from prigo_harness.envs.experts import Expert
from prigo_harness.envs.experts import state as S
from prigo_harness.envs.experts.takeover import Resume
from prigo_harness.rollout import rollout

SAMPLE = [
    ("libero_spatial", 0, 1),
    ("libero_object", 2, 0),
    ("libero_goal", 0, 0),  # open drawer (pull)
    ("libero_goal", 2, 1),  # turn knob (rotation)
    ("libero_goal", 7, 3),  # push forward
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


# sha256 (first 16 hex digits) of the float32 actions, recorded with the phase-machine
# experts of commit 6a8b575 before they decided their stage from the state. The demos'
# data hashes in the shipped checkpoints depend on these actions staying the same.
RESET_ACTIONS = [
    (("libero_long", {"task": 0}), 0, 0.0, None, 200, "952da0708dae8f04"),  # open the drawer, then place in it
    (("libero_long", {"task": 9}), 1, 0.05, 3, 200, "9d2954f414e96c44"),  # noisy, as the demos are
    (("chains", {"chain": 3}), 0, 0.0, None, 600, "dd0eed4a08eae8e5"),  # five subtasks, four hand-overs
]


@pytest.mark.parametrize("make,init,noise,seed,n,digest", RESET_ACTIONS)
def test_actions_from_a_reset_are_the_phase_machines(make, init, noise, seed, n, digest):
    env = envs.make(make[0], **make[1])
    actions = []
    rollout(env, Expert(env.unwrapped, noise=noise, seed=seed), seed=None, init_state=init, max_steps=n,
            before_step=lambda obs, a: actions.append(a))
    env.close()
    assert hashlib.sha256(np.asarray(actions, dtype=np.float32).tobytes()).hexdigest()[:16] == digest


def go_on(env, steps, expert):
    """The episode continued by ``expert`` from where the last of ``steps`` left it."""
    return rollout(Resume(env, steps[-1].next_obs, steps[-1].info), expert, seed=None)


@pytest.mark.parametrize("suite,task,init,k,stage", [
    ("libero_goal", 5, 0, 70, (0, True)),  # the bowl in the hand, carried on
    ("libero_goal", 2, 1, 65, (0, True)),  # the knob half turned, the fingers still round it
    ("libero_goal", 0, 0, 65, (0, True)),  # hooked behind the handle, the drawer half open
    ("libero_goal", 7, 3, 45, (0, True)),  # the hand behind the cube, mid-push
    ("libero_long", 0, 0, 120, (1, False)),  # the drawer already open: on with the cube
])
def test_a_new_expert_finishes_what_another_began(suite, task, init, k, stage):
    env = envs.make(suite, task)
    steps = []
    rollout(env, Expert(env.unwrapped), seed=None, init_state=init, max_steps=k, on_step=steps.append)
    expert = Expert(env.unwrapped)
    assert expert.stage() == stage
    out = go_on(env, steps, expert)
    env.close()
    assert out.success and expert.takeover


def test_a_first_step_that_already_holds_is_skipped():
    env = envs.make("libero_long", 0)  # open the drawer and put the cube in it
    env.reset(seed=None, options={"init_state": 0})
    sim = env.unwrapped.sim_env
    sim.sim.data.qpos[sim.joint_qpos["cabinet"]] = 0.14  # somebody opened the drawer
    sim.sim.forward()
    expert = Expert(env.unwrapped)
    assert expert.stage() == (1, False)
    steps = []
    out = rollout(Resume(env, None, {}), expert, seed=None, on_step=steps.append)
    env.close()
    # Straight to the cube: the hand never reaches the drawer's handle height before the grasp.
    assert out.success and out.steps < 160


def test_a_slipped_object_is_picked_again():
    env = envs.make("libero_goal", 6)  # put the cube on the plate
    raw = env.unwrapped
    sim = raw.sim_env
    expert = Expert(raw, takeover=True)
    dropped = []

    def drop(t):
        # Mid-carry, the cube falls back onto the table where it started.
        if not dropped and S.holds(sim, "cube") and S.lifted_off(sim, "cube") > 0.1:
            adr = sim.free_qpos["cube"]
            sim.sim.data.qpos[adr: adr + 3] = raw.start.pos["cube"]
            sim.sim.forward()
            dropped.append(raw.steps)

    out = rollout(env, expert, seed=None, init_state=0, on_step=drop)
    env.close()
    assert dropped and out.success, (dropped, out.steps)


def test_a_chain_subtask_is_taken_over():
    env = envs.make("chains", chain=0)
    steps = []
    rollout(env, Expert(env.unwrapped), seed=None, init_state=0, max_steps=40, on_step=steps.append)
    subtask = env.unwrapped.subtask_index
    stop = Resume(env, steps[-1].next_obs, steps[-1].info, until_reward=True)
    out = rollout(stop, Expert(env.unwrapped), seed=None)
    env.close()
    assert out.reward == 1.0 and out.info["subtask_index"] == subtask + 1
