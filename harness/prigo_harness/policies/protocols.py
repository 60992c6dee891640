"""Policies the harness can guide.

Two protocols:

* :class:`SamplingPolicy` — what a user implements to bring their own diffusion or flow
  policy: the network's prediction per denoising step, the sampler schedule and the
  action normalizer. :class:`SamplingPolicyAdapter` runs it with the Rust core's loop.
* :class:`ChunkPolicy` — what the guidance wrapper calls once per chunk. The native
  reference policies (:mod:`prigo_harness.policies.checkpoints`) implement it directly, so their whole
  sampling loop stays in Rust.

Example (a toy flow policy that flows towards "push forward"):
    >>> import numpy as np
    >>> from prigo_harness import method
    >>> from prigo_harness.policies.protocols import SamplingPolicyAdapter
    >>> class Forward:
    ...     kind, horizon, action_dim = "flow", 16, 7
    ...     normalizer = (np.ones(7), np.zeros(7))
    ...     schedule = method.Sampler.flow_euler(steps=10)
    ...     def condition(self, obs, instruction):
    ...         return np.array([0.5, 0, 0, 0, 0, 0, -1.0])
    ...     def predict(self, cond, sample, t):
    ...         return (cond - sample) / (1.0 - t)
    >>> p = SamplingPolicyAdapter(Forward())
    >>> chunk, stats = p.sample_chunk({}, "push", np.zeros((16, 7)), seed=0)
    >>> np.round(chunk[0, :2], 3).tolist()
    [0.5, 0.0]
"""

from __future__ import annotations

from typing import Any, Mapping, Optional, Protocol, Tuple, runtime_checkable

import numpy as np

from .. import method
from ..errors import ConfigError, ShapeError

Obs = Mapping[str, np.ndarray]


@runtime_checkable
class SamplingPolicy(Protocol):
    """A user's sampling-based policy.

    Attributes:
        kind: "diffusion" (``predict`` returns epsilon, or the clean sample if its
            schedule says so) or "flow" (``predict`` returns the velocity).
        horizon: chunk length H.
        action_dim: A (7 for LIBERO's layout).
        normalizer: (scale, offset), A values each: physical = normalized * scale + offset.
        schedule: a :class:`prigo_harness.method.Sampler` (DDPM / DDIM / flow Euler).
        first_action (optional, default 0): the index of the sampled action that belongs
            to the current observation. Diffusion Policy with n_obs_steps > 1 samples
            from its oldest observation on (LeRobot executes from n_obs_steps - 1): the
            chunk returned starts there, and PANet's target is aligned to it.
    """

    kind: str
    horizon: int
    action_dim: int
    normalizer: Tuple[np.ndarray, np.ndarray]
    schedule: method.Sampler

    def condition(self, obs: Obs, instruction: str) -> Any:
        """Encodes the current observation once per chunk (keep history here if needed)."""

    def predict(self, cond: Any, sample: np.ndarray, t: float) -> np.ndarray:
        """The network output for ``sample`` (1 x H x A, normalized) at time ``t``."""


@runtime_checkable
class ChunkPolicy(Protocol):
    """What :class:`~prigo_harness.policies.wrapper.PrimitiveGuidanceWrapper` drives."""

    horizon: int
    action_dim: int

    def reset(self, obs: Obs) -> None:
        """Starts an episode at observation ``obs``."""

    def observe(self, obs: Obs) -> None:
        """Records an executed step's observation (for observation histories)."""

    def sample_chunk(
        self,
        obs: Obs,
        instruction: str,
        noise: np.ndarray,
        seed: int,
        guidance: Optional[method.Guidance] = None,
        target: Optional[np.ndarray] = None,
        prev_width: float = 1.0,
    ) -> Tuple[np.ndarray, dict]:
        """An H x A chunk in physical units from H x A initial noise, and guidance stats."""


class SamplingPolicyAdapter:
    """Runs a :class:`SamplingPolicy` as a :class:`ChunkPolicy` through the Rust core."""

    def __init__(self, policy: SamplingPolicy) -> None:
        missing = [a for a in ("kind", "horizon", "action_dim", "normalizer", "schedule", "condition", "predict") if not hasattr(policy, a)]
        if missing:
            raise ConfigError(f"not a SamplingPolicy: missing {', '.join(missing)}")
        if policy.kind not in ("diffusion", "flow"):
            raise ConfigError(f"policy kind must be 'diffusion' or 'flow', got {policy.kind!r}")
        want = "flow_euler" if policy.kind == "flow" else ("ddpm", "ddim")
        if policy.schedule.kind not in want:
            raise ConfigError(f"a {policy.kind} policy cannot use a {policy.schedule.kind} schedule")
        scale, offset = (np.asarray(v, dtype=np.float64) for v in policy.normalizer)
        if scale.shape != (policy.action_dim,) or offset.shape != (policy.action_dim,):
            raise ShapeError(f"normalizer: expected two ({policy.action_dim},) arrays, got {scale.shape} and {offset.shape}")
        self.policy = policy
        self.horizon = int(policy.horizon)
        self.action_dim = int(policy.action_dim)
        self.scale, self.offset = scale, offset
        self.first_action = int(getattr(policy, "first_action", 0))
        if not 0 <= self.first_action < self.horizon:
            raise ConfigError(f"first_action must be in 0..{self.horizon - 1}, got {self.first_action}")

    def reset(self, obs: Obs) -> None:
        reset = getattr(self.policy, "reset", None)
        if callable(reset):
            reset()

    def observe(self, obs: Obs) -> None:
        observe = getattr(self.policy, "observe", None)
        if callable(observe):
            observe(obs)

    def sample_chunk(self, obs, instruction, noise, seed, guidance=None, target=None, prev_width=1.0):
        cond = self.policy.condition(obs, instruction)
        g = None if guidance is None else guidance.with_normalizer(self.scale.tolist(), self.offset.tolist())
        t = None if target is None else align_target(np.asarray(target, dtype=np.float64), self.first_action)[None]
        out = self.policy.schedule.sample(
            lambda x, tt: self.policy.predict(cond, x, tt),
            batch=1,
            horizon=self.horizon,
            action_dim=self.action_dim,
            noise=np.asarray(noise, dtype=np.float64)[None],
            seed=seed,
            guidance=g,
            target=t,
            prev_width=prev_width,
        )
        chunk = out.sample[0, self.first_action:].astype(np.float64) * self.scale + self.offset
        return chunk, out.stats


def align_target(target: np.ndarray, first_action: int) -> np.ndarray:
    """PANet's H x C target (from the current observation on) on the sampled positions
    of a policy whose chunk is executed from ``first_action``: the sampled actions
    before it take the target's first row (a C-vector target applies everywhere)."""
    if target.ndim != 2 or first_action == 0:
        return target
    k = np.clip(np.arange(target.shape[0]) - first_action, 0, None)
    return target[k]
