"""The flat state vector that policies and PANet see, built from an env observation.

``state_vector`` concatenates, in this order, ``robot0_eef_pos`` (3),
``robot0_eef_quat`` (4, xyzw), ``robot0_gripper_qpos`` (2) and ``object_state``
zero-padded to ``object_dim`` (tasks of one suite may hold different numbers of
objects: libero_long has 24 or 28 object values). A flat observation (Meta-World's 39
values; ``obs/state`` in its demos) is its own state vector, of ``PROPRIO_DIM +
object_dim`` values. Training (from HDF5 demos) and evaluation (from live envs) both go
through it, so the layouts cannot drift apart.

Example:
    >>> import numpy as np
    >>> obs = {"robot0_eef_pos": np.zeros(3), "robot0_eef_quat": np.array([0, 0, 0, 1.0]),
    ...        "robot0_gripper_qpos": np.zeros(2), "object_state": np.ones(5)}
    >>> state_vector(obs, object_dim=7).shape
    (16,)
"""

from __future__ import annotations

from collections import deque
from typing import Deque, Mapping

import numpy as np

from ..errors import ConfigError, ShapeError

PROPRIO_KEYS = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")
PROPRIO_DIM = 9


#: The key of a flat observation in recorded demos (Meta-World's).
FLAT_KEY = "state"


def _flat(v: np.ndarray, object_dim: int) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    if v.shape[-1] != PROPRIO_DIM + object_dim:
        raise ShapeError(f"a flat observation of {v.shape[-1]} values does not fit the model's {PROPRIO_DIM + object_dim}")
    return v


def state_vector(obs: Mapping[str, np.ndarray] | np.ndarray, object_dim: int) -> np.ndarray:
    """The policy input of one observation (float64, PROPRIO_DIM + object_dim)."""
    if isinstance(obs, np.ndarray):
        return _flat(obs.reshape(-1), object_dim)
    missing = [k for k in (*PROPRIO_KEYS, "object_state") if k not in obs]
    if missing:
        raise ConfigError(f"observation lacks {missing}; it has {sorted(obs)}")
    parts = [np.asarray(obs[k], dtype=np.float64).reshape(-1) for k in PROPRIO_KEYS]
    obj = np.asarray(obs["object_state"], dtype=np.float64).reshape(-1)
    if obj.shape[0] > object_dim:
        raise ShapeError(f"object_state has {obj.shape[0]} values, more than the model's {object_dim}")
    return np.concatenate(parts + [obj, np.zeros(object_dim - obj.shape[0])])


def state_vectors(obs: Mapping[str, np.ndarray], object_dim: int) -> np.ndarray:
    """`state_vector` of each step of a recorded episode (obs arrays are T x ...)."""
    if FLAT_KEY in obs:
        return _flat(obs[FLAT_KEY], object_dim)
    t = np.asarray(obs["object_state"]).shape[0]
    return np.stack([state_vector({k: np.asarray(obs[k])[i] for k in (*PROPRIO_KEYS, "object_state")}, object_dim) for i in range(t)])


class ObsHistory:
    """The last ``n`` state vectors, oldest first; a reset fills it with the first one
    (as Diffusion Policy pads the start of an episode)."""

    def __init__(self, n: int, object_dim: int) -> None:
        self.n = n
        self.object_dim = object_dim
        self._buf: Deque[np.ndarray] = deque(maxlen=n)

    def reset(self, obs: Mapping[str, np.ndarray]) -> None:
        v = state_vector(obs, self.object_dim)
        self._buf.clear()
        self._buf.extend([v] * self.n)

    def push(self, obs: Mapping[str, np.ndarray]) -> None:
        self._buf.append(state_vector(obs, self.object_dim))

    def array(self) -> np.ndarray:
        """n x dim."""
        return np.stack(self._buf)
