"""LeRobot's ``DiffusionPolicy`` as a :class:`~prigo_harness.policies.protocols.SamplingPolicy`
(server side: it needs torch and lerobot, i.e. the policy environment ``.venv-policy``).

What is LeRobot's and what is the core's:

* the denoiser is the policy's own conditional U-Net (``diffusion.unet``), conditioned as
  LeRobot conditions it (``diffusion._prepare_global_conditioning`` over the stacked
  observation history);
* the loop is the Rust core's DDPM or DDIM, configured from the policy's diffusers
  scheduler (beta schedule and range, train timesteps, prediction type, clipping,
  inference steps); a scheduler setting the core does not implement is refused, so a
  policy is never sampled differently from how it was trained without saying so;
* normalisation is the policy's pre/post processors (``make_pre_post_processors``): the
  observations go through the preprocessor, and the postprocessor's action
  unnormaliser (MIN_MAX, MEAN_STD or quantiles) becomes the affine map the guidance and
  the chunk use;
* the observation history is LeRobot's: a queue of ``n_obs_steps`` normalised
  observations, filled with copies of the first one of an episode; the chunk starts at
  the action of the current observation (``n_obs_steps - 1``), as ``select_action``'s.

* images (a vision DP: its ResNet encoder, crop and normalisation are the policy's own)
  arrive as the run's cameras render them (H x W x 3 uint8, robosuite's row order) and
  become the policy's input through LeRobot's ``preprocess_observation`` and its
  ``LiberoProcessorStep``, as in ``lerobot-eval`` on LIBERO, then the preprocessor; the
  cameras are stacked and queued as ``select_action`` stacks and queues them. The
  guidance target still comes from the harness's state-based PANet.

Unguided, from the same initial and per-step noise, a chunk equals LeRobot's own
``generate_actions(batch, noise=...)`` within 1e-5, state-only and vision policies alike
(``tests/serving/test_lerobot_policy.py``).
"""

from __future__ import annotations

import hashlib
import importlib.metadata as md
from collections import deque
from pathlib import Path
from typing import Any, Deque, Dict, Optional, Tuple

import numpy as np

from .. import _core, method
from ..errors import CheckpointError, ConfigError
from .observation import IMAGES

#: LeRobot's key of the stacked camera images (``lerobot.utils.constants.OBS_IMAGES``).
OBS_IMAGES = "observation.images"

#: diffusers scheduler settings the core's samplers implement (others are refused).
_SUPPORTED = {
    "DDPMScheduler": {"variance_type": "fixed_small", "thresholding": False, "timestep_spacing": "leading", "steps_offset": 0},
    "DDIMScheduler": {"set_alpha_to_one": True, "thresholding": False, "timestep_spacing": "leading", "steps_offset": 0},
}


def sampler_from(scheduler: Any, steps: int, kind: Optional[str] = None) -> method.Sampler:
    """The core's DDPM / DDIM with a diffusers scheduler's settings; ``kind`` ("ddpm" or
    "ddim") overrides the scheduler's own type, ``steps`` the inference steps."""
    name = type(scheduler).__name__
    if name not in _SUPPORTED:
        raise ConfigError(f"scheduler {name} is not one the core implements (DDPMScheduler, DDIMScheduler)")
    cfg = scheduler.config
    for key, want in _SUPPORTED[name].items():
        if key in cfg and cfg[key] != want:
            raise ConfigError(f"{name}.{key} = {cfg[key]!r}: the core implements only {want!r}")
    if cfg.get("trained_betas") is not None:
        raise ConfigError(f"{name}.trained_betas: explicit betas are not supported")
    opts = dict(num_train_timesteps=int(cfg["num_train_timesteps"]), beta_schedule=str(cfg["beta_schedule"]),
                beta_start=float(cfg["beta_start"]), beta_end=float(cfg["beta_end"]),
                prediction_type=str(cfg["prediction_type"]), clip_sample=bool(cfg["clip_sample"]),
                clip_sample_range=float(cfg["clip_sample_range"]), num_inference_steps=int(steps))
    kind = kind or ("ddpm" if name == "DDPMScheduler" else "ddim")
    if kind not in ("ddpm", "ddim"):
        raise ConfigError(f"a diffusion policy samples with ddpm or ddim, got {kind!r}")
    return method.Sampler.ddpm(**opts) if kind == "ddpm" else method.Sampler.ddim(**opts)


def affine_unnormalizer(postprocessor: Any, action_dim: int) -> Tuple[np.ndarray, np.ndarray]:
    """(scale, offset) with physical = normalised * scale + offset, from the
    postprocessor's action unnormaliser, exactly as it computes it."""
    from lerobot.configs.types import FeatureType, NormalizationMode
    from lerobot.processor import UnnormalizerProcessorStep

    steps = [s for s in postprocessor.steps if isinstance(s, UnnormalizerProcessorStep)]
    if len(steps) != 1:
        raise ConfigError(f"the postprocessor has {len(steps)} action unnormalisers, expected 1")
    step = steps[0]
    mode = step.norm_map.get(FeatureType.ACTION, NormalizationMode.IDENTITY)
    stats = {k: v.detach().double().cpu().numpy() for k, v in step._tensor_stats.get("action", {}).items()}
    ones, zeros = np.ones(action_dim), np.zeros(action_dim)
    if mode == NormalizationMode.IDENTITY or not stats:
        return ones, zeros
    if mode == NormalizationMode.MEAN_STD:
        return stats["std"], stats["mean"]
    lo, hi = {NormalizationMode.MIN_MAX: ("min", "max"), NormalizationMode.QUANTILES: ("q01", "q99"),
              NormalizationMode.QUANTILE10: ("q10", "q90")}[mode]
    denom = stats[hi] - stats[lo]
    denom = np.where(denom == 0, step.eps, denom)
    return denom / 2.0, stats[lo] + denom / 2.0


class LeRobotDiffusion:
    """A LeRobot ``DiffusionPolicy`` behind the SamplingPolicy protocol.

    Use :meth:`load` for a ``from_pretrained`` folder (what ``lerobot-train`` writes under
    ``checkpoints/<step>/pretrained_model``) or :meth:`from_policy` for a policy object.
    ``sampler`` ("ddpm" / "ddim") and ``steps`` override the checkpoint's scheduler.
    """

    kind = "diffusion"

    def __init__(self, policy: Any, preprocessor: Any, postprocessor: Any, sampler: Optional[str] = None,
                 steps: Optional[int] = None, checkpoint: Optional[str] = None, _shared: Optional[dict] = None) -> None:
        import torch

        self._torch = torch
        self.model, self.preprocessor, self.postprocessor = policy, preprocessor, postprocessor
        self.model.eval()
        cfg = policy.config
        self.horizon = int(cfg.horizon)
        self.action_dim = int(cfg.action_feature.shape[0])
        self.n_obs_steps = int(cfg.n_obs_steps)
        self.first_action = self.n_obs_steps - 1
        self.checkpoint = checkpoint
        self._sampler_args = (sampler, steps)
        self.schedule = sampler_from(policy.diffusion.noise_scheduler, steps or policy.diffusion.num_inference_steps, sampler)
        self.normalizer = affine_unnormalizer(postprocessor, self.action_dim)
        self.image_keys = tuple(cfg.image_features)
        unknown = sorted(set(self.image_keys) - set(IMAGES))
        if unknown:
            raise ConfigError(f"the policy's image features {unknown} are no camera the harness renders; it renders "
                              + ", ".join(f"{k} ({c})" for k, c in IMAGES.items()))
        self.observation_spec = {k: tuple(ft.shape) for k, ft in cfg.input_features.items()}
        self._shared = _shared if _shared is not None else {}
        self._queues: Dict[str, Deque[Any]] = {}

    @classmethod
    def load(cls, path: str, sampler: Optional[str] = None, steps: Optional[int] = None) -> "LeRobotDiffusion":
        from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
        from lerobot.policies.factory import make_pre_post_processors

        p = Path(path)
        if not (p / "config.json").is_file() or not (p / "model.safetensors").is_file():
            raise CheckpointError(f"{path} is not a LeRobot from_pretrained folder (config.json and model.safetensors)")
        policy = DiffusionPolicy.from_pretrained(str(p))
        policy.config.device = "cpu"
        pre, post = make_pre_post_processors(policy.config, pretrained_path=str(p))
        return cls(policy, pre, post, sampler, steps, checkpoint=str(p))

    @classmethod
    def from_policy(cls, policy: Any, preprocessor: Any, postprocessor: Any, **kwargs: Any) -> "LeRobotDiffusion":
        return cls(policy, preprocessor, postprocessor, **kwargs)

    def fork(self) -> "LeRobotDiffusion":
        """A twin over the same weights and processors with its own observation queue."""
        s, n = self._sampler_args
        return LeRobotDiffusion(self.model, self.preprocessor, self.postprocessor, s, n, self.checkpoint, self._shared)

    def identity(self) -> Dict[str, Any]:
        """What the manifest records: the weights' hash, the sampler, the libraries."""
        if "weights_sha256" not in self._shared:
            h = hashlib.sha256()
            for name, t in sorted(self.model.state_dict().items()):
                h.update(name.encode())
                h.update(t.detach().cpu().contiguous().numpy().tobytes())
            self._shared["weights_sha256"] = h.hexdigest()
            self._shared["parameters"] = int(sum(p.numel() for p in self.model.parameters()))
        versions = {}
        for pkg in ("lerobot", "torch", "diffusers", "numpy"):
            try:
                versions[pkg] = md.version(pkg)
            except md.PackageNotFoundError:
                versions[pkg] = "absent"
        versions["prigo"] = _core.__version__
        return {"policy": "lerobot/diffusion", "checkpoint": self.checkpoint, "weights_sha256": self._shared["weights_sha256"],
                "parameters": self._shared["parameters"], "sampler": self.schedule.kind, "steps": self.schedule.n_steps,
                "n_obs_steps": self.n_obs_steps, "horizon": self.horizon, "versions": versions}

    # ---------------------------------------------------------- observations
    def reset(self) -> None:
        self._queues = {}

    def _images(self, obs: Dict[str, np.ndarray]) -> Dict[str, Any]:
        """The observation's images as LeRobot's LIBERO eval hands them to a policy: its
        ``preprocess_observation`` (uint8 H x W x 3 -> float (1, 3, H, W) in [0, 1]) and
        then its ``LiberoProcessorStep`` (a 180 degree turn: the LIBERO datasets' orientation)."""
        from lerobot.envs.utils import preprocess_observation
        from lerobot.processor.env_processor import LiberoProcessorStep

        pixels = {k.removeprefix("observation.images."): np.ascontiguousarray(obs[k], dtype=np.uint8) for k in self.image_keys}
        return LiberoProcessorStep().observation(preprocess_observation({"pixels": pixels}))

    def _push(self, obs: Dict[str, np.ndarray]) -> None:
        torch = self._torch
        raw = {k: torch.from_numpy(np.asarray(obs[k], dtype=np.float32)) for k in self.observation_spec if k not in self.image_keys}
        if self.image_keys:
            raw.update(self._images(obs))
        batch = self.preprocessor(raw)
        keys = [k for k in self.observation_spec if k not in self.image_keys]
        if self.image_keys:  # select_action's stacking: one (B, cameras, C, H, W) entry, queued like the rest
            batch[OBS_IMAGES] = torch.stack([batch[k] for k in self.image_keys], dim=-4)
            keys.append(OBS_IMAGES)
        for k in keys:
            q = self._queues.setdefault(k, deque(maxlen=self.n_obs_steps))
            # LeRobot's populate_queues: the first observation of an episode fills the queue.
            q.extend([batch[k]] * (self.n_obs_steps - len(q)) if len(q) < self.n_obs_steps else [batch[k]])

    def observe(self, obs: Dict[str, np.ndarray]) -> None:
        self._push(obs)

    def condition(self, obs: Dict[str, np.ndarray], instruction: str) -> Any:
        if not self._queues:  # the episode's first chunk: obs is its first observation
            self._push(obs)
        batch = {k: self._torch.stack(list(q), dim=1) for k, q in self._queues.items()}
        with self._torch.inference_mode():
            return self.model.diffusion._prepare_global_conditioning(batch)

    def predict(self, cond: Any, sample: np.ndarray, t: float) -> np.ndarray:
        torch = self._torch
        x = torch.from_numpy(np.ascontiguousarray(sample, dtype=np.float32))
        with torch.inference_mode():
            ts = torch.full((x.shape[0],), int(round(t)), dtype=torch.long)
            out = self.model.diffusion.unet(x, ts, global_cond=cond.expand(x.shape[0], -1))
        return out.numpy()
