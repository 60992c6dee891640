"""The oracle target: the expert's intended actions from the current state, labelled by
the core, looked ahead in a scratch env that mirrors the episode's; the episode's own env
is never touched."""

import numpy as np
import pytest

from prigo_harness import envs, method
from prigo_harness.envs.experts import Expert
from prigo_harness.errors import ConfigError
from prigo_harness.policies.oracle import OraclePredictor
from prigo_harness.vocabulary import DEFAULT_THRESHOLDS as T


@pytest.fixture
def pair():
    env, scratch = envs.make("libero_goal", task=4), envs.make("libero_goal", task=4)
    yield env, scratch
    env.close()
    scratch.close()


def test_at_reset_the_oracle_labels_the_experts_own_next_actions(pair):
    env, scratch = pair
    obs, _ = env.reset(seed=0, options={"init_state": 2})
    state = env.unwrapped.sim_env.sim.get_state().flatten()
    oracle = OraclePredictor(env, scratch, horizon=16, taxonomy="full")
    oracle.reset(obs)
    target = oracle.predict(obs, "")
    # The episode's env is untouched by the look-ahead...
    assert np.array_equal(env.unwrapped.sim_env.sim.get_state().flatten(), state)
    # ...and the expert acting in it now does what the oracle foresaw.
    expert = Expert(env.unwrapped)
    actions = []
    for _ in range(16):
        a = expert.act(obs)
        actions.append(a)
        obs, *_ = env.step(a)
    want = method.hard_labels(np.array(actions, dtype=np.float64), trans=T.trans, rot=T.rot, grip=T.grip)
    assert oracle.last_labels.tolist() == want.tolist()
    assert np.array_equal(target.argmax(axis=1), want)
    assert np.allclose(target.max(axis=1), 0.95 + 0.05 / 8)


def test_flips_and_taxonomies(pair):
    env, scratch = pair
    obs, _ = env.reset(seed=0, options={"init_state": 0})
    clean = OraclePredictor(env, scratch, 16, "full")
    base = clean.predict(obs, "").argmax(axis=1)
    flipped = OraclePredictor(env, scratch, 16, "full", flip=1.0, seed=3)
    assert np.all(flipped.predict(obs, "").argmax(axis=1) != base)  # every position moved
    again = OraclePredictor(env, scratch, 16, "full", flip=0.5, seed=3).predict(obs, "")
    assert np.array_equal(again, OraclePredictor(env, scratch, 16, "full", flip=0.5, seed=3).predict(obs, ""))
    merged = OraclePredictor(env, scratch, 16, "no_push_pull").predict(obs, "")
    assert merged.shape == (16, 6)


def test_bad_settings_are_config_errors(pair):
    env, scratch = pair
    with pytest.raises(ConfigError, match="another env"):
        OraclePredictor(env, env, 16, "full")
    with pytest.raises(ConfigError, match="flip"):
        OraclePredictor(env, scratch, 16, "full", flip=1.5)
    with pytest.raises(ConfigError, match="smoothing"):
        OraclePredictor(env, scratch, 16, "full", smoothing=1.0)


@pytest.mark.parametrize("arm", ["oracle", "placebo"])
def test_a_target_arm_at_eta_0_runs_exactly_the_unguided_episodes(checkpoints, tmp_path, arm):
    # The oracle's and the placebo's targets change only where guidance steps: at eta 0 each
    # guided twin is its nopg twin (same init state and seed, so env seed and noise).
    from conftest import run_args

    from prigo_harness.run.records import RECORDS, read_records
    from prigo_harness.run.runner import main

    out = tmp_path / arm
    assert main(run_args(out, checkpoints, "--workers", "1", "--arms", f"nopg,pg,{arm}", "--guidance", "eta=0")) == 0
    recs = read_records(out / RECORDS)
    by = {(r["task"], r["arm"]): r for r in recs}
    assert len(recs) == 6 and not any("error" in r for r in recs)
    same = ("init_state", "seed", "success", "steps", "chunks", "label_hist")
    for task in (0, 3):
        nopg, guided = by[(task, "nopg")], by[(task, arm)]
        assert [guided[k] for k in same] == [nopg[k] for k in same]
        assert guided["timeline"]["labels"] == nopg["timeline"]["labels"]
        # The record holds the target's class and PANet's on every executed step.
        assert len(guided["timeline"][arm]) == len(guided["timeline"]["panet"]) == guided["steps"]
    md = (out / "tables" / "tables.md").read_text()
    assert f"| fp | w/ {arm} |" in md and f"McNemar p {arm} vs nopg [Holm] (pairs: won / lost)" in md
    assert ("online accuracy" in md) == (arm == "oracle")


def test_mid_episode_the_oracle_takes_over_where_the_episode_is():
    # "open the top drawer": approach, grasp the handle, pull; 60 steps in it is under way.
    env, scratch = envs.make("libero_goal", task=0), envs.make("libero_goal", task=0)
    obs, _ = env.reset(seed=0, options={"init_state": 1})
    expert = Expert(env.unwrapped)
    for _ in range(60):  # the expert itself brings the scene half way
        obs, _, terminated, _, _ = env.step(expert.act(obs))
        assert not terminated
    oracle = OraclePredictor(env, scratch, 16, "full")
    oracle.predict(obs, "")
    assert scratch.unwrapped.steps == env.unwrapped.steps == 60
    # A fresh expert taking over there acts like the one that got there (no restart from the top).
    labels = oracle.last_labels.tolist()
    actions = []
    for _ in range(16):
        a = expert.act(obs)
        actions.append(a)
        obs, *_ = env.step(a)
    going_on = method.hard_labels(np.array(actions, dtype=np.float64), trans=T.trans, rot=T.rot, grip=T.grip).tolist()
    agree = sum(a == b for a, b in zip(labels, going_on))
    env.close()
    scratch.close()
    assert agree >= 12, (labels, going_on)


def test_the_look_ahead_step_without_observations_has_the_same_physics():
    """step_unobserved (the oracle's look-ahead) skips the observables, not the physics:
    states and the expert's actions stay bit-identical to ordinary steps."""
    from prigo_harness.policies.oracle import copy_sim_state

    env, a, b = (envs.make("libero_object", task=3) for _ in range(3))
    env.reset(seed=0, options={"init_state": 2})
    for i in range(10):
        env.step(np.random.default_rng(i).uniform(-0.3, 0.3, 7))
    A, B = a.unwrapped, b.unwrapped
    copy_sim_state(env.unwrapped, A)
    copy_sim_state(env.unwrapped, B)
    ea, eb = Expert(A), Expert(B)
    assert B.sim_env.stepping == "native"
    for _ in range(20):
        x, y = np.asarray(ea.act(None)), np.asarray(eb.act(None))
        assert np.array_equal(x, y)
        A.sim_env.step(x)
        B.sim_env.step_unobserved(y)
        assert np.array_equal(A.sim_env.sim.get_state().flatten(), B.sim_env.sim.get_state().flatten())
    for e in (env, a, b):
        e.close()
