"""PriGo as a Gymnasium wrapper: one wrapper step samples an action chunk (guided or
not) from its initial noise and executes it.

Example (the shipped libero_goal FP policy and PANet; one chunk of each arm):
    >>> import numpy as np
    >>> from prigo_harness import envs, method
    >>> from prigo_harness.policies import checkpoints
    >>> from prigo_harness.policies.native import NativeChunkPolicy, NativePredictor
    >>> policy = NativeChunkPolicy(checkpoints.load_policy("libero_goal", "fp"))
    >>> panet = NativePredictor(checkpoints.load_panet("libero_goal", "full"))
    >>> guided, plain = make_pair(lambda: envs.make("libero_goal", task=0), policy, panet,
    ...                           method.Guidance(eta=0.05, temperature=0.5))
    >>> _ = guided.reset(seed=0, options={"init_state": 3})
    >>> obs, reward, terminated, truncated, info = guided.step(None)
    >>> info["executed_actions"].shape, info["labels"].shape, info["chunk"]
    ((8, 7), (8,), 0)
    >>> info["guidance"]["loss_before"].shape  # one per denoising step (Euler-10)
    (10,)
    >>> _ = plain.reset(seed=0, options={"init_state": 3})  # same seed: same initial noise
    >>> unguided = plain.step(None)[4]
    >>> unguided["panet"] is None, bool(np.abs(unguided["executed_actions"] - info["executed_actions"]).max() > 0)
    (True, True)
    >>> guided.close(); plain.close()
"""

from __future__ import annotations

import time
from typing import Any, Callable, Optional, Protocol, Tuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import RecordConstructorArgs

from .. import method
from ..errors import ConfigError, NonFiniteError, ShapeError
from ..vocabulary import DEFAULT_THRESHOLDS, OPEN_WIDTH
from .protocols import ChunkPolicy, Obs, SamplingPolicy, SamplingPolicyAdapter


class PrimitivePredictor(Protocol):
    """PANet's interface: a primitive distribution per chunk position."""

    taxonomy: str

    def reset(self, obs: Obs) -> None: ...

    def observe(self, obs: Obs) -> None: ...

    def predict(self, obs: Obs, instruction: str) -> np.ndarray:
        """H x C (or C, the same distribution for every position)."""


def as_chunk_policy(policy: Any) -> ChunkPolicy:
    """A native or already chunk-level policy as is; a SamplingPolicy adapted."""
    if hasattr(policy, "sample_chunk"):
        return policy
    if isinstance(policy, SamplingPolicy):
        return SamplingPolicyAdapter(policy)
    raise ConfigError(f"{type(policy).__name__} is neither a ChunkPolicy nor a SamplingPolicy")


class PrimitiveGuidanceWrapper(gym.Wrapper, RecordConstructorArgs):
    """Samples and executes action chunks; guided by PANet when ``guidance`` is given.

    The wrapper's action is the initial noise of the next chunk (H x A float32), or
    ``None`` to draw it from the wrapper's generator, seeded by ``reset(seed=...)``. The
    sampler's own per-step noise is seeded from the same generator, so two wrappers
    reset with the same seed see the same noise (common random numbers).

    ``step`` samples the chunk from the current observation, executes up to
    ``n_action_steps`` of its actions (stopping at termination or truncation) and
    returns the last observation, the summed reward, terminated, truncated and an info
    that adds to the env's: ``executed_actions`` (k x A), ``labels`` (their hard labels,
    full taxonomy, with the previous width carried across chunks), ``panet`` (the target
    distribution, guided only), ``guidance`` (``loss_before``, ``loss_after``,
    ``grad_norm``, ``step_len``, ``halvings``, ``rejected`` per guided denoising step),
    ``soft_entropy`` (guided only: the mean entropy of the guidance's soft distribution
    over the executed actions), ``sample_ms`` (PANet plus sampling) and ``chunk`` (its
    index).

    Args:
        env: a prigo suite or chain env (its info must carry ``instruction``).
        policy: a :class:`~prigo_harness.policies.protocols.ChunkPolicy` (native reference policies)
            or a :class:`~prigo_harness.policies.protocols.SamplingPolicy`.
        panet: the primitive predictor; required when ``guidance`` is given.
        guidance: a :class:`prigo_harness.method.Guidance`; ``None`` samples unguided.
        n_action_steps: actions executed per chunk (at most the horizon).
        thresholds: (trans, rot, grip) of the executed actions' hard labels.
    """

    def __init__(
        self,
        env: gym.Env,
        policy: Any,
        panet: Optional[PrimitivePredictor] = None,
        guidance: Optional[method.Guidance] = None,
        n_action_steps: int = 8,
        thresholds: Tuple[float, float, float] = tuple(DEFAULT_THRESHOLDS),
    ) -> None:
        # Recorded by reference: policies carry network weights, not worth deep copies.
        RecordConstructorArgs.__init__(
            self, _disable_deepcopy=True, policy=policy, panet=panet, guidance=guidance,
            n_action_steps=n_action_steps, thresholds=thresholds,
        )
        gym.Wrapper.__init__(self, env)
        self.policy = as_chunk_policy(policy)
        if guidance is not None and panet is None:
            raise ConfigError("guidance needs a PANet (the target distribution)")
        if guidance is not None and guidance.taxonomy != panet.taxonomy:
            raise ConfigError(f"guidance taxonomy {guidance.taxonomy!r} differs from PANet's {panet.taxonomy!r}")
        if not 1 <= n_action_steps <= self.policy.horizon:
            raise ConfigError(f"n_action_steps must be in 1..{self.policy.horizon}, got {n_action_steps}")
        inner = env.action_space
        if inner.shape != (self.policy.action_dim,):
            raise ShapeError(f"policy action dim {self.policy.action_dim} does not match the env's action space {inner.shape}")
        self.panet = panet
        self.guidance = guidance
        self.n_action_steps = n_action_steps
        self.thresholds = tuple(float(t) for t in thresholds)
        self.noise_shape = (self.policy.horizon, self.policy.action_dim)
        # The core's layout of the env's actions (Meta-World's envs name theirs: 4-D, no rotation).
        self.layout = method.ActionLayout.preset(getattr(env.unwrapped, "action_layout", "libero"))
        self.action_space = spaces.Box(-np.inf, np.inf, self.noise_shape, np.float32)
        self.observation_space = env.observation_space
        self._rng = np.random.default_rng()
        self._obs: Optional[Obs] = None
        self._info: dict = {}
        # LIBERO episodes start with the gripper open (command -1, width 1).
        self._prev_width = OPEN_WIDTH
        self._chunk = 0

    @property
    def guided(self) -> bool:
        return self.guidance is not None

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._rng = np.random.default_rng(seed)
        self._obs, self._info = obs, info
        self._prev_width = OPEN_WIDTH
        self._chunk = 0
        self.policy.reset(obs)
        if self.panet is not None:
            self.panet.reset(obs)
        return obs, info

    def _noise(self, action: Optional[np.ndarray]) -> np.ndarray:
        if action is None:
            return self._rng.standard_normal(self.noise_shape).astype(np.float32)
        a = np.asarray(action)
        if a.shape != self.noise_shape:
            raise ShapeError(f"noise action: expected shape {self.noise_shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise NonFiniteError("noise action contains NaN or inf")
        return a.astype(np.float32)

    def step(self, action: Optional[np.ndarray]):
        if self._obs is None:
            raise ConfigError("call reset() before step()")
        noise = self._noise(action)
        # Drawn even when the noise is given, so both arms' streams stay aligned.
        seed = int(self._rng.integers(2**63))
        instruction = self._info.get("instruction", "")
        # Timed from PANet's prediction on: PG's cost per chunk includes it.
        t0 = time.perf_counter()
        target = self.panet.predict(self._obs, instruction) if self.guided else None
        chunk, stats = self.policy.sample_chunk(
            self._obs, instruction, noise, seed, guidance=self.guidance, target=target, prev_width=self._prev_width
        )
        sample_ms = (time.perf_counter() - t0) * 1e3
        total, executed = 0.0, []
        terminated = truncated = False
        obs, info = self._obs, self._info
        for a in chunk[: self.n_action_steps]:
            obs, reward, terminated, truncated, info = self.env.step(np.asarray(a, dtype=np.float64))
            executed.append(np.asarray(a, dtype=np.float64))
            total += float(reward)
            self.policy.observe(obs)
            if self.panet is not None:
                self.panet.observe(obs)
            if terminated or truncated:
                break
        acts = np.stack(executed)
        trans, rot, grip = self.thresholds
        labels = method.hard_labels(acts, trans=trans, rot=rot, grip=grip, prev_width=self._prev_width, layout=self.layout)
        extra = {}
        if self.guided:
            # How sharp the guidance objective is on what was executed (uniform: ln C).
            p = self.guidance.soft_distribution(acts[None], prev_width=np.array([self._prev_width]))[0]
            extra["soft_entropy"] = float(np.mean(-np.sum(p * np.log(np.clip(p, 1e-300, None)), axis=-1)))
        self._prev_width = float(self.layout.width(float(acts[-1, self.layout.gripper])))
        self._obs, self._info = obs, info
        info = dict(info)
        info.update(
            executed_actions=acts,
            labels=labels,
            panet=target,
            guidance={k: np.asarray(v).mean(axis=-1) if np.ndim(v) == 2 else np.asarray(v) for k, v in stats.items()},
            sample_ms=sample_ms,
            chunk=self._chunk,
            **extra,
        )
        self._chunk += 1
        return obs, total, terminated, truncated, info


def make_pair(
    make_env: Callable[[], gym.Env],
    policy: Any,
    panet: PrimitivePredictor,
    guidance: method.Guidance,
    n_action_steps: int = 8,
    **kwargs: Any,
) -> Tuple[PrimitiveGuidanceWrapper, PrimitiveGuidanceWrapper]:
    """The guided and the unguided wrapper over the same policy, each on its own env
    from ``make_env``. Reset both with the same seed and init state for a paired
    episode: they then share the initial noise of every chunk.

    Policies and predictors that keep per-episode state (observation histories) give
    each wrapper its own through ``fork()`` (sharing the weights); objects without
    ``fork`` are shared and must be stateless."""
    def fork(x: Any) -> Any:
        return x.fork() if hasattr(x, "fork") else x

    guided = PrimitiveGuidanceWrapper(make_env(), policy, panet, guidance, n_action_steps, **kwargs)
    plain = PrimitiveGuidanceWrapper(make_env(), fork(policy), fork(panet), None, n_action_steps, **kwargs)
    return guided, plain
