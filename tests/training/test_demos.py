"""The demo writer: a readable robomimic-style HDF5 file, interruption-safe appends, labels."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from prigo_harness.training import demos


def write(tmp_path, *extra):
    argv = ["--suite", "libero_goal", "--tasks", "press_the_button", "--episodes", "1",
            "--out", str(tmp_path), "--no-progress", *extra]
    assert demos.main(argv) == 0
    return tmp_path / "libero_goal.hdf5"


def test_demo_file_layout_and_append(tmp_path):
    path = write(tmp_path, "--no-labels")
    path = write(tmp_path, "--no-labels")  # a second run appends
    with h5py.File(path, "r") as f:
        data = f["data"]
        assert sorted(data) == ["demo_0", "demo_1"]
        assert json.loads(data.attrs["env_args"])["env_name"] == "prigo/libero_goal-v0"
        g = data["demo_0"]
        n = g.attrs["num_samples"]
        assert g["actions"].shape == (n, 7) and g["states"].shape[0] == n
        assert g["rewards"].shape == (n,) and g["dones"][-1] == 1 and g["dones"][:-1].sum() == 0
        assert g["obs/object_state"].shape[0] == n
        assert g.attrs["instruction"] == "press the button" and g.attrs["success"]
        assert data.attrs["total"] == sum(data[k].attrs["num_samples"] for k in data)


def test_demo_labels_from_core(tmp_path):
    pytest.importorskip("prigo_harness._core")
    from prigo_harness import method
    from prigo_harness.vocabulary import CLASS_NAMES, DEFAULT_THRESHOLDS

    path = write(tmp_path)
    with h5py.File(path, "r") as f:
        labels = f["data/demo_0/labels"][:]
        actions = f["data/demo_0/actions"][:]
        intended = f["data/demo_0/intended_actions"][:]
        thresholds = json.loads(f["data"].attrs["label_thresholds"])
        assert json.loads(f["data"].attrs["labels_taxonomy"]) == list(CLASS_NAMES)
        assert f["data"].attrs["labels_from"] == "intended"
        noise = float(f["data/demo_0"].attrs["noise"])
    assert thresholds == DEFAULT_THRESHOLDS._asdict()
    # The executed actions are the intended ones plus the arm noise (the gripper is not noised).
    assert intended.shape == actions.shape and noise > 0
    arm = actions[:, :6] - intended[:, :6]
    assert 0.5 * noise < arm.std() < 1.5 * noise and np.array_equal(actions[:, 6], intended[:, 6])
    # The stored labels are Eq. 2 of the intended actions (the gripper's +1 closes).
    expected = method.hard_labels(intended.astype(np.float64), **thresholds, gripper="close_positive")
    assert labels.dtype == np.uint8 and labels.tolist() == expected.tolist()
    # Pressing the button is mostly a forward move: push is the commonest label.
    assert np.bincount(labels, minlength=8).argmax() == CLASS_NAMES.index("push")


def test_labels_from_executed_and_read_back(tmp_path):
    pytest.importorskip("prigo_harness._core")
    from prigo_harness import method
    from prigo_harness.errors import ConfigError
    from prigo_harness.training.train import read_demos
    from prigo_harness.vocabulary import DEFAULT_THRESHOLDS

    path = write(tmp_path, "--labels-from", "executed")
    with h5py.File(path, "r") as f:
        assert f["data"].attrs["labels_from"] == "executed"
        labels = f["data/demo_0/labels"][:]
        actions = f["data/demo_0/actions"][:]
    expected = method.hard_labels(actions.astype(np.float64), **DEFAULT_THRESHOLDS._asdict(), gripper="close_positive")
    assert labels.tolist() == expected.tolist()
    # The reader follows the file's attribute unless told otherwise.
    d = read_demos(path)
    assert d.labels_from == "executed" and np.array_equal(d.label_actions, d.actions)
    d = read_demos(path, labels_from="intended")
    assert d.labels_from == "intended" and not np.array_equal(d.label_actions, d.actions)
    with pytest.raises(ConfigError, match="label source"):
        read_demos(path, labels_from="noisy")
    # A file written before intended actions were recorded cannot give intended labels.
    with h5py.File(path, "a") as f:
        del f["data/demo_0/intended_actions"]
    with pytest.raises(ConfigError, match="no intended_actions"):
        read_demos(path, labels_from="intended")


def test_bad_arguments_raise_config_error(tmp_path):
    from prigo_harness.errors import ConfigError

    with pytest.raises(ConfigError, match="valid tasks"):
        demos.main(["--suite", "libero_goal", "--tasks", "nope", "--episodes", "1", "--out", str(tmp_path)])
    with pytest.raises(ConfigError, match="valid suites"):
        demos.main(["--suite", "nope", "--episodes", "1", "--out", str(tmp_path)])
