"""export-lerobot end to end: a real scripted demo -> LeRobotDataset v3.0 (written by
the policy environment) -> read back by LeRobotDataset frame for frame -> two steps of
an unchanged lerobot-train -> its checkpoint served and sampled through RemotePolicy."""

import json
import subprocess

import numpy as np
import pytest
import policy_env

from prigo_harness import method
from prigo_harness.serving.client import RemotePolicy
from prigo_harness.serving.export import main as export
from prigo_harness.training.demos import main as write_demos
from prigo_harness.training.train import read_demos

pytestmark = pytest.mark.skipif(not policy_env.available(), reason=policy_env.SKIP_REASON)


def test_demos_export_load_train_and_serve(tmp_path):
    assert write_demos(["--suite", "libero_goal", "--tasks", "press_the_button", "--episodes", "1", "--out", str(tmp_path),
                        "--no-progress"]) == 0
    root = tmp_path / "ds"
    assert export(["--suite", "libero_goal", "--demos", str(tmp_path), "--out", str(root)]) == 0
    assert export(["--suite", "libero_goal", "--demos", str(tmp_path), "--out", str(root)]) == 2  # exists: refused

    got = json.loads(policy_env.run("dataset", str(root), "local/libero_goal"))
    d = read_demos(tmp_path / "libero_goal.hdf5")
    n = d.actions.shape[0]
    assert got["episodes"] == 1 and got["fps"] == 20 and got["tasks"] == ["press the button"] * n
    np.testing.assert_allclose(got["observation.state"], d.obs[:, :9], atol=1e-6)
    np.testing.assert_allclose(got["observation.environment_state"], d.obs[:, 9:], atol=1e-6)
    np.testing.assert_allclose(got["action"], d.actions, atol=1e-6)
    labels = method.hard_labels(d.label_actions, trans=d.thresholds[0], rot=d.thresholds[1], grip=d.thresholds[2])
    assert np.ravel(got["primitive"]).tolist() == labels.tolist() and len(set(labels.tolist())) > 1

    out = tmp_path / "train"
    train = subprocess.run(
        [str(policy_env.PYTHON.parent / "lerobot-train"), "--dataset.repo_id=local/libero_goal", f"--dataset.root={root}",
         "--policy.type=diffusion", "--policy.device=cpu", "--policy.push_to_hub=false", "--policy.down_dims=[16,32]",
         "--policy.diffusion_step_embed_dim=16", "--policy.n_groups=4", "--policy.noise_scheduler_type=DDIM",
         "--policy.num_inference_steps=10", "--batch_size=4", "--steps=2", "--save_freq=2", "--eval_freq=0",
         "--num_workers=0", "--wandb.enable=false", f"--output_dir={out}"],
        capture_output=True, text=True, env=policy_env.ENV, timeout=600)
    assert train.returncode == 0, train.stderr[-3000:]
    ckpt = out / "checkpoints" / "last" / "pretrained_model"
    with policy_env.serve("--lerobot", str(ckpt)) as (_, url):
        p = RemotePolicy(url)
        assert p.identity["checkpoint"] == str(ckpt) and p.identity["sampler"] == "ddim"
        obs = {"robot0_eef_pos": d.obs[0, :3], "robot0_eef_quat": d.obs[0, 3:7], "robot0_gripper_qpos": d.obs[0, 7:9],
               "object_state": d.obs[0, 9:]}
        p.reset(obs)
        chunk, _ = p.sample_chunk(obs, "press the button", np.zeros((16, 7), np.float32), seed=0)
    # MIN_MAX actions: a chunk stays inside the demos' action range (the clip at +-1).
    assert chunk.shape == (15, 7)
    assert np.all(chunk >= d.actions.min(0) - 1e-5) and np.all(chunk <= d.actions.max(0) + 1e-5)


def test_camera_export_is_a_video_dataset_lerobot_train_trains_a_vision_dp_on(tmp_path):
    from prigo_harness.serving.export import demo_images

    assert write_demos(["--suite", "libero_goal", "--tasks", "press_the_button", "--episodes", "1", "--out", str(tmp_path),
                        "--no-progress"]) == 0
    root = tmp_path / "ds"
    assert export(["--suite", "libero_goal", "--demos", str(tmp_path), "--out", str(root), "--cameras", "agentview,wrist",
                   "--image-size", "32"]) == 0
    got = json.loads(policy_env.run("dataset", str(root), "local/libero_goal"))
    rendered = demo_images(tmp_path / "libero_goal.hdf5", "libero_goal", ("agentview", "wrist"), 32, None)
    for key in ("observation.images.image", "observation.images.image2"):
        video = np.asarray(got[key], dtype=np.float64)
        assert video.shape == rendered[key].shape == (len(got["action"]), 32, 32, 3)
        # AV1 is lossy: the decoded frames are close to the rendered ones, not equal.
        assert np.abs(video - rendered[key]).mean() < 8, key
    assert export(["--suite", "libero_goal", "--demos", str(tmp_path), "--out", str(tmp_path / "x"), "--cameras", "front"]) == 2
    assert export(["--suite", "chains", "--demos", str(tmp_path), "--out", str(tmp_path / "y"), "--cameras", "wrist"]) == 2

    out = tmp_path / "train"
    train = subprocess.run(
        [str(policy_env.PYTHON.parent / "lerobot-train"), "--dataset.repo_id=local/libero_goal", f"--dataset.root={root}",
         "--policy.type=diffusion", "--policy.device=cpu", "--policy.push_to_hub=false", "--policy.down_dims=[16,32]",
         "--policy.diffusion_step_embed_dim=16", "--policy.n_groups=4", "--policy.noise_scheduler_type=DDIM",
         "--policy.num_inference_steps=10", "--policy.vision_backbone=resnet18", "--policy.pretrained_backbone_weights=null",
         "--policy.crop_shape=[28,28]", "--policy.use_group_norm=true", "--policy.spatial_softmax_num_keypoints=8",
         "--dataset.video_backend=pyav", "--batch_size=2", "--steps=2", "--save_freq=2", "--eval_freq=0", "--num_workers=0",
         "--wandb.enable=false",
         f"--output_dir={out}"],
        capture_output=True, text=True, env=policy_env.ENV, timeout=900)
    assert train.returncode == 0, train.stderr[-3000:]
    config = json.loads((out / "checkpoints" / "last" / "pretrained_model" / "config.json").read_text())
    assert set(config["input_features"]) >= {"observation.images.image", "observation.images.image2"}
