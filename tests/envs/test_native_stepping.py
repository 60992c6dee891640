"""Native stepping (the OSC_POSE control step in the Rust core) against robosuite's own.

The full proof (experts' success on 50 init states per suite) is
``python -m prigo_harness verify-stepping`` (results/stepping_equality.md); these tests
check one step, 200-step paths and the typed errors on every suite.
"""

import mujoco
import numpy as np
import pytest

from prigo_harness import _core
from prigo_harness.kinds.chains.env import ChainEnv
from prigo_harness.envs.experts import Expert
from prigo_harness.envs.gym_env import SuiteEnv
from prigo_harness.envs.native_stepping import NativeStepping, stepper_kwargs, unsupported_reason
from prigo_harness.errors import ConfigError, NonFiniteError, ShapeError, SimulationError
from prigo_harness.tools.verify_stepping import FreeSpaceRandom, copy_state
from prigo_harness.vocabulary import CHAIN_SUITE, SUITES


def make(suite, stepping, task=0):
    if suite == CHAIN_SUITE:
        return ChainEnv(0, stepping=stepping)
    return SuiteEnv(suite, task, stepping=stepping)


@pytest.fixture(scope="module", params=SUITES)
def pair(request):
    a, b = make(request.param, "robosuite"), make(request.param, "native")
    assert (a.stepping, b.stepping) == ("robosuite", "native")
    yield a, b
    a.close()
    b.close()


def test_native_is_the_default_where_supported():
    env = SuiteEnv("libero_goal", 0)
    assert env.stepping == "native" and unsupported_reason(env.sim_env) is None
    env.close()


def test_one_step_from_the_same_state_matches_within_1e9(pair):
    a, b = pair
    rng = np.random.default_rng(1)
    a.reset(seed=0, options={"init_state": 2})
    b.reset(seed=0, options={"init_state": 2})
    worst = 0.0
    for i in range(6):
        copy_state(a, b)
        act = rng.uniform(-1, 1, 7)
        if i == 3:
            act[3:6] = 0.0  # zero rotation: robosuite's identity-quaternion branch
        oa, *_ = a.step(act)
        ob, *_ = b.step(act)
        d = a.sim_env.sim.data, b.sim_env.sim.data
        worst = max(worst, np.abs(d[0].qpos - d[1].qpos).max(), np.abs(d[0].qvel - d[1].qvel).max())
        for k in oa:
            np.testing.assert_allclose(ob[k], oa[k], rtol=0, atol=1e-9, err_msg=k)
    # Only floating-point order differs (measured ~1e-15).
    assert worst <= 1e-9, worst


def _eef_path(env, agent, steps=200, init=0):
    env.reset(seed=0, options={"init_state": init})
    agent = agent(env)
    path, success = [], False
    for _ in range(steps):
        _, _, term, trunc, info = env.step(agent.act())
        path.append(env.sim_env.eef_pos())
        success = success or info["is_success"]
        if term or trunc:
            break
    return np.array(path), success


@pytest.mark.parametrize("agent", ["free_random", "expert"])
def test_200_step_paths_stay_within_1mm(pair, agent):
    # Random actions that keep the hand in free space, and the closed-loop expert.
    # (Random actions that hit the table and objects are chaotic in MuJoCo itself: a 1e-14
    # nudge of robosuite's own state moves the hand by millimetres; verify-stepping
    # reports that case beside its baseline.)
    a, b = pair
    noise = np.random.default_rng(2).uniform(-1, 1, (200, 7))
    make = (lambda env: FreeSpaceRandom(env, noise)) if agent == "free_random" else Expert
    pa, sa = _eef_path(a, make, init=1)
    pb, sb = _eef_path(b, make, init=1)
    assert len(pa) == len(pb) and sa == sb
    assert np.linalg.norm(pa - pb, axis=1).max() < 1e-3


def test_rebuilds_after_robosuite_replaces_the_controller():
    env = SuiteEnv("libero_goal", 0, stepping="native")
    env.reset(options={"init_state": 0})
    env.step(np.zeros(7))
    first = env.sim_env.native.stepper
    robot = env.sim_env.robots[0]
    robot._load_controller()  # what robosuite does on a hard reset
    env.reset(options={"init_state": 0})
    env.step(np.zeros(7))
    assert env.sim_env.native.stepper is not first
    env.close()


def test_unknown_stepping_is_a_config_error():
    with pytest.raises(ConfigError, match="valid: auto, native, robosuite"):
        SuiteEnv("libero_goal", 0, stepping="fast")


def test_unsupported_config_refuses_native_and_auto_falls_back():
    env = SuiteEnv("libero_goal", 0, stepping="robosuite")
    env.sim_env.lite_physics = False
    assert "lite_physics" in unsupported_reason(env.sim_env)
    with pytest.raises(SimulationError, match="lite_physics"):
        NativeStepping(env.sim_env)
    env.close()


@pytest.fixture(scope="module")
def scene():
    env = SuiteEnv("libero_goal", 0, stepping="native")
    env.reset(options={"init_state": 0})
    yield env
    env.close()


def test_stepper_rejects_objects_that_are_not_mujoco_structs(scene):
    kw = stepper_kwargs(scene.sim_env)
    data = scene.sim_env.sim.data._data
    with pytest.raises(ConfigError, match="MjModel and a mujoco.MjData"):
        _core.NativeStepper(12345, data, **kw)
    with pytest.raises(ConfigError):
        _core.NativeStepper(scene.sim_env.sim.model._model, np.zeros(10), **kw)


def test_stepper_rejects_data_of_another_model(scene):
    other = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><joint/><geom size='.1'/></body></worldbody></mujoco>")
    with pytest.raises(ConfigError, match="another MjModel"):
        _core.NativeStepper(other, scene.sim_env.sim.data._data, **stepper_kwargs(scene.sim_env))


@pytest.mark.parametrize("field,value,match", [
    ("qvel_index", [0, 1, 2, 3, 4, 5, 10_000], "qvel index 10000"),
    ("eef_site", 10_000, "site index 10000"),
    ("gripper_actuators", [0, 1], "distinct"),
    ("arm_actuators", [0, 1, 2, 3, 4, 5, 99], "outside the model"),
])
def test_stepper_rejects_indices_outside_the_model(scene, field, value, match):
    kw = stepper_kwargs(scene.sim_env)
    kw[field] = value
    with pytest.raises(ConfigError, match=match):
        _core.NativeStepper(scene.sim_env.sim.model._model, scene.sim_env.sim.data._data, **kw)


def test_stepper_rejects_wrong_lengths_and_non_finite_values(scene):
    s = _core.NativeStepper(scene.sim_env.sim.model._model, scene.sim_env.sim.data._data, **stepper_kwargs(scene.sim_env))
    assert s.mujoco_version == mujoco.mj_version()
    with pytest.raises(ConfigError, match="before set_action"):
        s.substeps(1)
    with pytest.raises(ShapeError, match="action: expected 7"):
        s.set_action([0.0] * 6, [0.0] * 7, [0.0, 0.0])
    with pytest.raises(ShapeError, match="kp: expected 6"):
        _core.NativeStepper(scene.sim_env.sim.model._model, scene.sim_env.sim.data._data, **{**stepper_kwargs(scene.sim_env), "kp": [1.0]})
    with pytest.raises(NonFiniteError):
        s.set_action([0.0, np.nan, 0, 0, 0, 0, 0], [0.0] * 7, [0.0, 0.0])
    with pytest.raises(ShapeError, match="cached controller state"):
        s.set_action([0.0] * 7, [0.0] * 7, [0.0, 0.0], [0.0] * 5)


def test_env_rejects_non_finite_actions_before_the_native_step(scene):
    qpos = scene.sim_env.sim.data.qpos.copy()
    with pytest.raises(NonFiniteError):
        scene.step(np.array([0, 0, np.inf, 0, 0, 0, 0.0]))
    np.testing.assert_array_equal(scene.sim_env.sim.data.qpos, qpos)


def test_verify_and_bench_commands_write_their_reports(tmp_path):
    from prigo_harness.bench import stepping as bench_stepping
    from prigo_harness.tools import verify_stepping

    eq = tmp_path / "eq.md"
    assert verify_stepping.main(["--suites", "libero_goal", "--expert-episodes", "2", "--one-step-states", "3",
                                 "--path-steps", "5", "--out", str(eq)]) == 0
    text = eq.read_text()
    assert "| libero_goal | 3 |" in text and "| libero_goal | 2 | 2 | 2 | yes |" in text
    bench = tmp_path / "bench.md"
    assert bench_stepping.main(["--suites", "libero_goal", "--steps", "5", "--rounds", "1", "--out", str(bench)]) == 0
    assert "| libero_goal | 5 |" in bench.read_text() and "look-ahead / native env step" in bench.read_text()


def test_observables_update_once_per_run_with_the_same_observations(monkeypatch):
    """advance_timers (the observables' timers alone, between the substeps where a sensor
    is read) gives every observation and every timer that robosuite's update at each
    substep gives."""
    def run():
        env = SuiteEnv("libero_goal", 1, stepping="native")
        obs, _ = env.reset(seed=0, options={"init_state": 3})
        rng = np.random.default_rng(0)
        seen = [obs]
        for _ in range(30):
            seen.append(env.step(rng.uniform(-1, 1, 7))[0])
        raw = env.unwrapped.sim_env
        timers = [(o._time_since_last_sample, o._sampled) for o in raw._observables.values()]
        env.close()
        return seen, timers

    fast = run()
    monkeypatch.setattr(NativeStepping, "advance_timers", lambda self, k: [self.env._update_observables() for _ in range(k)])
    every = run()
    assert fast[1] == every[1]
    for a, b in zip(fast[0], every[0]):
        assert a.keys() == b.keys()
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
