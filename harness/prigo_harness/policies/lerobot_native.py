"""A LeRobot ``DiffusionPolicy`` checkpoint run natively, in-process, without torch:
``run --policies NAME=lerobot:DIR``.

The core (``_core.LeRobotPolicy``, ``rust/core/src/nn/lerobot_*.rs``) reads the
``from_pretrained`` folder that ``lerobot-train`` writes (``config.json``,
``model.safetensors``, the pre/post-processor files with the normalisation statistics),
builds LeRobot's ``DiffusionConditionalUnet1d`` in candle and samples with its DDPM /
DDIM mapped from the checkpoint's diffusers settings; the whole loop, guided or not,
runs in Rust. This module is the :class:`~prigo_harness.policies.protocols.ChunkPolicy`
around it, with the semantics of the policy server's LeRobot adapter
(:mod:`prigo_harness.serving.lerobot_policy`): the observation features of
:mod:`prigo_harness.serving.observation`, LeRobot's ``n_obs_steps`` queue (the first
observation of an episode fills it) and the chunk from index ``n_obs_steps - 1`` on,
with PANet's target aligned to it. Image-based checkpoints are refused
(:class:`~prigo_harness.errors.CheckpointError`: they need the policy server).

Example:
    >>> import numpy as np
    >>> from prigo_harness.policies.checkpoints import CHECKPOINTS
    >>> from prigo_harness.policies.lerobot_native import LeRobotNativePolicy
    >>> p = LeRobotNativePolicy.load(str(CHECKPOINTS / "lerobot" / "libero_goal_dp"))
    >>> obs = {"robot0_eef_pos": np.zeros(3), "robot0_eef_quat": np.array([0, 0, 0, 1.0]),
    ...        "robot0_gripper_qpos": np.zeros(2), "object_state": np.zeros(24)}
    >>> p.reset(obs)
    >>> chunk, stats = p.sample_chunk(obs, "", np.zeros((16, 7)), seed=0)
    >>> chunk.shape, p.identity["sampler"]  # executed from n_obs_steps - 1 = 1
    ((15, 7), 'ddim')
"""

from __future__ import annotations

import hashlib
from collections import deque
from pathlib import Path
from typing import Any, Deque, Dict, Optional

import numpy as np

from .. import _core
from ..errors import CheckpointError
from ..serving.observation import ENV_STATE, STATE, check_spec, features
from .protocols import Obs, align_target

#: ``--policies NAME=lerobot:DIR``: a LeRobot checkpoint run by this module.
SCHEME = "lerobot:"


class LeRobotNativePolicy:
    """A LeRobot DiffusionPolicy folder as a chunk policy; ``sampler`` ("ddpm" / "ddim")
    and ``steps`` override the checkpoint's scheduler (as ``serve --sampler --steps``)."""

    kind = "diffusion"

    def __init__(self, model: "_core.LeRobotPolicy", sampler: Optional[str] = None, steps: Optional[int] = None,
                 checkpoint: Optional[str] = None) -> None:
        self.model, self.sampler, self.steps, self.checkpoint = model, sampler, steps, checkpoint
        self.horizon = int(model.horizon)
        self.action_dim = int(model.action_dim)
        self.n_obs_steps = int(model.n_obs_steps)
        self.first_action = self.n_obs_steps - 1
        state, env = model.obs_dims
        self.spec = check_spec({STATE: (state,), **({ENV_STATE: (env,)} if env else {})})
        self._history: Deque[np.ndarray] = deque(maxlen=self.n_obs_steps)
        self._identity: Optional[Dict[str, Any]] = None

    @classmethod
    def load(cls, path: str, sampler: Optional[str] = None, steps: Optional[int] = None) -> "LeRobotNativePolicy":
        p = Path(path)
        if not (p / "config.json").is_file() or not (p / "model.safetensors").is_file():
            raise CheckpointError(f"{path} is not a LeRobot from_pretrained folder (config.json and model.safetensors)")
        return cls(_core.LeRobotPolicy.load(str(p)), sampler, steps, checkpoint=str(p))

    def fork(self) -> "LeRobotNativePolicy":
        """A twin over the same weights with its own observation queue (the other arm)."""
        twin = LeRobotNativePolicy(self.model, self.sampler, self.steps, self.checkpoint)
        twin._identity = self._identity
        return twin

    @property
    def identity(self) -> Dict[str, Any]:
        """What the manifest records (``--resume`` refuses another policy under the name),
        as :attr:`RemotePolicy.identity <prigo_harness.serving.client.RemotePolicy>`."""
        if self._identity is None:
            digest = None
            if self.checkpoint is not None:
                digest = hashlib.sha256((Path(self.checkpoint) / "model.safetensors").read_bytes()).hexdigest()
            self._identity = {"policy": "lerobot/diffusion", "runtime": "native", "checkpoint": self.checkpoint,
                              "model_sha256": digest, "parameters": int(self.model.n_params),
                              "sampler": self.sampler or self.model.sampler,
                              "steps": int(self.steps or self.model.steps), "n_obs_steps": self.n_obs_steps,
                              "horizon": self.horizon, "prigo": _core.__version__}
        return dict(self._identity)

    def close(self) -> None:
        """Nothing to release (a :class:`RemotePolicy` closes its connection here)."""

    # ---------------------------------------------------------- observations
    def _push(self, obs: Obs) -> None:
        f = features(obs, self.spec)  # float32, as the server hands LeRobot's preprocessor
        row = np.concatenate([f[STATE], f.get(ENV_STATE, np.zeros(0, np.float32))]).astype(np.float64)
        # LeRobot's populate_queues: the first observation of an episode fills the queue.
        self._history.extend([row] * (self.n_obs_steps - len(self._history)) if not self._history else [row])

    def reset(self, obs: Obs) -> None:
        self._history.clear()

    def observe(self, obs: Obs) -> None:
        self._push(obs)

    def sample_chunk(self, obs, instruction, noise, seed, guidance=None, target=None, prev_width=1.0):
        if not self._history:  # the episode's first chunk: obs is its first observation
            self._push(obs)
        chunk, stats = self.model.sample_chunk(
            np.stack(self._history)[None],
            sampler=self.sampler,
            steps=self.steps,
            seed=seed,
            noise=np.asarray(noise, dtype=np.float64)[None],
            guidance=guidance,
            target=None if target is None else align_target(np.asarray(target, dtype=np.float64), self.first_action)[None],
            prev_width=None if guidance is None else np.array([prev_width]),
        )
        return np.asarray(chunk)[0, self.first_action:], stats
