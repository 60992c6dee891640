"""Meta-World suites: registration, check_env, typed errors, Meta-World's own success
signal, its scripted experts, the stored task variations, and the core's 4-D layout
without rotation on real expert actions."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from prigo_harness import envs, errors, method
from prigo_harness.kinds.metaworld.expert import MetaWorldExpert
from prigo_harness.kinds.metaworld.tasks import variation
from prigo_harness.rollout import rollout
from prigo_harness.vocabulary import METAWORLD_SUITES

MW = method.ActionLayout.preset("metaworld")
ROTATION = [i for i, n in enumerate(method.class_names("full")) if "rotation" in n]


@pytest.fixture(scope="module")
def env():
    e = envs.make("metaworld_mt10", task="pick-place-v3")
    yield e
    e.close()


def test_registered_and_check_env(env):
    for suite in METAWORLD_SUITES:
        assert envs.env_id(suite) in gym.registry
    check_env(env.unwrapped, skip_render_check=True)
    assert env.action_space.shape == (4,) and env.observation_space.shape == (39,)
    assert gym.make("prigo/metaworld_mt50-v0", task="assembly-v3").unwrapped.task_spec.index == 0


def test_typed_errors(env):
    env.reset(options={"init_state": 0})
    with pytest.raises(errors.ShapeError):
        env.step(np.zeros(7))
    with pytest.raises(errors.NonFiniteError):
        env.step(np.array([0.0, np.nan, 0.0, 0.0]))
    with pytest.raises(errors.ConfigError, match="reach-v3"):
        envs.make("metaworld_mt10", task="reach-v2")
    with pytest.raises(errors.ConfigError):
        envs.make("metaworld_mt10", task=10)
    with pytest.raises(errors.ConfigError, match="stepping"):
        envs.make("metaworld_mt10", task=0, stepping="robosuite")
    with pytest.raises(errors.ConfigError, match="nominal"):
        envs.make("metaworld_mt10", task=0, variant="shifted")
    with pytest.raises(errors.ConfigError, match="max_path_length"):
        envs.make("metaworld_mt10", task=0, step_budget=501)
    with pytest.raises(errors.ConfigError):
        env.reset(options={"init_state": 50})


def test_step_past_the_budget_is_refused():
    e = envs.make("metaworld_mt10", task="reach-v3", step_budget=3).unwrapped
    with pytest.raises(errors.ConfigError, match="has not started"):
        e.step(np.zeros(4))
    out = rollout(e, lambda obs: np.zeros(4), seed=0, init_state=1)
    assert (out.steps, out.truncated, out.success) == (3, True, False)
    with pytest.raises(errors.ConfigError, match="step budget 3"):
        e.step(np.zeros(4))
    e.reset(options={"init_state": 1})
    e.step(np.zeros(4))  # a reset starts a new episode


def test_expert_succeeds_with_metaworlds_own_signal(env):
    expert = MetaWorldExpert(env, noise=0.05, seed=3)
    seen = []
    out = rollout(env, expert, seed=3, init_state=0, on_step=lambda t: seen.append(t.info["metaworld"]["success"]))
    assert out.success and out.terminated and out.reward == 1.0
    # Success is Meta-World's own info["success"], and it ends the episode at once.
    assert seen[-1] == 1.0 and not any(seen[:-1])
    assert np.all(np.abs(expert.intended) <= 1.0)


def test_init_states_are_the_benchmarks_variations(env):
    import metaworld

    bench = metaworld.MT10(seed=0)
    first = {}
    for t in bench.train_tasks:
        first.setdefault(t.env_name, []).append(t)
    raw = env.unwrapped.raw
    for i in (0, 7):
        raw.set_task(first["pick-place-v3"][i])
        want, _ = raw.reset()
        got, _ = env.reset(options={"init_state": i})
        np.testing.assert_array_equal(got, want)
    for name, tasks in first.items():
        import pickle

        np.testing.assert_array_equal(variation("metaworld_mt10", name, 49), pickle.loads(tasks[49].data)["rand_vec"])


def test_reset_seed_does_not_move_the_scene(env):
    a, _ = env.reset(seed=0, options={"init_state": 5})
    b, _ = env.reset(seed=1, options={"init_state": 5})
    np.testing.assert_array_equal(a, b)
    c, _ = env.reset(seed=0, options={"init_state": 6})
    assert not np.array_equal(a, c)


def test_labels_of_expert_actions_without_rotation(env):
    expert = MetaWorldExpert(env, noise=0.0)
    acts = []
    out = rollout(env, expert, seed=0, init_state=2, on_step=lambda t: acts.append(np.asarray(t.action, dtype=np.float64)))
    assert out.success
    a = np.stack(acts)
    full = method.hard_labels(a, trans=0.1, rot=0.15, grip=0.5, layout=MW)
    names = [method.class_names("full")[c] for c in full]
    # A pick-and-place: moves, then a grasp, and no rotation class ever.
    assert "grasp" in names and ("push" in names or "pull" in names)
    assert not set(full.tolist()) & set(ROTATION)
    assert np.array_equal(method.hard_labels(a, trans=0.1, rot=0.15, grip=0.5, layout=MW, taxonomy="no_hybrid"), full)
    merged = method.hard_labels(a, trans=0.1, rot=0.15, grip=0.5, layout=MW, taxonomy="no_push_pull")
    assert set(merged.tolist()) <= {0, 1, 2, 3}
    with pytest.raises(errors.ShapeError):
        method.hard_labels(np.zeros((5, 7)), trans=0.1, rot=0.15, grip=0.5, layout=MW)


@pytest.mark.parametrize("taxonomy", ["full", "no_push_pull", "no_hybrid"])
def test_soft_scores_and_gradient_without_rotation(taxonomy):
    rng = np.random.default_rng(0)
    chunk = rng.normal(0, 0.5, (2, 16, 4))
    names = method.class_names(taxonomy)
    out = [i for i, n in enumerate(names) if "rotation" in n]
    for scores, thr in (("paper", None), ("calibrated", (0.1, 0.15, 0.5))):
        p = method.soft_distribution(chunk, prev_width=[1.0, 0.0], temperature=0.5, taxonomy=taxonomy, scores=scores,
                                   thresholds=thr, layout=MW)
        assert p.shape == (2, 16, len(names)) and np.allclose(p.sum(-1), 1.0)
        assert np.all(p[..., out] == 0.0) and np.all(np.delete(p, out, axis=-1) > 0.0)
        target = np.full(len(names), 1.0 / len(names))  # mass on impossible classes is ignored
        loss, grad = method.guidance_loss_grad(chunk, target[None].repeat(2, 0), prev_width=[1.0, 0.0], temperature=0.5,
                                             taxonomy=taxonomy, scores=scores, thresholds=thr, layout=MW)
        assert np.all(np.isfinite(loss)) and grad.shape == chunk.shape and np.all(np.isfinite(grad))
        assert np.abs(grad[..., :3]).max() > 0


def test_layout_presets():
    assert (MW.dim, MW.rotation, MW.gripper, MW.forward, MW.gripper_convention) == (4, None, 3, 1, "close_positive")
    assert method.ActionLayout.preset("libero").rotation == (3, 4, 5) == method.ActionLayout().rotation
    assert method.ActionLayout(dim=4, rotation=None, gripper=3).has_rotation is False
    with pytest.raises(errors.ConfigError, match="metaworld"):
        method.ActionLayout.preset("sawyer")
    with pytest.raises(errors.ConfigError):
        method.ActionLayout(dim=4, gripper=3)  # the default rotation (3, 4, 5) does not fit in 4


def test_oracle_look_ahead_is_what_the_env_would_do():
    from prigo_harness.kinds.metaworld.oracle import MetaWorldOraclePredictor

    env, scratch = envs.make("metaworld_mt10", task="pick-place-v3"), envs.make("metaworld_mt10", task="pick-place-v3")
    oracle = MetaWorldOraclePredictor(env, scratch, horizon=16, taxonomy="no_push_pull", smoothing=0.0)
    expert = MetaWorldExpert(env)
    obs, _ = env.reset(options={"init_state": 4})
    oracle.reset(obs)
    for _ in range(30):
        obs, *_ = env.step(expert.act(obs))
    before = env.unwrapped.sim_state()
    target = oracle.predict(obs, "")
    np.testing.assert_array_equal(env.unwrapped.sim_state(), before)  # the episode's env is untouched
    looked = oracle.intended_actions()
    real = []
    for _ in range(16):
        a = expert.act(obs).astype(np.float64)
        real.append(a)
        obs, *_ = env.step(a)
    np.testing.assert_array_equal(looked, np.stack(real))
    assert np.array_equal(target.argmax(-1), oracle.last_labels) and set(oracle.last_labels.tolist()) <= {0, 1, 2, 3}
    env.close(), scratch.close()


def test_demos_train_a_panet_in_the_metaworld_layout(tmp_path):
    import h5py

    from prigo_harness import _core
    from prigo_harness.training import demos
    from prigo_harness.training.train import read_demos, train_panet

    assert demos.main(["--suite", "metaworld_mt10", "--tasks", "drawer-close-v3", "reach-v3", "--episodes", "1",
                       "--out", str(tmp_path), "--no-progress"]) == 0
    with h5py.File(tmp_path / "metaworld_mt10.hdf5") as f:
        g = f["data/demo_0"]
        assert f["data"].attrs["action_layout"] == "metaworld" and f["data"].attrs["labels_from"] == "intended"
        assert g["intended_actions"].shape == g["actions"].shape and g["actions"].shape[1] == 4
        labels = g["labels"][:]
        assert not set(labels.tolist()) & set(ROTATION)
        np.testing.assert_array_equal(labels, method.hard_labels(g["intended_actions"][:].astype(np.float64), trans=0.1,
                                                               rot=0.15, grip=0.5, layout=MW))
    d = read_demos(tmp_path / "metaworld_mt10.hdf5")
    assert d.obs.shape[1] == 39 and d.actions.shape[1] == 4 and d.layout == "metaworld"
    train_panet(d, "no_push_pull", tmp_path / "panet", steps=2, progress=False)
    panet = _core.PANet.load(str(tmp_path / "panet.json"))
    p = np.asarray(panet.predict(np.repeat(d.obs[None, :1], panet.n_obs_steps, axis=1), ["reach the goal position"]))
    out = [i for i, n in enumerate(method.class_names("no_push_pull")) if "rotation" in n]
    assert np.all(p[..., out] == 0.0) and np.allclose(p.sum(-1), 1.0, atol=1e-5)


def test_run_on_the_shipped_metaworld_checkpoints(tmp_path):
    """`run --suites metaworld_mt10`: the three arms paired on the shipped FP and PANet."""
    import json

    from prigo_harness.run.runner import main

    args = ["--suites", "metaworld_mt10", "--tasks", "0,2", "--episodes", "1", "--policies", "fp", "--step-budget", "16",
            "--arms", "nopg,pg,oracle", "--workers", "1", "--out", str(tmp_path), "--no-progress"]
    assert main(args) == 0
    recs = [json.loads(line) for line in (tmp_path / "records.jsonl").read_text().splitlines()]
    assert len(recs) == 6 and not any("error" in r for r in recs)
    for r in recs:
        assert r["steps"] == 16 and not any(r["label_hist"][c] for c in ROTATION)
        if r["arm"] == "oracle":
            assert set(r["timeline"]["oracle"]) <= {0, 1, 2, 3, 4}


@pytest.mark.timeout(120)
def test_training_variations_follow_the_tasks_own_reset_rules():
    """Training variations are drawn by the task's own reset (its rejection rules): a
    vector drawn from the reset space alone put reach-v3's goal next to its object, and
    the reset retried forever on it (build-reference hung in the MT10 demos)."""
    from prigo_harness.envs.spec import TRAINING_INIT_START

    for task in ("reach-v3", "pick-place-v3"):
        env = envs.make("metaworld_mt10", task)
        raw = env.unwrapped
        first = raw.init_state(TRAINING_INIT_START)
        np.testing.assert_array_equal(first, raw.init_state(TRAINING_INIT_START))  # seeded: reproducible
        assert not np.array_equal(first, raw.init_state(TRAINING_INIT_START + 1))
        for i in range(TRAINING_INIT_START, TRAINING_INIT_START + 40):
            env.reset(options={"init_state": i})
        env.close()
