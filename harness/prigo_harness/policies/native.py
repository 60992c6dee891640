"""The native (candle) reference models behind the wrapper's protocols: a
:class:`~prigo_harness.policies.protocols.ChunkPolicy` over ``_core.NativePolicy`` and a
:class:`~prigo_harness.policies.wrapper.PrimitivePredictor` over ``_core.PANet``. Each keeps its
own observation history; ``fork()`` gives a twin with fresh history over the same
weights (for the other arm of a pair).

Example:
    >>> import numpy as np
    >>> from prigo_harness import envs
    >>> from prigo_harness.policies import checkpoints
    >>> from prigo_harness.policies.native import NativeChunkPolicy
    >>> policy = NativeChunkPolicy(checkpoints.load_policy("libero_goal", "fp"))
    >>> env = envs.make("libero_goal", task=0)
    >>> obs, info = env.reset(seed=0, options={"init_state": 0})
    >>> policy.reset(obs)
    >>> chunk, stats = policy.sample_chunk(obs, info["instruction"], np.zeros((16, 7)), seed=0)
    >>> chunk.shape, stats, policy.history.array().shape  # unguided: no guidance stats
    ((16, 7), {}, (2, 33))
    >>> env.close()
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from .. import _core, method
from .obs import PROPRIO_DIM, ObsHistory
from .protocols import Obs
from ..errors import ConfigError


class NativeChunkPolicy:
    """A native DP / FP policy; the whole sampling loop (guided or not) runs in Rust.

    Args:
        model: a loaded ``_core.NativePolicy``.
        sampler: "ddpm" or "ddim" for diffusion (default "ddim"), "euler" for flow.
        steps: denoising steps (defaults: DDPM 100, DDIM 10, Euler 10).
    """

    def __init__(self, model: "_core.NativePolicy", sampler: Optional[str] = None, steps: Optional[int] = None) -> None:
        self.model = model
        self.sampler = sampler
        self.steps = steps
        self.horizon = int(model.horizon)
        self.action_dim = int(model.action_dim)
        #: Actions of a chunk executed before the next is sampled, as trained.
        self.n_action_steps = int(model.n_action_steps)
        self.scale = np.asarray(model.action_scale, dtype=np.float64)
        self.offset = np.asarray(model.action_offset, dtype=np.float64)
        self.history = ObsHistory(model.n_obs_steps, model.obs_dim - PROPRIO_DIM)

    def fork(self) -> "NativeChunkPolicy":
        return NativeChunkPolicy(self.model, self.sampler, self.steps)

    def reset(self, obs: Obs) -> None:
        self.history.reset(obs)

    def observe(self, obs: Obs) -> None:
        self.history.push(obs)

    def sample_chunk(self, obs, instruction, noise, seed, guidance=None, target=None, prev_width=1.0):
        # The wrapper's noise is a standard normal in the policy's normalized space.
        chunk, stats = self.model.sample_chunk(
            self.history.array()[None],
            [instruction],
            sampler=self.sampler,
            steps=self.steps,
            seed=seed,
            noise=np.asarray(noise, dtype=np.float64)[None],
            guidance=guidance,
            target=None if target is None else np.asarray(target, dtype=np.float64)[None],
            prev_width=None if guidance is None else np.array([prev_width]),
        )
        return np.asarray(chunk)[0], stats


class NativePredictor:
    """PANet: the primitive distribution per chunk position (H x C)."""

    def __init__(self, model: "_core.PANet") -> None:
        self.model = model
        self.taxonomy = model.taxonomy
        self.history = ObsHistory(model.n_obs_steps, model.obs_dim - PROPRIO_DIM)

    def fork(self) -> "NativePredictor":
        return NativePredictor(self.model)

    def reset(self, obs: Obs) -> None:
        self.history.reset(obs)

    def observe(self, obs: Obs) -> None:
        self.history.push(obs)

    def predict(self, obs: Obs, instruction: str) -> np.ndarray:
        """H x C, or C when PANet makes the paper's single prediction (H = 1)."""
        p = np.asarray(self.model.predict(self.history.array()[None], [instruction]))[0]
        return p[0] if p.shape[0] == 1 else p


def executed_classes(p: np.ndarray, n: int) -> np.ndarray:
    """PANet's class at each of a chunk's ``n`` executed positions, from a prediction of
    :meth:`NativePredictor.predict`: its one class held for the chunk (H = 1, shape C) or
    each position's own (H x C)."""
    p = np.asarray(p)
    return np.argmax(p, axis=-1)[:n] if p.ndim == 2 else np.full(n, np.argmax(p))


def check_compatible(policy: NativeChunkPolicy, predictor: NativePredictor, guidance: method.Guidance) -> None:
    """PANet's horizon and classes must fit the policy's chunk and the guidance."""
    h = predictor.model.horizon
    if h not in (1, policy.horizon):
        raise ConfigError(f"PANet horizon {h} fits neither 1 nor the policy's chunk of {policy.horizon}")
    if guidance.taxonomy != predictor.taxonomy:
        raise ConfigError(f"guidance taxonomy {guidance.taxonomy!r} differs from PANet's {predictor.taxonomy!r}")
