"""The shipped reference policies (DP, FP) and PANets, loaded from checkpoints.

A checkpoint is ``<stem>.json`` (architecture, vocabulary, normalizers, training report)
plus ``<stem>.safetensors`` (weights); ``checkpoints/<suite>/`` holds ``dp``, ``fp``,
``panet_full``, ``panet_no_push_pull`` and ``panet_no_hybrid``. A missing, truncated,
corrupt or mismatched file raises :class:`~prigo_harness.errors.CheckpointError`.

Observations are the environment's dict; the networks see :func:`state_vector` of it
(end-effector position and quaternion, finger positions, object state), the last
``n_obs_steps`` of them (:class:`ObsHistory`).

Example:
    >>> from prigo_harness import models
    >>> policy = models.load_policy("libero_goal", "fp")            # doctest: +SKIP
    >>> hist = models.ObsHistory(policy.n_obs_steps)                 # doctest: +SKIP
    >>> chunk, _ = policy.sample_chunk(hist.push(obs)[None], [instr])  # doctest: +SKIP
"""

from __future__ import annotations

import json
from collections import deque
from pathlib import Path
from typing import Any, Mapping, Optional, Sequence, Union

import numpy as np

from . import _core
from .errors import CheckpointError, ConfigError

NativePolicy = _core.NativePolicy
PANet = _core.PANet

#: Observation keys concatenated into the network input, in order.
OBS_KEYS = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "object_state")
POLICY_KINDS = ("dp", "fp")
TAXONOMIES = ("full", "no_push_pull", "no_hybrid")
#: The repository's checkpoint directory.
CHECKPOINTS = Path(__file__).resolve().parents[2] / "checkpoints"

PathLike = Union[str, Path]


def state_vector(obs: Mapping[str, Any], keys: Sequence[str] = OBS_KEYS) -> np.ndarray:
    """The flat float64 observation state of one env observation."""
    try:
        return np.concatenate([np.asarray(obs[k], dtype=np.float64).ravel() for k in keys])
    except KeyError as e:
        raise ConfigError(f"observation has no key {e.args[0]!r}; it has {sorted(obs)}") from None


class ObsHistory:
    """The last ``n`` state vectors, oldest first; the first one fills the history."""

    def __init__(self, n: int, keys: Sequence[str] = OBS_KEYS) -> None:
        self.n, self.keys = n, tuple(keys)
        self._buf: deque[np.ndarray] = deque(maxlen=n)

    def reset(self) -> None:
        self._buf.clear()

    def push(self, obs: Mapping[str, Any]) -> np.ndarray:
        """Adds ``obs``; returns the history as an ``n x D`` array."""
        s = state_vector(obs, self.keys)
        if not self._buf:
            self._buf.extend([s] * self.n)
        else:
            self._buf.append(s)
        return np.stack(self._buf)


def checkpoint_path(suite: str, name: str, root: Optional[PathLike] = None) -> Path:
    """``<root>/<suite>/<name>.json`` (root defaults to the shipped checkpoints)."""
    return Path(root or CHECKPOINTS) / suite / f"{name}.json"


def _resolve(path_or_suite: PathLike, name: Optional[str], root: Optional[PathLike]) -> Path:
    p = checkpoint_path(str(path_or_suite), name, root) if name is not None else Path(path_or_suite)
    stem = p.with_suffix("") if p.suffix in (".json", ".safetensors") else p
    for ext in (".json", ".safetensors"):
        if not stem.with_name(stem.name + ext).is_file():
            raise CheckpointError(f"checkpoint file {stem.name + ext} not found in {stem.parent}")
    return stem.with_name(stem.name + ".json")


def load_policy(path_or_suite: PathLike, kind: Optional[str] = None, *, root: Optional[PathLike] = None) -> NativePolicy:
    """A policy from a checkpoint path, or from ``(suite, "dp" | "fp")``."""
    if kind is not None and kind not in POLICY_KINDS:
        raise ConfigError(f"unknown policy {kind!r}; valid: {', '.join(POLICY_KINDS)}")
    return NativePolicy.load(str(_resolve(path_or_suite, kind, root)))


def load_panet(path_or_suite: PathLike, taxonomy: Optional[str] = None, *, root: Optional[PathLike] = None) -> PANet:
    """A PANet from a checkpoint path, or from ``(suite, taxonomy)``."""
    if taxonomy is not None and taxonomy not in TAXONOMIES:
        raise ConfigError(f"unknown taxonomy {taxonomy!r}; valid: {', '.join(TAXONOMIES)}")
    name = None if taxonomy is None else f"panet_{taxonomy}"
    return PANet.load(str(_resolve(path_or_suite, name, root)))


def meta(model: Union[NativePolicy, PANet]) -> dict[str, Any]:
    """The checkpoint metadata of a loaded model as a dict."""
    return json.loads(model.meta_json)
