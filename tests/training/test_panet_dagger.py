"""panet-dagger records the oracle arm's own episodes: each step carries the oracle's
look-ahead for its chunk position, the file scores a PANet offline as ``run`` scores the
oracle arm, and only training states are learned from."""

import h5py
import numpy as np
import pytest

from prigo_harness.errors import ConfigError
from prigo_harness.training import dagger, train
from prigo_harness.training.panet_dagger import PANET_DAGGER_START, chunk_target, main, online_accuracy, record_episode


def _record(out, *extra):
    return main(["--suite", "libero_goal", "--policies", "fp", "--tasks", "put_the_bowl_on_the_plate", "--episodes", "1",
                 "--step-budget", "40", "--out", str(out), "--no-progress", *extra])


def test_steps_carry_the_oracle_look_ahead_and_score_as_the_run_does(tmp_path):
    import dataclasses

    from prigo_harness.envs.spec import load_suite
    from prigo_harness.run.config import RunConfig
    from prigo_harness.run.episodes import EpisodeKey
    from prigo_harness.run.worker import Worker

    out = tmp_path / "pd.hdf5"
    assert _record(out) == 0
    with h5py.File(out, "r") as f:
        g = f["data/demo_0"]
        starts, oracle = np.asarray(g["chunk_start"]), np.asarray(g["oracle_labels"])
        assert int(g.attrs["init_state"]) == PANET_DAGGER_START and g.attrs["role"] == "training"
        assert f["data"].attrs["source"] == "panet_dagger"
        assert len(g["actions"]) == len(oracle) == 40 and np.flatnonzero(starts).tolist() == [0, 8, 16, 24, 32]
        assert f["data"].attrs["target"] == "chunk"
        intended = np.asarray(g["intended_actions"], dtype=np.float64)
        lookahead = np.asarray(g["lookahead_actions"], dtype=np.float64)
        executed = np.asarray(g["actions"], dtype=np.float64)
    # The same episode run again by the run's worker: its record's oracle timeline is the
    # file's, and the file's PANet score is the record's agreement of PANet with the oracle.
    cfg = dataclasses.replace(RunConfig(), suites=("libero_goal",), policies=("fp",), arms=("oracle",), step_budget=40)
    worker = Worker(cfg)
    try:
        task = load_suite("libero_goal").task("put_the_bowl_on_the_plate").index
        key = EpisodeKey("libero_goal", task, PANET_DAGGER_START, 0, "fp", "oracle", "full")
        ep, rec = record_episode(worker, key)
    finally:
        worker.close()
    assert rec["timeline"]["oracle"] == oracle.tolist()
    np.testing.assert_allclose(ep["lookahead_actions"], lookahead, atol=1e-6)  # the file stores f32
    np.testing.assert_allclose(ep["actions"], executed, atol=1e-6)
    assert not np.allclose(lookahead, executed)  # the oracle's look-ahead, not the policy's actions
    # --target chunk: every step of a chunk learns the look-ahead action of its most frequent class
    np.testing.assert_allclose(chunk_target(ep["lookahead_actions"], oracle, starts), intended, atol=1e-6)
    hits, steps = online_accuracy(out, "libero_goal")
    assert steps == 40
    assert hits == sum(int(p == o) for p, o in zip(rec["timeline"]["panet"], rec["timeline"]["oracle"]))


def test_a_rerun_appends_only_what_is_missing_and_never_mixes_targets(tmp_path):
    out = tmp_path / "pd.hdf5"
    assert _record(out) == 0
    assert _record(out) == 0
    with h5py.File(out, "r") as f:
        assert len(f["data"]) == 1
    with pytest.raises(ConfigError, match="--target chunk, not position"):
        _record(out, "--target", "position")


def test_the_chunk_target_is_the_look_ahead_action_of_the_chunks_most_frequent_class():
    look = np.arange(6, dtype=np.float64)[:, None] * np.ones((1, 7))
    labels = np.array([0, 3, 3, 5, 1, 1], dtype=np.uint8)
    starts = np.array([1, 0, 0, 1, 0, 0], dtype=np.uint8)
    out = chunk_target(look, labels, starts)
    assert out[:, 0].tolist() == [1, 1, 1, 4, 4, 4]  # class 3 first at step 1; class 1 first at step 4
    with pytest.raises(ConfigError, match="first step must start a chunk"):
        chunk_target(look, labels, np.zeros(6, dtype=np.uint8))


def test_evaluation_states_are_never_recorded_and_calibration_ones_never_learned(tmp_path):
    with pytest.raises(ConfigError, match="evaluation states are never recorded"):
        _record(tmp_path / "x.hdf5", "--first-init-state", "0")
    with pytest.raises(ConfigError):
        _record(tmp_path / "x.hdf5", "--first-init-state", "59", "--episodes", "2")  # 60: no init state of any role
    cal = tmp_path / "cal.hdf5"
    assert _record(cal, "--first-init-state", "50") == 0
    with pytest.raises(ConfigError, match="non-training init states \\[50\\]"):
        train.check_training_states(train.read_demos(cal, None, "intended"))
    train.check_training_states(train.read_demos(_recorded(tmp_path), None, "intended"))


def _recorded(tmp_path):
    out = tmp_path / "train.hdf5"
    assert _record(out) == 0
    return out


def test_the_policies_dagger_rounds_stay_below_panets():
    with pytest.raises(ConfigError, match="below 8"):
        dagger.main(["--suite", "libero_goal", "--policy", "unused.json", "--round", "8",
                     "--episodes", "1", "--out", "unused.hdf5"])


def test_train_panet_learns_the_extra_episodes_and_records_their_states(tmp_path):
    import json

    from prigo_harness.training import demos

    assert demos.main(["--suite", "libero_goal", "--tasks", "put_the_bowl_on_the_plate", "--episodes", "1",
                       "--out", str(tmp_path), "--no-progress"]) == 0
    pd = _recorded(tmp_path)
    out = tmp_path / "panet"
    assert train.main_panet(["--suite", "libero_goal", "--demos", str(tmp_path), "--extra-demos", str(pd), "--steps", "1",
                             "--out", str(out), "--no-progress"]) == 0
    with pytest.raises(ConfigError, match="not written by panet-dagger"):
        online_accuracy(tmp_path / "libero_goal.hdf5", "libero_goal")
    with pytest.raises(ConfigError, match="cannot read"):
        online_accuracy(tmp_path / "missing.hdf5", "libero_goal")
    info = json.loads(out.with_suffix(".json").read_text())["info"]
    assert info["episodes"] == 2
    assert info["training_states"]["init_states"]["put_the_bowl_on_the_plate"] == [1000, PANET_DAGGER_START]
