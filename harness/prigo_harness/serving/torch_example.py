"""A plain-torch policy behind :class:`~prigo_harness.policies.protocols.SamplingPolicy`:
the smallest thing a user writes to have the harness guide their own ``nn.Module``.

The module predicts the noise of a DDIM over a 16 x 7 chunk from the current state
features; the core runs the loop (and the guidance), the module only answers
``predict``. It is served as it is (``serve --policy
prigo_harness.serving.torch_example:make``) and usable in-process through
``SamplingPolicyAdapter`` (``tests/test_torch_example.py`` does both)::

    from prigo_harness.policies.protocols import SamplingPolicyAdapter
    policy = SamplingPolicyAdapter(TorchPolicy(EpsMLP(obs_dim=9 + 8)))
    policy.reset(obs)
    chunk, stats = policy.sample_chunk(obs, "open the drawer", noise, seed=0)

Its weights here are a seeded random init: train it like any ``nn.Module`` on
``(obs, noisy chunk, t) -> noise`` pairs (e.g. from ``export-lerobot``'s dataset).
"""

from __future__ import annotations

import hashlib
import importlib.metadata as md
from typing import Any, Dict, Optional, Tuple

import numpy as np

from .. import method
from .observation import ENV_STATE, STATE


def _torch():
    import torch

    return torch


def EpsMLP(obs_dim: int, horizon: int = 16, action_dim: int = 7, hidden: int = 256) -> Any:
    """epsilon(x_t, t, obs): an MLP over the flattened chunk, a sinusoidal time code and the obs."""
    torch = _torch()
    nn = torch.nn

    class _EpsMLP(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.horizon, self.action_dim = horizon, action_dim
            self.net = nn.Sequential(nn.Linear(horizon * action_dim + 16 + obs_dim, hidden), nn.Mish(),
                                     nn.Linear(hidden, hidden), nn.Mish(), nn.Linear(hidden, horizon * action_dim))

        def forward(self, x: Any, t: Any, obs: Any) -> Any:
            freqs = torch.exp(torch.arange(8, dtype=torch.float32) * (-np.log(1000.0) / 8))
            code = torch.cat([torch.sin(t[:, None] * freqs), torch.cos(t[:, None] * freqs)], dim=-1)
            h = torch.cat([x.flatten(1), code, obs.expand(x.shape[0], -1)], dim=-1)
            return self.net(h).view(-1, self.horizon, self.action_dim)

    return _EpsMLP()


class TorchPolicy:
    """Any ``module(x, t, obs) -> epsilon`` as a SamplingPolicy (and a ServedPolicy).

    Args:
        module: the network; called under ``torch.inference_mode``.
        env_dim: size of ``observation.environment_state`` (the objects' state).
        normalizer: (scale, offset) of the actions (physical = normalised * scale + offset).
        schedule: the core's sampler (default DDIM-10 over 100 train steps).
    """

    kind = "diffusion"
    n_obs_steps = 1

    def __init__(self, module: Any, env_dim: int = 8, horizon: int = 16, action_dim: int = 7,
                 normalizer: Optional[Tuple[np.ndarray, np.ndarray]] = None, schedule: Optional[method.Sampler] = None) -> None:
        self.module = module.eval()
        self.horizon, self.action_dim = horizon, action_dim
        self.normalizer = normalizer or (np.ones(action_dim), np.zeros(action_dim))
        self.schedule = schedule or method.Sampler.ddim(num_inference_steps=10)
        self.observation_spec = {STATE: (9,), ENV_STATE: (env_dim,)}

    def fork(self) -> "TorchPolicy":
        return TorchPolicy(self.module, self.observation_spec[ENV_STATE][0], self.horizon, self.action_dim,
                           self.normalizer, self.schedule)

    def identity(self) -> Dict[str, Any]:
        h = hashlib.sha256()
        for name, t in sorted(self.module.state_dict().items()):
            h.update(name.encode() + t.detach().cpu().numpy().tobytes())
        return {"policy": "torch/" + type(self.module).__name__, "weights_sha256": h.hexdigest(),
                "versions": {"torch": md.version("torch")}}

    def condition(self, obs: Dict[str, np.ndarray], instruction: str) -> Any:
        torch = _torch()
        return torch.from_numpy(np.concatenate([obs[STATE], obs[ENV_STATE]]).astype(np.float32))[None]

    def predict(self, cond: Any, sample: np.ndarray, t: float) -> np.ndarray:
        torch = _torch()
        with torch.inference_mode():
            x = torch.from_numpy(np.ascontiguousarray(sample, dtype=np.float32))
            return self.module(x, torch.full((x.shape[0],), float(t)), cond).numpy()


def make() -> TorchPolicy:
    """The example with a seeded random init (``serve --policy ...:make``)."""
    _torch().manual_seed(0)
    return TorchPolicy(EpsMLP(obs_dim=9 + 8))
