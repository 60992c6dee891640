"""Takeover: the shipped policy's first k steps, then a fresh expert in the same env; the
checks of an episode the policy made impossible; the report's takeover section."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from prigo_harness import envs
from prigo_harness.envs.experts import Expert
from prigo_harness.envs.experts.takeover import OUTCOMES, Resume, impossible, takeover
from prigo_harness.policies import checkpoints
from prigo_harness.policies.native import NativeChunkPolicy
from prigo_harness.rollout import rollout
from prigo_harness.tools import expert_report


@pytest.fixture(scope="module")
def goal_policy():
    return NativeChunkPolicy(checkpoints.load_policy("libero_goal", "fp"))


def test_resume_goes_on_without_a_reset():
    env = envs.make("libero_goal", task=4, step_budget=12)
    rollout(env, lambda obs: np.zeros(7), seed=0, init_state=1, max_steps=5)
    state = env.unwrapped.sim_env.sim.get_state().flatten()
    obs, info = Resume(env, "obs", {"init_state": 1}).reset(seed=3)
    assert (obs, info) == ("obs", {"init_state": 1})
    assert np.array_equal(env.unwrapped.sim_env.sim.get_state().flatten(), state)
    out = rollout(Resume(env, obs, info), lambda obs: np.zeros(7), seed=None)
    env.close()
    assert out.steps == 7 and out.truncated  # the budget counts the steps before the takeover


def test_the_policy_then_the_expert(goal_policy):
    env = envs.make("libero_goal", task="put_the_bowl_on_the_plate")
    r = takeover(env, goal_policy, k=48, seed=7, init_state=2)
    env.close()
    assert r.outcome in OUTCOMES
    assert (r.outcome, r.policy_steps) == ("success", 48) and r.steps > 48


def test_a_chain_subtask_after_the_policy():
    policy = NativeChunkPolicy(checkpoints.load_policy("chains", "fp"))
    env = envs.make("chains", chain=1)
    r = takeover(env, policy, k=40, seed=0, init_state=0)
    env.close()
    assert r.outcome == "success" and r.policy_steps == 40


def test_impossible_when_a_named_object_left_the_table():
    env = envs.make("libero_goal", task="put_the_bowl_on_the_plate")
    env.reset(seed=None, options={"init_state": 0})
    raw = env.unwrapped
    sim = raw.sim_env
    assert impossible(raw) == ""
    adr = sim.free_qpos["plate"]
    sim.sim.data.qpos[adr + 3: adr + 7] = [0.0, 1.0, 0.0, 0.0]  # upside down
    sim.sim.forward()
    assert impossible(raw) == "plate tipped over"
    sim.sim.data.qpos[adr: adr + 3] = [0.0, 0.9, 0.5]  # beyond the table's edge, on the floor
    sim.sim.forward()
    assert impossible(raw) == "plate off the table"
    env.close()


def test_the_report_section(tmp_path, goal_policy):
    rows = expert_report.run_takeover(("libero_goal", 4, 1, (8, 16), "nominal", "fp"))
    assert [r[:3] for r in rows] == [("libero_goal", "press_the_button", 8), ("libero_goal", "press_the_button", 16)]
    assert all(r[4] == "success" for r in rows)
    args = argparse.Namespace(takeover=[8, 16], states=1, chains=0, suites=["libero_goal"], workers=1, policy="fp")
    out = tmp_path / "experts.md"
    out.write_text("# Scripted experts\n\nthe sweep\n\n## Chains\n\nchain rows\n")
    expert_report.write_section(out, expert_report.takeover_section(rows, args, 1.0))
    expert_report.write_section(out, expert_report.takeover_section(rows, args, 2.0))  # replaced, not added
    text = out.read_text()
    assert text.count("## Takeover") == 1 and "chain rows" in text and "(2 s)" in text
    assert "| libero_goal | 8 | 1 | 0 | 0 | 1 | 1 | 100% |" in text


def test_an_expert_made_mid_episode_takes_over_and_one_made_at_reset_does_not():
    env = envs.make("libero_goal", task=4)
    rollout(env, lambda obs: np.zeros(7), seed=0, init_state=0, max_steps=3)
    mid = Expert(env.unwrapped)
    mid.act(None)
    env.reset(seed=0, options={"init_state": 0})
    fresh = Expert(env.unwrapped)
    fresh.act(None)
    env.close()
    assert mid.takeover and not fresh.takeover


def test_a_wrist_past_its_range_turns_back_without_recursing():
    # A hand a policy left with the last joint near its limit: the turn to heading 0 that
    # guards the wrist is itself not guarded again (it used to recurse without end).
    env = envs.make("libero_goal", task="open_the_top_drawer_of_the_cabinet")
    rollout(env, lambda obs: np.zeros(7), seed=0, init_state=0, max_steps=2)
    sim = env.unwrapped.sim_env
    j = sim.robots[0]._ref_joint_pos_indexes[-1]
    sim.sim.data.qpos[j] = -2.6
    sim.sim.forward()
    expert = Expert(env.unwrapped, takeover=True)
    expert._fresh = True
    assert not expert._wrist_ok(0.0)
    actions = list(expert.move(sim.eef_pos(), 0.0, max_steps=5))
    env.close()
    assert actions and all(np.isfinite(a).all() for a in actions)
