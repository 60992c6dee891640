"""`python -m prigo_harness export-lerobot --suite S --demos DIR --out DIR`: a suite's
scripted demos (``demos.py`` HDF5) as a LeRobotDataset v3.0.

The work is split across the two environments at a plain file: the harness (h5py,
the core) reads the demos with :func:`~prigo_harness.training.train.read_demos` (the
same reader the reference policies train from), splits each state vector into LeRobot's
features (:mod:`.observation`) and labels every action with the core's hard primitive
labels (the thresholds and label source PANet trains on), into one ``.npz``; the policy
environment's Python (``.venv-policy``, which has lerobot but neither h5py's file
format nor the simulators) then writes the dataset from it
(:mod:`.lerobot_dataset`). Features: ``observation.state`` (9), ``observation.
environment_state`` (the suite's widest object state, zero-padded), ``action`` (7),
``primitive`` (the full taxonomy's class id), ``task`` = the instruction. The result
loads with ``LeRobotDataset(repo_id, root=OUT)`` and trains with ``lerobot-train
--dataset.repo_id=local/<suite> --dataset.root=OUT`` unchanged.

With ``--cameras agentview,wrist --image-size N`` each frame is rendered again from the
demo's recorded simulator state (``states``) by the cameras a run observes with
(:mod:`~prigo_harness.envs.cameras`), and written as the video features
``observation.images.image`` / ``image2`` in the orientation of LeRobot's LIBERO
datasets: turned by 180 degrees from robosuite's rows, which is what LeRobot's
``LiberoProcessorStep`` makes of a live camera image, so a policy trained on the export
sees at run time what it trained on. ``--episodes N`` exports the first N demos of each
task (rendering is slow on a software GL: ``results/bench/render.md``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from .. import method
from ..cli import command_parser
from ..errors import ConfigError, PriGoError
from ..vocabulary import CLASS_NAMES, SUITES
from .local import POLICY_PYTHON
from ..envs.cameras import DEFAULT_IMAGE_SIZE, check_cameras
from ..suite_kinds import kind_of
from ..vocabulary import camera_key
from .observation import ENV_STATE, IMAGES, STATE, split

#: The simulators' control rate (robosuite's control_freq 20): the dataset's fps.
FPS = 20


def demo_images(path: Path, suite: str, cameras: Tuple[str, ...], size: int, per_task: Optional[int]) -> Dict[str, np.ndarray]:
    """Every frame of the demos ``read_demos(path, per_task)`` reads, rendered from its
    recorded simulator state by ``cameras``, turned by 180 degrees (the LIBERO datasets'
    orientation); feature name -> uint8 (frames, size, size, 3)."""
    import h5py

    from .. import envs

    feature = {cam: k for k, cam in IMAGES.items()}
    out: Dict[str, List[np.ndarray]] = {feature[c]: [] for c in cameras}
    seen: Dict[str, int] = {}
    made: Dict[str, Any] = {}
    with h5py.File(path, "r") as f:
        data = f["data"]
        for k in sorted((k for k in data if k.startswith("demo_")), key=lambda k: int(k.split("_")[1])):  # read_demos' order
            g = data[k]
            task = str(g.attrs["task"])
            if per_task is not None and seen.get(task, 0) >= per_task:
                continue
            seen[task] = seen.get(task, 0) + 1
            if task not in made:
                made[task] = envs.make(suite, task=task, cameras=cameras, image_size=size)
            env = made[task]
            sim = env.unwrapped.sim_env.sim
            for state in np.asarray(g["states"]):
                sim.set_state_from_flattened(state)
                sim.forward()
                imgs = env.images()
                for c in cameras:
                    out[feature[c]].append(imgs[camera_key(c)][::-1, ::-1])
    for e in made.values():
        e.close()
    return {k: np.stack(v) for k, v in out.items()}


def write_npz(demos: Path, suite: str, path: Path, cameras: Tuple[str, ...] = (), size: int = DEFAULT_IMAGE_SIZE,
              per_task: Optional[int] = None) -> dict:
    """The demos of ``suite`` as LeRobot-named arrays in ``path`` (with ``cameras``, their
    images); a summary."""
    from ..training.train import demo_file, read_demos

    d = read_demos(demo_file(demos, suite), episodes_per_task=per_task)
    images = demo_images(demo_file(demos, suite), suite, cameras, size, per_task) if cameras else {}
    feats = split(d.obs, {STATE: (9,), ENV_STATE: (d.obs.shape[1] - 9,)})
    starts = [0, *d.episode_ends[:-1]]
    labels = np.concatenate([method.hard_labels(d.label_actions[s:e], trans=d.thresholds[0], rot=d.thresholds[1],
                                              grip=d.thresholds[2]) for s, e in zip(starts, d.episode_ends)])
    np.savez(path, state=feats[STATE], environment_state=feats[ENV_STATE], action=d.actions.astype(np.float32),
             primitive=labels.astype(np.int64), episode_ends=np.asarray(d.episode_ends, dtype=np.int64),
             instructions=np.asarray(d.instructions), class_names=np.asarray(CLASS_NAMES), suite=np.asarray(suite),
             labels_from=np.asarray(d.labels_from), **{f"image:{k}": v for k, v in images.items()})
    return {"episodes": len(d.episode_ends), "frames": int(d.actions.shape[0]), "env_state_dim": int(feats[ENV_STATE].shape[1])}


def parser() -> argparse.ArgumentParser:
    p = command_parser("export-lerobot", __doc__.splitlines()[0])
    p.add_argument("--suite", required=True, help=f"one of {', '.join(SUITES)}")
    p.add_argument("--demos", required=True, help="folder holding <suite>.hdf5 (or the file)")
    p.add_argument("--out", required=True, help="dataset root to create (must not exist)")
    p.add_argument("--repo-id", help="the dataset's repo id (default local/<suite>)")
    p.add_argument("--cameras", default="", help="comma-separated cameras rendered into video features: agentview, wrist")
    p.add_argument("--image-size", type=int, default=DEFAULT_IMAGE_SIZE, help="their height and width, pixels")
    p.add_argument("--episodes", type=int, help="the first N demos of each task (default: all)")
    p.add_argument("--policy-python", default=str(POLICY_PYTHON), help="the policy environment's python (writes the dataset)")
    return p


def main(argv: Optional[List[str]] = None) -> int:
    a = parser().parse_args(argv)
    try:
        if a.suite not in SUITES:
            raise ConfigError(f"unknown suite {a.suite!r}; valid: {', '.join(SUITES)}")
        cameras = check_cameras(tuple(c for c in a.cameras.split(",") if c), a.image_size)
        if cameras and kind_of(a.suite).chained:
            raise ConfigError("--cameras: chain demos are not rendered (each frame needs its chain's scene); export a LIBERO-style suite")
        if a.episodes is not None and a.episodes < 1:
            raise ConfigError(f"--episodes must be >= 1, got {a.episodes}")
        out = Path(a.out)
        if out.exists():
            raise ConfigError(f"{out} exists; LeRobotDataset.create needs a new folder")
        if not Path(a.policy_python).is_file():
            raise ConfigError(f"no policy environment at {a.policy_python} (bash scripts/setup.sh creates .venv-policy)")
        with tempfile.TemporaryDirectory() as tmp:
            npz = Path(tmp) / "demos.npz"
            summary = write_npz(Path(a.demos), a.suite, npz, cameras, a.image_size, a.episodes)
            cmd = [a.policy_python, "-m", "prigo_harness.serving.lerobot_dataset", str(npz), str(out),
                   a.repo_id or f"local/{a.suite}", str(FPS)]
            done = subprocess.run(cmd, env={**os.environ, "HF_HUB_OFFLINE": "1"})
            if done.returncode != 0:
                print(f"error: the policy environment failed writing the dataset (exit {done.returncode})", file=sys.stderr)
                return 2
    except PriGoError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{a.suite}: {summary['episodes']} episodes, {summary['frames']} frames -> {out}", file=sys.stderr)
    return 0
