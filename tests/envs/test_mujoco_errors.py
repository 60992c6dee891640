"""MuJoCo's failures are episode errors, with native and robosuite stepping alike.

The env's model is compiled with a small memory arena (``<size memory=...>``): large
enough to build, reset and step the scene, too small once its objects are dropped into
each other and the table. Then MuJoCo drops constraints (``mjWARN_CNSTRFULL``, surfaced
in ``info["mujoco_warnings"]``) or, with a little more arena for constraints and so less
left for the solver's stack, overflows its stack (``mju_error``, raised as
SimulationError). Before native stepping caught it, that error ended the process
(MuJoCo's default handler calls ``exit(1)``): this test running on is the proof it no
longer does.
"""

from types import SimpleNamespace

import numpy as np
import pytest

from prigo_harness.envs.gym_env import SuiteEnv
from prigo_harness.envs.scene import SceneEnv, WarningCounts
from prigo_harness.errors import SimulationError

STEPPINGS = ("native", "robosuite")
# libero_goal task 0 (bowl, plate, cube) needs ~390 KB to build; the pile below ~610 KB.
WARN_ARENA = "450K"  # the pile's constraints do not fit: dropped, with a warning
ERROR_ARENA = "560K"  # they fit, the solver's scratch then does not: mj_stackAlloc fails
STACK_OVERFLOW = "simulation: MuJoCo error: mj_stackAlloc: out of memory, stack overflow"


@pytest.fixture(scope="module")
def envs(tmp_path_factory):
    """(arena, stepping) -> a libero_goal task-0 SuiteEnv whose model has that arena."""
    built = {}
    with pytest.MonkeyPatch.context() as mp:
        # MuJoCo appends each first warning to ./MUJOCO_LOG.TXT: keep it out of the repo.
        mp.chdir(tmp_path_factory.mktemp("mujoco_log"))
        original = SceneEnv.edit_model_xml

        def make(arena, stepping):
            if (arena, stepping) not in built:
                # robosuite passes the model's XML through edit_model_xml before compiling it.
                with pytest.MonkeyPatch.context() as xml:
                    xml.setattr(SceneEnv, "edit_model_xml", lambda self, s: original(self, s).replace(
                        "<worldbody>", f'<size memory="{arena}"/><worldbody>', 1))
                    env = SuiteEnv("libero_goal", 0, stepping=stepping)
                assert env.stepping == stepping
                built[(arena, stepping)] = env
            return built[(arena, stepping)]

        yield make
    for env in built.values():
        env.close()


def start(env):
    """A normal episode start: reset and three steps, none of which warns."""
    _, info = env.reset(seed=0, options={"init_state": 0})
    assert "mujoco_warnings" not in info
    for _ in range(3):
        *_, info = env.step(np.zeros(7))
    assert "mujoco_warnings" not in info


def pile(env):
    """Every free object at the same point, 2 cm into the table top: ~170 contacts."""
    s = env.sim_env
    for adr in s.free_qpos.values():
        s.sim.data.qpos[adr : adr + 3] = [0.0, 0.0, 0.78]


@pytest.mark.parametrize("stepping", STEPPINGS)
def test_dropped_constraints_are_counted_in_info(envs, stepping):
    env = envs(WARN_ARENA, stepping)
    start(env)
    pile(env)
    seen = []
    for _ in range(3):
        *_, info = env.step(np.zeros(7))
        seen.append(info["mujoco_warnings"]["mjWARN_CNSTRFULL"])
    # Counts of the episode: they only grow (once per substep that dropped constraints).
    assert 0 < seen[0] <= seen[1] <= seen[2] <= 3 * 25, seen
    assert set(info["mujoco_warnings"]) == {"mjWARN_CNSTRFULL"}
    # A new episode starts from none.
    _, info = env.reset(seed=0, options={"init_state": 0})
    assert "mujoco_warnings" not in info


def test_both_steppings_count_the_same_warnings(envs):
    counts = []
    for stepping in STEPPINGS:
        env = envs(WARN_ARENA, stepping)
        start(env)
        pile(env)
        for _ in range(3):
            *_, info = env.step(np.zeros(7))
        counts.append(info["mujoco_warnings"])
    assert counts[0] == counts[1]


@pytest.mark.parametrize("stepping", STEPPINGS)
def test_a_mujoco_error_is_a_simulation_error_then_a_reset_works(envs, stepping):
    env = envs(ERROR_ARENA, stepping)
    start(env)
    pile(env)
    with pytest.raises(SimulationError) as err:
        env.step(np.zeros(7))
    assert str(err.value).startswith(STACK_OVERFLOW), str(err.value)
    # The MjData is mid-step: stepping on is refused, naming the cause.
    with pytest.raises(SimulationError, match="needs a reset.*mj_stackAlloc"):
        env.step(np.zeros(7))
    # A reset repairs it: a normal episode runs again.
    start(env)
    obs, *_ = env.step(np.zeros(7))
    assert all(np.all(np.isfinite(v)) for v in obs.values())


def test_both_steppings_raise_the_same_error(envs):
    messages = []
    for stepping in STEPPINGS:
        env = envs(ERROR_ARENA, stepping)
        start(env)
        pile(env)
        with pytest.raises(SimulationError) as err:
            env.step(np.zeros(7))
        messages.append(str(err.value))
        env.reset(seed=0, options={"init_state": 0})
    assert messages[0] == messages[1]
    assert messages[0].startswith(STACK_OVERFLOW)


@pytest.mark.parametrize("stepping", STEPPINGS)
def test_a_bad_qpos_is_a_warning(envs, stepping):
    # MuJoCo finds the NaN, warns and resets the data itself: the episode runs on from
    # the model's default pose, which only the warning tells.
    env = envs(WARN_ARENA, stepping)
    start(env)
    env.sim_env.sim.data.qpos[env.sim_env.free_qpos["bowl"]] = np.nan
    for _ in range(2):
        *_, info = env.step(np.zeros(7))
        assert info["mujoco_warnings"] == {"mjWARN_BADQPOS": 1}


def test_diverged_physics_also_needs_a_reset(envs, monkeypatch):
    env = envs(WARN_ARENA, "native")
    start(env)
    step = env.sim_env.step

    def diverging(action):
        out = step(action)
        env.sim_env.sim.data.qpos[0] = np.inf
        return out

    monkeypatch.setattr(env.sim_env, "step", diverging)
    with pytest.raises(SimulationError, match="diverged"):
        env.step(np.zeros(7))
    monkeypatch.undo()
    with pytest.raises(SimulationError, match="needs a reset.*diverged"):
        env.step(np.zeros(7))
    start(env)


def test_counters_reset_by_mujoco_itself_still_count():
    # MuJoCo zeroes every counter when it resets the data after a bad qacc; the counter
    # that caused it restarts at 1.
    def data(*numbers):
        return SimpleNamespace(warning=SimpleNamespace(number=np.array(numbers)))

    w = WarningCounts()
    w.start(data(0, 0, 0, 0, 0, 0, 0))
    assert w.counts() == {}
    w.update(data(0, 2, 0, 0, 0, 0, 0))
    w.update(data(0, 5, 1, 0, 0, 0, 0))
    w.update(data(0, 0, 0, 0, 0, 1, 0))
    assert w.counts() == {"mjWARN_CONTACTFULL": 5, "mjWARN_CNSTRFULL": 1, "mjWARN_BADQACC": 1}
    w.start(data(0, 0, 0, 0, 0, 0, 0))
    assert w.counts() == {}
