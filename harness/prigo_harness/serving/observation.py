"""The observation features a served policy sees, named as LeRobot names them.

``observation.state`` is the robot's proprioception (end-effector position, quaternion,
gripper joints: the first :data:`~prigo_harness.policies.obs.PROPRIO_DIM` values of
:func:`~prigo_harness.policies.obs.state_vector`) and ``observation.environment_state``
the objects' state, zero-padded to the policy's size. The live client
(:class:`~prigo_harness.serving.client.RemotePolicy`) and the dataset exporter
(``export-lerobot``) both split the one state vector here, so a policy trained on an
exported dataset sees at run time exactly the layout it was trained on.

Example:
    >>> import numpy as np
    >>> obs = {"robot0_eef_pos": np.zeros(3), "robot0_eef_quat": np.array([0, 0, 0, 1.0]),
    ...        "robot0_gripper_qpos": np.zeros(2), "object_state": np.ones(5)}
    >>> f = features(obs, {STATE: (9,), ENV_STATE: (7,)})
    >>> f[STATE].shape, f[ENV_STATE].tolist()
    ((9,), [1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0])
"""

from __future__ import annotations

from typing import Dict, Mapping, Tuple

import numpy as np

from ..errors import ConfigError
from ..policies.obs import PROPRIO_DIM, state_vector

STATE = "observation.state"
ENV_STATE = "observation.environment_state"
#: The features the harness can provide, in this order.
FEATURES = (STATE, ENV_STATE)

Spec = Mapping[str, Tuple[int, ...]]


def check_spec(spec: Spec) -> Dict[str, Tuple[int, ...]]:
    """A served policy's observation spec, if the harness can feed it (state features only)."""
    out = {str(k): tuple(int(d) for d in v) for k, v in spec.items()}
    unknown = sorted(set(out) - set(FEATURES))
    if unknown or STATE not in out:
        raise ConfigError(f"the policy wants observation features {sorted(out)}; the harness provides {', '.join(FEATURES)} "
                          f"({STATE} required; images are not rendered by the suites)")
    if out[STATE] != (PROPRIO_DIM,):
        raise ConfigError(f"{STATE} must have shape ({PROPRIO_DIM},) (eef pos, quat, gripper qpos), the policy wants {out[STATE]}")
    if ENV_STATE in out and len(out[ENV_STATE]) != 1:
        raise ConfigError(f"{ENV_STATE} must be a vector, the policy wants shape {out[ENV_STATE]}")
    return out


def split(vector: np.ndarray, spec: Spec) -> Dict[str, np.ndarray]:
    """A state vector (or T x dim of them) as the named features of ``spec`` (float32)."""
    v = np.asarray(vector, dtype=np.float64)
    out = {STATE: v[..., :PROPRIO_DIM].astype(np.float32)}
    if ENV_STATE in spec:
        want = spec[ENV_STATE][0]
        obj = v[..., PROPRIO_DIM:]
        if obj.shape[-1] > want:
            raise ConfigError(f"the objects' state has {obj.shape[-1]} values, more than the policy's {want}")
        pad = np.zeros(obj.shape[:-1] + (want - obj.shape[-1],))
        out[ENV_STATE] = np.concatenate([obj, pad], axis=-1).astype(np.float32)
    return out


def features(obs: Mapping[str, np.ndarray], spec: Spec) -> Dict[str, np.ndarray]:
    """The features of one env observation."""
    obj = np.asarray(obs.get("object_state", np.zeros(0))).reshape(-1).shape[0]
    return split(state_vector(obs, obj), spec)
