"""Suites as Gymnasium environments: registration, check_env, init states, determinism, bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import prigo_harness.envs as envs
import prigo_harness.envs.gym_env  # noqa: F401  (the class under test)
from prigo_harness.errors import ConfigError, NonFiniteError, ShapeError


@pytest.fixture(scope="module")
def goal_env():
    env = gym.make("prigo/libero_goal-v0", task="open_the_top_drawer_of_the_cabinet")
    yield env
    env.close()


@pytest.mark.parametrize("suite", envs.LIBERO_SUITES)
def test_registered_and_passes_check_env(suite):
    assert envs.env_id(suite) in gym.registry
    env = gym.make(envs.env_id(suite), task=0)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_info_and_spaces(goal_env):
    obs, info = goal_env.reset(seed=0, options={"init_state": 0})
    assert goal_env.observation_space.contains(obs)
    assert info["instruction"] == "open the top drawer of the cabinet"
    assert info["task"] == "open_the_top_drawer_of_the_cabinet"
    assert info["step_budget"] == 300 and info["is_success"] is False
    keys = goal_env.unwrapped.object_state_keys
    assert len(keys) == obs["object_state"].shape[0] and "cabinet_joint" in keys


def test_same_seed_and_actions_same_trajectory(goal_env):
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(25, 7)).astype(np.float32)

    def rollout():
        obs, _ = goal_env.reset(seed=3, options={"init_state": 7})
        traj = [np.concatenate([obs["object_state"], obs["robot0_eef_pos"]])]
        for a in actions:
            obs, *_ = goal_env.step(a)
            traj.append(np.concatenate([obs["object_state"], obs["robot0_eef_pos"]]))
        return np.array(traj)

    np.testing.assert_array_equal(rollout(), rollout())


def test_init_states_fixed_and_distinct(goal_env):
    a, _ = goal_env.reset(options={"init_state": 4})
    b, _ = goal_env.reset(seed=123, options={"init_state": 4})
    c, _ = goal_env.reset(options={"init_state": 5})
    np.testing.assert_array_equal(a["object_state"], b["object_state"])
    assert not np.allclose(a["object_state"], c["object_state"])
    # A second instance derives the same state from the seeds alone.
    other = envs.gym_env.SuiteEnv("libero_goal", 0)
    s1, s2 = goal_env.unwrapped.init_state(4), other.init_state(4)
    for n in s1.poses:
        np.testing.assert_array_equal(s1.poses[n], s2.poses[n])
    other.close()


def test_bad_actions_raise_typed_errors(goal_env):
    goal_env.reset(options={"init_state": 0})
    with pytest.raises(ShapeError):
        goal_env.step(np.zeros(6))
    with pytest.raises(ShapeError):
        goal_env.step(np.zeros((2, 7)))
    for bad in (np.nan, np.inf):
        a = np.zeros(7)
        a[2] = bad
        with pytest.raises(NonFiniteError):
            goal_env.step(a)


def test_bad_names_and_init_state_raise_config_error(goal_env):
    with pytest.raises(ConfigError, match="valid suites"):
        envs.gym_env.SuiteEnv("libero_nope")
    with pytest.raises(ConfigError, match="valid tasks"):
        gym.make("prigo/libero_goal-v0", task="fly_to_the_moon")
    with pytest.raises(ConfigError, match="out of range"):
        gym.make("prigo/libero_goal-v0", task=10)
    with pytest.raises(ConfigError, match="valid variants"):
        gym.make("prigo/libero_goal-v0", variant="weird")
    for bad in (60, -1, 2.5):  # 0..49 evaluation, 50..59 calibration states
        with pytest.raises(ConfigError, match=r"\[0, 60\)"):
            goal_env.reset(options={"init_state": bad})


def test_shifted_variant_adds_distractor_noise_and_wider_placement():
    nominal = envs.gym_env.SuiteEnv("libero_goal", 5)
    shifted = envs.gym_env.SuiteEnv("libero_goal", 5, variant="shifted")
    # The distractor (a ball) has its own key: object_state keeps the nominal layout, so a
    # policy trained on nominal scenes reads the same features (a run of the shifted
    # variant once failed on every episode with a longer object_state).
    (ball,) = shifted.suite.shifted.distractors
    assert shifted.object_state_keys == nominal.object_state_keys
    assert shifted.distractor_state_keys == [f"{ball.name}_{k}" for k in ("pos_x", "pos_y", "pos_z", "quat_x", "quat_y", "quat_z", "quat_w")]
    assert "distractor_state" not in nominal.observation_space.spaces
    o1, _ = shifted.reset(seed=0, options={"init_state": 0})
    o2, _ = shifted.reset(seed=1, options={"init_state": 0})
    assert o1["object_state"].shape == nominal.observation_space["object_state"].shape and o1["distractor_state"].shape == (7,)
    assert shifted.observation_space.contains(o1)
    assert not np.allclose(o1["object_state"], o2["object_state"])  # observation noise
    check_env(shifted)
    region = [o for o in nominal.task_spec.objects if o.name == "bowl"][0].region
    for i in range(5):
        x, y = shifted.init_state(i).poses["bowl"][:2]
        inside = region[0] <= x <= region[1] and region[2] <= y <= region[3]
        assert not inside  # beyond the demonstrations' range
    nominal.close()
    shifted.close()
