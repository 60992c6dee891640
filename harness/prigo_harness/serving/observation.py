"""The observation features a served policy sees, named as LeRobot names them.

``observation.state`` is the robot's proprioception (end-effector position, quaternion,
gripper joints: the first :data:`~prigo_harness.policies.obs.PROPRIO_DIM` values of
:func:`~prigo_harness.policies.obs.state_vector`) and ``observation.environment_state``
the objects' state, zero-padded to the policy's size. A policy that sees names
``observation.images.image`` (LIBERO's agentview) and ``observation.images.image2`` (the
wrist camera), LeRobot's LiberoEnv names; they travel as the run's cameras render them
(``run --cameras``: H x W x 3 ``uint8``, robosuite's row order, :mod:`~prigo_harness.envs.cameras`),
and the server turns them into its policy's input as LeRobot does. The live client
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
from ..vocabulary import CAMERAS, camera_key as observation_key

STATE = "observation.state"
ENV_STATE = "observation.environment_state"
#: The image features the harness can provide -> the camera that renders each (LeRobot's
#: LiberoEnv maps agentview_image to ``image`` and robot0_eye_in_hand_image to ``image2``).
IMAGES = {"observation.images.image": "agentview", "observation.images.image2": "wrist"}
#: The features the harness can provide, in this order.
FEATURES = (STATE, ENV_STATE, *IMAGES)

Spec = Mapping[str, Tuple[int, ...]]


def check_spec(spec: Spec) -> Dict[str, Tuple[int, ...]]:
    """A served policy's observation spec, if the harness can feed it."""
    out = {str(k): tuple(int(d) for d in v) for k, v in spec.items()}
    unknown = sorted(set(out) - set(FEATURES))
    if unknown or STATE not in out:
        raise ConfigError(f"the policy wants observation features {sorted(out)}; the harness provides {', '.join(FEATURES)} "
                          f"({STATE} required)")
    for k in set(out) & set(IMAGES):
        c, h, w = (out[k] + (0, 0, 0))[:3] if len(out[k]) == 3 else (0, 0, 0)
        if c != 3 or h != w or h == 0:
            raise ConfigError(f"{k} must be a square RGB image (3, N, N), the policy wants {out[k]}")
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


def image_cameras(spec: Spec) -> Dict[str, str]:
    """The spec's image features -> the camera each needs (none for a state policy)."""
    return {k: IMAGES[k] for k in spec if k in IMAGES}


def features(obs: Mapping[str, np.ndarray], spec: Spec) -> Dict[str, np.ndarray]:
    """The features of one env observation: the state split as ``spec`` wants it, and each
    image the spec names, as its camera rendered it. A policy that sees without the
    camera in the run, an image of another size, or images for a policy that takes none
    are ConfigErrors naming the fix."""
    obj = np.asarray(obs.get("object_state", np.zeros(0))).reshape(-1).shape[0]
    out = split(state_vector(obs, obj), spec)
    wanted = image_cameras(spec)
    rendered = [c for c in CAMERAS if observation_key(c) in obs]
    if rendered and not wanted:
        raise ConfigError(f"the run renders cameras ({', '.join(rendered)}) but the policy takes no images; "
                          "run it without --cameras")
    for k, cam in wanted.items():
        key = observation_key(cam)
        if key not in obs:
            raise ConfigError(f"the policy sees {k} ({cam}): run with --cameras {','.join(wanted.values())}")
        img = np.asarray(obs[key])
        size = spec[k][1]
        if img.shape != (size, size, 3) or img.dtype != np.uint8:
            raise ConfigError(f"{k}: the policy takes {size} x {size} images, the run renders {img.shape} {img.dtype}: "
                              f"run with --image-size {size}")
        out[k] = img
    return out
