"""The policy-environment half of ``export-lerobot``: the ``.npz`` the harness wrote
(:mod:`.export`) as a LeRobotDataset v3.0, through LeRobot's own writer
(``LeRobotDataset.create`` / ``add_frame`` / ``save_episode`` / ``finalize``), with
video features for the images the exporter rendered (``--cameras``; encoded by
LeRobot's own video writer).

    .venv-policy/bin/python -m prigo_harness.serving.lerobot_dataset NPZ OUT REPO_ID FPS
"""

from __future__ import annotations

import sys
from typing import List, Optional

import numpy as np

#: Names of the feature dimensions, as LeRobot's info.json lists them.
STATE_NAMES = ["eef_x", "eef_y", "eef_z", "eef_qx", "eef_qy", "eef_qz", "eef_qw", "gripper_q0", "gripper_q1"]
ACTION_NAMES = ["dx", "dy", "dz", "rx", "ry", "rz", "gripper"]


def features(env_dim: int, images: dict) -> dict:
    return {
        **{k: {"dtype": "video", "shape": tuple(v.shape[1:]), "names": ["height", "width", "channels"]} for k, v in images.items()},
        "observation.state": {"dtype": "float32", "shape": (9,), "names": STATE_NAMES},
        "observation.environment_state": {"dtype": "float32", "shape": (env_dim,), "names": None},
        "action": {"dtype": "float32", "shape": (7,), "names": ACTION_NAMES},
        # The full taxonomy's hard label (Eq. 2) of the action: an extra feature for PANet-style training.
        "primitive": {"dtype": "int64", "shape": (1,), "names": None},
    }


def write(npz: str, out: str, repo_id: str, fps: int) -> int:
    import datasets
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    datasets.disable_progress_bars()  # one bar per episode otherwise
    d = np.load(npz)
    images = {k.removeprefix("image:"): d[k] for k in d.files if k.startswith("image:")}
    ds = LeRobotDataset.create(repo_id, fps, features(int(d["environment_state"].shape[1]), images), robot_type="panda",
                               root=out, use_videos=bool(images))
    start = 0
    for end, instruction in zip(d["episode_ends"].tolist(), d["instructions"].tolist()):
        for i in range(start, end):
            ds.add_frame({"observation.state": d["state"][i], "observation.environment_state": d["environment_state"][i],
                          "action": d["action"][i], "primitive": d["primitive"][i : i + 1], "task": str(instruction),
                          **{k: v[i] for k, v in images.items()}})
        ds.save_episode()
        start = end
    ds.finalize()
    return 0


def main(argv: Optional[List[str]] = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 4:
        print("usage: python -m prigo_harness.serving.lerobot_dataset NPZ OUT REPO_ID FPS", file=sys.stderr)
        return 2
    return write(args[0], args[1], args[2], int(args[3]))


if __name__ == "__main__":
    sys.exit(main())
