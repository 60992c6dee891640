"""The training commands end to end on a tiny synthetic HDF5 demo file."""

import json

import numpy as np
import pytest

from prigo_harness import _core, cli
from prigo_harness.policies import checkpoints
from prigo_harness.training.reference_report import confusion_tables
from prigo_harness.training.train import read_demos

h5py = pytest.importorskip("h5py")

TINY_POLICY = {"horizon": 8, "n_action_steps": 4, "text_dim": 8,
               "unet": {"down_dims": [16, 32], "time_embed_dim": 16, "n_groups": 4}}
TINY_PANET = {"width": 16, "heads": 2, "queries": 4, "qformer_layers": 1, "head_hidden": 32}


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("demos")
    rng = np.random.default_rng(0)
    with h5py.File(d / "libero_goal.hdf5", "w") as f:
        data = f.create_group("data")
        data.attrs["suite"] = "libero_goal"
        data.attrs["label_thresholds"] = json.dumps({"trans": 0.1, "rot": 0.15, "grip": 0.5})
        for k in range(6):
            g = data.create_group(f"demo_{k}")
            g.attrs["task"] = f"task_{k % 2}"
            g.attrs["instruction"] = ["open the drawer", "close the drawer"][k % 2]
            t = 12
            g.create_dataset("actions", data=rng.uniform(-1, 1, size=(t, 7)).astype(np.float32))
            obs = g.create_group("obs")
            for key, n in [("robot0_eef_pos", 3), ("robot0_eef_quat", 4), ("robot0_gripper_qpos", 2), ("object_state", 5),
                           ("robot0_joint_pos", 7)]:
                obs.create_dataset(key, data=rng.normal(size=(t, n)))
    return d


def test_read_demos_concatenates_episodes(demo_dir):
    d = read_demos(demo_dir / "libero_goal.hdf5", episodes_per_task=2)
    assert d.obs.shape == (48, 14) and d.actions.shape == (48, 7)
    assert d.episode_ends == [12, 24, 36, 48] and d.thresholds == (0.1, 0.15, 0.5)


def test_train_commands(demo_dir, tmp_path):
    out = tmp_path / "fp.json"
    assert cli.main(["train-policy", "--suite", "libero_goal", "--kind", "flow", "--demos", str(demo_dir), "--out", str(out),
                     "--steps", "4", "--batch-size", "8", "--config", json.dumps(TINY_POLICY), "--no-progress"]) == 0
    p = checkpoints.load_policy(out)
    assert p.kind == "flow" and checkpoints.meta(p)["info"]["suite"] == "libero_goal"
    # the checkpoint records its GEMM route; --gemm-kernels keeps gemm's kernels
    assert checkpoints.meta(p)["training"]["gemm"] == _core.training_route(True)
    old = tmp_path / "fp_gemm.json"
    assert cli.main(["train-policy", "--suite", "libero_goal", "--kind", "flow", "--demos", str(demo_dir), "--out", str(old),
                     "--steps", "4", "--batch-size", "8", "--config", json.dumps(TINY_POLICY), "--no-progress", "--gemm-kernels"]) == 0
    assert checkpoints.meta(checkpoints.load_policy(old))["training"]["gemm"] == "gemm" == _core.training_route(False)
    pn = tmp_path / "pn"
    assert cli.main(["train-panet", "--suite", "libero_goal", "--taxonomy", "no_hybrid", "--demos", str(demo_dir),
                     "--out", str(pn), "--steps", "4", "--batch-size", "8", "--config", json.dumps(TINY_PANET),
                     "--no-progress"]) == 0
    assert checkpoints.load_panet(pn).taxonomy == "no_hybrid"


def test_confusion_tables(tmp_path):
    ev = {"confusion": np.eye(8, dtype=int).tolist(), "class_names": ["x"] * 8, "accuracy": 1.0, "train_accuracy": 1.0,
          "n": 8, "errors": 0, "ambiguous_errors": 0, "accuracy_ambiguity_forgiven": 1.0}
    confusion_tables("libero_goal", ev, tmp_path)
    rows = (tmp_path / "libero_goal_confusion.csv").read_text().splitlines()
    assert rows[0].startswith("true \\ predicted,Idle") and rows[1].startswith("Idle,100.0,0.0")
    assert "| Pull+Rot. |" in (tmp_path / "libero_goal_confusion.md").read_text()


def test_missing_checkpoint_is_a_checkpoint_error(tmp_path):
    from prigo_harness.errors import CheckpointError

    with pytest.raises(CheckpointError):
        checkpoints.load_policy("libero_goal", "dp", root=tmp_path)


def test_build_reference_reuses_matching_panets_and_keeps_policies(demo_dir, tmp_path):
    from prigo_harness.training.build_reference import main as build

    ck = tmp_path / "ck"
    for kind in ("diffusion", "flow"):
        assert cli.main(["train-policy", "--suite", "libero_goal", "--kind", kind, "--demos", str(demo_dir), "--steps", "2",
                         "--batch-size", "8", "--config", json.dumps(TINY_POLICY), "--no-progress",
                         "--out", str(ck / "libero_goal" / ("dp" if kind == "diffusion" else "fp"))]) == 0
    args = ["--suites", "libero_goal", "--skip-demos", "--demos", str(demo_dir), "--out", str(ck), "--keep-policies",
            "--eval-states", "0", "--results", str(tmp_path / "res"), "--panet-dagger-episodes", "0", "--panet-steps", "2",
            "--no-progress", "--reuse"]
    assert build(args) == 0
    files = sorted((ck / "libero_goal").glob("*.safetensors"))
    assert len(files) == 5
    stamps = {f.name: f.stat().st_mtime_ns for f in files}
    report = (tmp_path / "res" / "reference.md").read_text()
    assert build(args) == 0  # same demos, same settings: nothing retrained
    assert {f.name: f.stat().st_mtime_ns for f in files} == stamps
    assert (tmp_path / "res" / "reference.md").read_text().split("\n", 3)[3] == report.split("\n", 3)[3]
    assert build([*args[:-1], "--panet-steps", "3", "--reuse"]) == 0  # PANet settings changed: PANets only
    changed = {f.name for f in files if f.stat().st_mtime_ns != stamps[f.name]}
    assert changed == {"panet_full.safetensors", "panet_no_push_pull.safetensors", "panet_no_hybrid.safetensors"}
    # Another GEMM route rounds differently: PANets trained on the other one are not reused.
    stamps = {f.name: f.stat().st_mtime_ns for f in files}
    assert build([*args[:-1], "--panet-steps", "3", "--gemm-kernels", "--reuse"]) == 0
    changed = {f.name for f in files if f.stat().st_mtime_ns != stamps[f.name]}
    other_route = _core.training_route(True) != _core.training_route(False)  # this CPU has AVX-512F
    assert changed == ({"panet_full.safetensors", "panet_no_push_pull.safetensors", "panet_no_hybrid.safetensors"} if other_route else set())
    assert checkpoints.meta(checkpoints.load_panet(ck / "libero_goal" / "panet_full"))["training"]["gemm"] == "gemm"


def test_train_does_not_import_build_reference():
    """build-reference imports train, not the other way round (no import cycle)."""
    import subprocess
    import sys

    code = "import sys, prigo_harness.training.train; print('prigo_harness.training.build_reference' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_build_reference_refuses_a_dagger_threshold_outside_0_1():
    from prigo_harness.errors import ConfigError
    from prigo_harness.training.build_reference import main as build

    for bad in ("1.5", "-0.1"):
        with pytest.raises(ConfigError, match="--dagger-below"):
            build(["--suites", "libero_goal", "--dagger-below", bad])


def test_build_policies_train_the_dp_for_its_own_steps(demo_dir, tmp_path):
    """--dp-steps: the DP trains for its own steps, FP for --policy-steps, and a rerun keeps
    both checkpoints (each matched against its own steps)."""
    from prigo_harness.training.policy_build import Recipe, _train

    r = Recipe(episodes=3, steps=2, snapshot_every=0, actions_from="executed", dp_steps=3)
    demos = str(demo_dir / "libero_goal.hdf5")
    dp = _train("libero_goal", "diffusion", demos, [], str(tmp_path / "dp"), r, False)
    fp = _train("libero_goal", "flow", demos, [], str(tmp_path / "fp"), r, False)
    assert (dp["steps"], fp["steps"]) == (3, 2)
    assert _train("libero_goal", "diffusion", demos, [], str(tmp_path / "dp"), r, False)["seconds"] == dp["seconds"]


def test_build_reference_refuses_dp_steps_below_one():
    from prigo_harness.errors import ConfigError
    from prigo_harness.training.build_reference import parse_args

    with pytest.raises(ConfigError, match="--dp-steps"):
        parse_args(["--dp-steps", "0"])
