"""Disjoint init states: demos start from training states, checkpoints record what they
learned from, `run` refuses to evaluate on it; training resumes where it was stopped."""

import json
import shutil

import numpy as np
import pytest

from conftest import SUITE, TINY_POLICY, run_args
from prigo_harness.envs.spec import TRAINING_INIT_START, load_suite
from prigo_harness.errors import ConfigError
from prigo_harness.run.runner import main as run_main

h5py = pytest.importorskip("h5py")


def test_init_state_roles_and_ranges():
    s = load_suite(SUITE)
    assert [s.role_of(i) for i in (0, 49, 50, 59, TRAINING_INIT_START)] == [
        "evaluation", "evaluation", "calibration", "calibration", "training"]
    assert s.check_init_state(TRAINING_INIT_START + 5) == TRAINING_INIT_START + 5
    for bad in (60, 999, -1, True, 1.5):
        with pytest.raises(ConfigError, match="training"):
            s.check_init_state(bad)


def test_a_training_state_is_its_own_scene():
    from prigo_harness import envs

    env = envs.make(SUITE, 0)
    poses = lambda i: np.concatenate(list(env.unwrapped.init_state(i).poses.values()))  # noqa: E731
    assert not np.allclose(poses(0), poses(TRAINING_INIT_START))
    np.testing.assert_array_equal(poses(TRAINING_INIT_START), poses(TRAINING_INIT_START))  # seeded: reproducible
    env.reset(options={"init_state": TRAINING_INIT_START})
    env.close()


@pytest.fixture(scope="module")
def demos_file(tmp_path_factory):
    from prigo_harness.training import demos

    d = tmp_path_factory.mktemp("demos")
    assert demos.main(["--suite", SUITE, "--tasks", "press_the_button", "--episodes", "2", "--out", str(d), "--no-progress"]) == 0
    return d / f"{SUITE}.hdf5"


def test_demos_start_from_training_states_and_refuse_the_others(demos_file, tmp_path):
    from prigo_harness.training import demos

    with h5py.File(demos_file, "r") as f:
        assert [int(f["data"][k].attrs["init_state"]) for k in sorted(f["data"])] == [TRAINING_INIT_START, TRAINING_INIT_START + 1]
    for first in ("0", "55"):
        with pytest.raises(ConfigError, match="evaluation or calibration"):
            demos.main(["--suite", SUITE, "--tasks", "press_the_button", "--episodes", "1", "--out", str(tmp_path),
                        "--first-init-state", first, "--no-progress"])


def test_a_checkpoint_records_its_training_states_and_action_source(demos_file, tmp_path):
    from prigo_harness.policies.checkpoints import load_policy, meta
    from prigo_harness.training.train import read_demos, train_policy

    d = read_demos(demos_file, labels_from="intended").with_actions("intended")
    np.testing.assert_array_equal(d.actions, d.label_actions)
    p = train_policy(d, "flow", tmp_path / "fp", steps=2, batch_size=8, config=json.loads(TINY_POLICY), progress=False)
    info = meta(load_policy(tmp_path / "fp.json"))["info"]
    assert info["actions_from"] == "intended" and p.kind == "flow"
    assert info["training_states"] == {"recorded": True, "chains": [],
                                       "init_states": {"press_the_button": [TRAINING_INIT_START, TRAINING_INIT_START + 1]}}


def with_states(src, dst, states):
    """A copy of the checkpoint folder ``src`` whose checkpoints record ``states``."""
    shutil.copytree(src, dst)
    for path in (dst / SUITE).glob("*.json"):
        m = json.loads(path.read_text())
        m["info"] = {"training_states": states}
        path.write_text(json.dumps(m))
    return dst


def test_run_refuses_checkpoints_that_learned_an_evaluated_state(checkpoints, tmp_path, capsys):
    # run_args evaluates tasks 0 and 3 on init state 0.
    task0 = load_suite(SUITE).tasks[0].name
    over = with_states(checkpoints, tmp_path / "over", {"recorded": True, "init_states": {task0: [0, 1000]}, "chains": []})
    assert run_main(run_args(tmp_path / "refused", over, "--workers", "1", "--executor", "serial")) == 2
    assert "learned from states this run evaluates" in capsys.readouterr().err
    assert not (tmp_path / "refused").exists()
    out = tmp_path / "allowed"
    assert run_main(run_args(out, over, "--workers", "1", "--executor", "serial", "--allow-training-states")) == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["training_states"][f"{SUITE}/fp"] == {"training_states": "overlap", "training_overlap": [f"{task0}: init states [0]"]}
    assert man["runtime"]["allow_training_states"] is True
    # Disjoint training states: the run goes on and says so; unrecorded ones are named.
    ok = with_states(checkpoints, tmp_path / "ok", {"recorded": True, "init_states": {task0: [1000]}, "chains": []})
    assert run_main(run_args(tmp_path / "disjoint", ok, "--workers", "1", "--executor", "serial")) == 0
    man = json.loads((tmp_path / "disjoint" / "manifest.json").read_text())
    assert set(v["training_states"] for v in man["training_states"].values()) == {"disjoint"}
    assert run_main(run_args(tmp_path / "legacy", checkpoints, "--workers", "1", "--executor", "serial")) == 0
    man = json.loads((tmp_path / "legacy" / "manifest.json").read_text())
    assert man["training_states"][f"{SUITE}/panet_full"] == {"training_states": "unrecorded"}


def test_chain_checkpoints_overlap_by_chain_or_by_scene_state():
    from prigo_harness.run.training_states import overlap

    learned = {"recorded": True, "init_states": {"open_drawer": [1000, 1001]}, "chains": [998, 999]}
    assert overlap(learned, {"*": {0}}, set(range(5))) == []
    assert overlap(learned, {"*": {0}}, set(range(1000))) == ["chains [998, 999]"]
    assert overlap({**learned, "init_states": {"open_drawer": [0]}}, {"*": {0}}, set()) == ["open_drawer: init states [0]"]


def test_a_stopped_training_resumes_to_the_same_weights(demos_file, tmp_path):
    from prigo_harness.policies.checkpoints import load_policy
    from prigo_harness.training.train import read_demos, state_path, train_policy

    d = read_demos(demos_file)
    cfg = json.loads(TINY_POLICY)
    whole = train_policy(d, "flow", tmp_path / "whole", steps=120, batch_size=8, config=cfg, progress=False, state_every=25)
    assert not state_path(tmp_path / "whole").exists()

    from prigo_harness import _core

    def stop(step, loss):
        if step >= 100:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _core.train_policy(d.obs, d.actions, d.episode_ends, d.instructions, kind="flow", out=str(tmp_path / "cut"), steps=120,
                           batch_size=8, config=TINY_POLICY, progress=stop, info=d.info(), state=str(state_path(tmp_path / "cut")),
                           state_every=25)
    assert state_path(tmp_path / "cut").exists() and not (tmp_path / "cut.json").exists()
    resumed = train_policy(d, "flow", tmp_path / "cut", steps=120, batch_size=8, config=cfg, progress=False, state_every=25)
    obs = np.repeat(d.obs[:1], 2, axis=0)[None]
    a, _ = load_policy(tmp_path / "whole.json").sample_chunk(obs, ["press the button"], seed=3)
    b, _ = load_policy(tmp_path / "cut.json").sample_chunk(obs, ["press the button"], seed=3)
    np.testing.assert_array_equal(a, b)
    assert whole.kind == resumed.kind


def test_a_chain_checkpoint_selected_on_an_evaluated_chain_is_refused():
    """build-reference selects the chains' checkpoints on whole chains (700-749): a run
    evaluating one of them with such a checkpoint measures on its selection data."""
    from types import SimpleNamespace

    from prigo_harness.run.config import RunConfig
    from prigo_harness.run.training_states import check

    info = {"training_states": {"recorded": True, "init_states": {}, "chains": [999]}, "selection": {"chains": [700, 701]}}
    model = SimpleNamespace(meta_json=json.dumps({"info": info}))
    assert check(RunConfig(n_chains=700), "chains", "fp", model, allow=False) == {"training_states": "disjoint"}
    with pytest.raises(ConfigError, match=r"selected on chains \[700\]"):
        check(RunConfig(n_chains=701), "chains", "fp", model, allow=False)
    assert check(RunConfig(n_chains=702), "chains", "fp", model, allow=True)["training_overlap"] == ["selected on chains [700, 701]"]
