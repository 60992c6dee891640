"""The shipped reference policies (DP, FP) and PANets, loaded from checkpoints.

A checkpoint is ``<stem>.json`` (architecture, vocabulary, normalizers, training report)
plus ``<stem>.safetensors`` (weights); ``checkpoints/<suite>/`` holds ``dp``, ``fp``,
``panet_full``, ``panet_no_push_pull`` and ``panet_no_hybrid``. A missing, truncated,
corrupt or mismatched file raises :class:`~prigo_harness.errors.CheckpointError`.

Observations are the environment's dict; the networks see
:func:`prigo_harness.policies.obs.state_vector` of it (end-effector position and quaternion,
finger positions, object state zero-padded to the model's width), the last
``n_obs_steps`` of them (:class:`prigo_harness.policies.obs.ObsHistory`); at evaluation
:mod:`prigo_harness.policies.native` puts them behind the wrapper's protocols.

Example:
    >>> from prigo_harness.policies import checkpoints
    >>> policy = checkpoints.load_policy("libero_goal", "fp")
    >>> policy.kind, policy.horizon, policy.n_obs_steps, policy.n_action_steps
    ('flow', 16, 2, 8)
    >>> checkpoints.load_panet("libero_goal", "no_hybrid").class_names
    ['idle', 'grasp', 'release', 'push', 'pull', 'rotation']
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Optional, Union

from .. import _core
from ..errors import CheckpointError, ConfigError
from ..vocabulary import POLICIES, TAXONOMIES

NativePolicy = _core.NativePolicy
PANet = _core.PANet
#: The repository's checkpoint directory.
CHECKPOINTS = Path(__file__).resolve().parents[3] / "checkpoints"

PathLike = Union[str, Path]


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


def digest(path_or_suite: PathLike, name: Optional[str] = None, *, root: Optional[PathLike] = None) -> str:
    """``sha256:`` + the first 16 hex digits of the SHA-256 of a checkpoint's two files
    (its JSON, then its safetensors): what a run's manifest records of each local
    checkpoint, so that a rebuilt checkpoint in the same folder is never taken for the
    one a run, a resume, ``--reuse`` or a merge of tables was made with."""
    import hashlib

    stem = _resolve(path_or_suite, name, root).with_suffix("")
    h = hashlib.sha256()
    for ext in (".json", ".safetensors"):
        h.update(stem.with_name(stem.name + ext).read_bytes())
    return f"sha256:{h.hexdigest()[:16]}"


def load_policy(path_or_suite: PathLike, kind: Optional[str] = None, *, root: Optional[PathLike] = None) -> NativePolicy:
    """A policy from a checkpoint path, or from ``(suite, "dp" | "fp")``."""
    if kind is not None and kind not in POLICIES:
        raise ConfigError(f"unknown policy {kind!r}; valid: {', '.join(POLICIES)}")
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
