"""The policy environment (``.venv-policy``: torch, lerobot) seen from the tests.

The tests run in the harness environment and spawn the policy environment's Python for
everything that needs torch: a random-init tiny LeRobot DiffusionPolicy saved as a
``from_pretrained`` folder (no hub, no training), the fidelity check against LeRobot's
own sampling, and the server itself. This module imports no torch at module level (the
harness environment collects it for doctests); ``python tests/policy_env.py CMD ...``
runs the policy-side commands.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PYTHON = ROOT / ".venv-policy" / "bin" / "python"
#: libero_goal's objects' state: 24 values (the reference checkpoints' obs_dim 33 - 9).
ENV_DIM = 24
ENV = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1", "TOKENIZERS_PARALLELISM": "false",
       "WANDB_MODE": "disabled", "PYTHONPATH": str(ROOT / "harness")}


def available() -> bool:
    return PYTHON.exists()


_SKIPPED = ROOT / ".venv-policy.skipped"  # written by scripts/setup.sh when the disk is too small
SKIP_REASON = ("the policy environment .venv-policy was " + _SKIPPED.read_text().strip() if _SKIPPED.exists()
               else "the policy environment .venv-policy is absent (bash scripts/setup.sh creates it)")


def run(*args: str, timeout: float = 300) -> str:
    """``python tests/policy_env.py ARGS`` in the policy environment; its stdout."""
    out = subprocess.run([str(PYTHON), str(Path(__file__)), *args], capture_output=True, text=True, env=ENV, timeout=timeout)
    if out.returncode != 0:
        raise RuntimeError(f"policy env {args} failed ({out.returncode}):\n{out.stderr[-4000:]}")
    return out.stdout


@contextlib.contextmanager
def serve(*args: str, env: dict | None = None):
    """A server subprocess (``serve ... --port 0``): yields (process, url)."""
    proc = subprocess.Popen([str(PYTHON), "-m", "prigo_harness", "serve", "--port", "0", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env={**ENV, **(env or {})})
    try:
        line = proc.stdout.readline()
        while line and not line.startswith("serving "):  # LeRobot prints while it loads
            line = proc.stdout.readline()
        if not line.startswith("serving "):
            proc.kill()
            raise RuntimeError(f"server did not start: {line}{proc.stderr.read()[-4000:]}")
        yield proc, line.split(" on ")[-1].strip()
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait(10)
        proc.stdout.close()
        proc.stderr.close()


# ------------------------------------------------------- policy-side commands
def tiny_policy(scheduler: str = "DDIM", steps: int = 10, env_dim: int = ENV_DIM, seed: int = 0):
    """A random-init DiffusionPolicy (56 k parameters) with synthetic MIN_MAX stats, and
    its pre/post processors."""
    import numpy as np
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
    from lerobot.policies.factory import make_pre_post_processors

    torch.manual_seed(seed)
    cfg = DiffusionConfig(
        input_features={"observation.state": PolicyFeature(FeatureType.STATE, (9,)),
                        "observation.environment_state": PolicyFeature(FeatureType.ENV, (env_dim,))},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (7,))},
        down_dims=(16, 32), horizon=16, n_obs_steps=2, n_action_steps=8, device="cpu", diffusion_step_embed_dim=16,
        kernel_size=3, n_groups=4, noise_scheduler_type=scheduler, num_inference_steps=steps)
    rng = np.random.default_rng(seed)

    def stats(d):
        lo = rng.uniform(-1, 0, d)
        return {"min": torch.tensor(lo, dtype=torch.float32), "max": torch.tensor(lo + rng.uniform(0.5, 2, d), dtype=torch.float32)}

    policy = DiffusionPolicy(cfg)
    pre, post = make_pre_post_processors(cfg, dataset_stats={"observation.state": stats(9),
                                                             "observation.environment_state": stats(env_dim), "action": stats(7)})
    return policy, pre, post


#: The image size of the tiny vision policy (both cameras).
VISION_SIZE = 32


def tiny_vision_policy(seed: int = 0, size: int = VISION_SIZE):
    """A random-init vision DiffusionPolicy: LeRobot's ResNet-18 encoder (no pretrained
    weights), both LIBERO cameras at ``size`` px, a center crop, MEAN_STD image stats."""
    import numpy as np
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
    from lerobot.policies.factory import make_pre_post_processors

    torch.manual_seed(seed)
    image = PolicyFeature(FeatureType.VISUAL, (3, size, size))
    cfg = DiffusionConfig(
        input_features={"observation.state": PolicyFeature(FeatureType.STATE, (9,)),
                        "observation.images.image": image, "observation.images.image2": image},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (7,))},
        down_dims=(16, 32), horizon=16, n_obs_steps=2, n_action_steps=8, device="cpu", diffusion_step_embed_dim=16,
        kernel_size=3, n_groups=4, noise_scheduler_type="DDIM", num_inference_steps=10, crop_shape=(size - 4, size - 4),
        vision_backbone="resnet18", pretrained_backbone_weights=None, use_group_norm=True, spatial_softmax_num_keypoints=8)
    rng = np.random.default_rng(seed)

    def stats(d):
        lo = rng.uniform(-1, 0, d)
        return {"min": torch.tensor(lo, dtype=torch.float32), "max": torch.tensor(lo + rng.uniform(0.5, 2, d), dtype=torch.float32)}

    img = {"mean": torch.tensor(rng.uniform(0.3, 0.6, (3, 1, 1)), dtype=torch.float32),
           "std": torch.tensor(rng.uniform(0.1, 0.3, (3, 1, 1)), dtype=torch.float32)}
    policy = DiffusionPolicy(cfg)
    pre, post = make_pre_post_processors(cfg, dataset_stats={"observation.state": stats(9), "observation.images.image": img,
                                                             "observation.images.image2": img, "action": stats(7)})
    return policy, pre, post


def cmd_tiny_vision(out: str) -> None:
    policy, pre, post = tiny_vision_policy()
    policy.save_pretrained(out)
    pre.save_pretrained(out)
    post.save_pretrained(out)
    print(out)


def vision_fidelity() -> float:
    """Max |adapter chunk - LeRobot's generate_actions| of the tiny vision DP (DDIM-10),
    loaded back from LeRobot's own save_pretrained folder: images sent as the cameras
    render them (H x W x 3 uint8), LeRobot's side built by select_action's own steps
    (preprocess_observation, LiberoProcessorStep, the preprocessor, the camera stack,
    populate_queues)."""
    import tempfile

    import numpy as np
    import torch
    from lerobot.envs.utils import preprocess_observation
    from lerobot.policies.utils import populate_queues
    from lerobot.processor.env_processor import LiberoProcessorStep
    from lerobot.utils.constants import OBS_IMAGES

    from prigo_harness.policies.protocols import SamplingPolicyAdapter
    from prigo_harness.serving.lerobot_policy import LeRobotDiffusion

    with tempfile.TemporaryDirectory() as d, contextlib.redirect_stdout(sys.stderr):  # stdout is the checks' JSON
        cmd_tiny_vision(d)
        served = LeRobotDiffusion.load(d)
    policy, pre = served.model, served.preprocessor
    adapter = SamplingPolicyAdapter(served)
    rng = np.random.default_rng(3)
    keys = ("observation.images.image", "observation.images.image2")
    obs = [{"observation.state": rng.normal(size=9).astype(np.float32),
            **{k: rng.integers(0, 256, (VISION_SIZE, VISION_SIZE, 3), dtype=np.uint8) for k in keys}} for _ in range(3)]
    noise = rng.standard_normal((16, 7)).astype(np.float32)
    adapter.reset(obs[0])
    adapter.observe(obs[1])
    adapter.observe(obs[2])
    ours, _ = adapter.sample_chunk(obs[2], "", noise, 5)
    policy.reset()
    for o in obs:
        pixels = {k.removeprefix("observation.images."): o[k] for k in keys}
        batch = pre({"observation.state": torch.from_numpy(o["observation.state"]),
                     **LiberoProcessorStep().observation(preprocess_observation({"pixels": pixels}))})
        batch[OBS_IMAGES] = torch.stack([batch[k] for k in policy.config.image_features], dim=-4)
        policy._queues = populate_queues(policy._queues, batch)
    stacked = {k: torch.stack(list(policy._queues[k]), dim=1) for k in ("observation.state", OBS_IMAGES)}
    with torch.no_grad():
        theirs = served.postprocessor(policy.diffusion.generate_actions(stacked, noise=torch.from_numpy(noise)[None]))[0].numpy()
    return float(np.abs(ours[: len(theirs)] - theirs).max())


def cmd_tiny(out: str, scheduler: str = "DDIM", steps: str = "10") -> None:
    policy, pre, post = tiny_policy(scheduler, int(steps))
    policy.save_pretrained(out)
    pre.save_pretrained(out)
    post.save_pretrained(out)
    print(out)


def fidelity() -> dict:
    """Max |adapter chunk - LeRobot's generate_actions| (physical units) per sampler, from
    the same initial noise and, for DDPM, the same per-step noise: the core's stream for
    the seed, handed to diffusers' DDPMScheduler in place of its own draws."""
    import numpy as np
    import torch
    import diffusers.schedulers.scheduling_ddpm as ddpm_module
    from lerobot.policies.utils import populate_queues

    from prigo_harness import method
    from prigo_harness.policies.protocols import SamplingPolicyAdapter
    from prigo_harness.serving.lerobot_policy import LeRobotDiffusion

    rng = np.random.default_rng(1)
    result = {}
    for scheduler, steps in (("DDIM", 10), ("DDPM", 100)):
        policy, pre, post = tiny_policy(scheduler, steps)
        adapter = SamplingPolicyAdapter(LeRobotDiffusion.from_policy(policy, pre, post))
        worst = 0.0
        for episode in range(2):
            obs = [{"observation.state": rng.normal(size=9).astype(np.float32),
                    "observation.environment_state": rng.normal(size=ENV_DIM).astype(np.float32)} for _ in range(3)]
            noise, seed = rng.standard_normal((16, 7)).astype(np.float32), 7 + episode
            adapter.reset(obs[0])
            adapter.observe(obs[1])
            adapter.observe(obs[2])  # the queue: obs[1], obs[2]
            ours, _ = adapter.sample_chunk(obs[2], "", noise, seed)
            # LeRobot: its own queue through select_action's populate_queues, its own loop.
            policy.reset()
            for o in obs:
                batch = pre({k: torch.from_numpy(v) for k, v in o.items()})
                policy._queues = populate_queues(policy._queues, batch)
            stacked = {k: torch.stack(list(policy._queues[k]), dim=1) for k in o}
            n = 16 * 7
            draws = method.Sampler.flow_euler(steps=1).sample(lambda x, t: np.zeros_like(x), batch=steps, horizon=16, action_dim=7,
                                                            seed=seed, float32=False).sample
            it = iter(draws)
            original = ddpm_module.randn_tensor
            ddpm_module.randn_tensor = lambda shape, generator=None, device=None, dtype=None: torch.from_numpy(next(it)[None].astype(np.float32))
            try:
                with torch.no_grad():
                    theirs = post(policy.diffusion.generate_actions(stacked, noise=torch.from_numpy(noise)[None]))[0].numpy()
            finally:
                ddpm_module.randn_tensor = original
            assert draws.size == steps * n
            worst = max(worst, float(np.abs(ours[: len(theirs)] - theirs).max()))
        result[scheduler] = worst
    return result



def mapping() -> dict:
    """The core's timesteps against diffusers' for the schedulers LeRobot builds, and the
    refusal of a setting the core does not implement."""
    from diffusers import DDIMScheduler, DDPMScheduler

    from prigo_harness.errors import ConfigError
    from prigo_harness.serving.lerobot_policy import sampler_from

    out = {}
    for cls, steps in ((DDPMScheduler, 100), (DDPMScheduler, 20), (DDIMScheduler, 10)):
        sch = cls(num_train_timesteps=100, beta_schedule="squaredcos_cap_v2", clip_sample=True, prediction_type="epsilon")
        sch.set_timesteps(steps)
        out[f"{cls.__name__}-{steps}"] = [sampler_from(sch, steps).times, [float(t) for t in sch.timesteps]]
    try:
        sampler_from(DDIMScheduler(set_alpha_to_one=False), 10)
    except ConfigError as e:
        out["refused"] = str(e)
    return out


def cmd_checks() -> None:
    print(json.dumps({"fidelity": fidelity(), "mapping": mapping(), "vision": vision_fidelity()}))


def cmd_torch_example(noise_file: str) -> None:
    """The plain-torch example in-process (SamplingPolicyAdapter): its chunk for the noise."""
    import numpy as np

    from prigo_harness.policies.protocols import SamplingPolicyAdapter
    from prigo_harness.serving.torch_example import make

    p = SamplingPolicyAdapter(make())
    obs = {k: np.asarray(v, dtype=np.float32) for k, v in json.loads(Path(noise_file).read_text())["obs"].items()}
    noise = np.asarray(json.loads(Path(noise_file).read_text())["noise"], dtype=np.float32)
    p.reset(obs)
    print(json.dumps(p.sample_chunk(obs, "", noise, seed=4)[0].tolist()))


def cmd_dataset(root: str, repo_id: str) -> None:
    """An exported dataset as LeRobotDataset reads it: every frame's features, as JSON
    (images, decoded from their videos, as uint8 H x W x 3)."""
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    # PyAV decodes (torchcodec needs the system's FFmpeg libraries, which this image lacks).
    ds = LeRobotDataset(repo_id, root=root, video_backend="pyav")
    frames = [ds[i] for i in range(ds.num_frames)]
    keys = ("observation.state", "observation.environment_state", "action", "primitive", "episode_index",
            *(k for k in ("observation.images.image", "observation.images.image2") if k in ds.meta.features))
    for f in frames:  # decoded video frames are float C x H x W in [0, 1]
        for k in keys[5:]:
            f[k] = (f[k].permute(1, 2, 0) * 255).round().to(torch.uint8)
    print(json.dumps({"episodes": ds.num_episodes, "fps": ds.fps, "tasks": [f["task"] for f in frames],
                      **{k: torch.stack([f[k] for f in frames]).tolist() for k in keys}}))


# ------------------------------------------------------------------ fixtures
if __name__ == "__main__":
    commands = {"tiny": cmd_tiny, "tiny-vision": cmd_tiny_vision, "checks": cmd_checks, "torch-example": cmd_torch_example, "dataset": cmd_dataset}
    commands[sys.argv[1]](*sys.argv[2:])
else:  # under pytest, in the harness environment (the policy environment has no pytest)
    import pytest

    @pytest.fixture(scope="session")
    def tiny_lerobot(tmp_path_factory):
        """A random-init tiny LeRobot DP (DDIM-10) as a from_pretrained folder."""
        if not available():
            pytest.skip(SKIP_REASON)
        out = tmp_path_factory.mktemp("tiny_lerobot")
        run("tiny", str(out), "DDIM", "10")
        return out

    @pytest.fixture(scope="session")
    def tiny_vision(tmp_path_factory):
        """A random-init vision LeRobot DP (ResNet-18, both cameras at VISION_SIZE px)."""
        if not available():
            pytest.skip(SKIP_REASON)
        out = tmp_path_factory.mktemp("tiny_vision")
        run("tiny-vision", str(out))
        return out
