"""Demos of the Meta-World suites: ``python -m prigo_harness demos --suite metaworld_mt10 ...``.

The same file layout as every suite's demos (:mod:`~prigo_harness.training.demos`,
written by its ``append_demo``), with Meta-World's data in it::

    data                          attrs: suite, variant, env_args, label_thresholds, labels_taxonomy,
                                         labels_from, action_layout ("metaworld")
    data/demo_<k>/actions         (T, 4) float32  executed: Meta-World's scripted policy + noise on xyz
    data/demo_<k>/intended_actions (T, 4) float32 the scripted policy's action (clipped to [-1, 1])
    data/demo_<k>/obs/state       (T, 39) float64 Meta-World's observation before each action
    data/demo_<k>/states          (T, S) float64  MuJoCo (time, qpos, qvel, mocap_pos, mocap_quat)
    data/demo_<k>/rewards, dones, labels          as for the other suites (labels: the core's
                                                  ``metaworld`` layout, so never a rotation class)

Only successful episodes are kept; a failed attempt is retried from the next init
state (variation) with its own seed, as for the other suites.

Example (one demo of closing the drawer, about a second):
    >>> import tempfile, h5py
    >>> from prigo_harness.training.demos import main
    >>> out = tempfile.mkdtemp()
    >>> main(["--suite", "metaworld_mt10", "--tasks", "drawer-close-v3", "--episodes", "1",
    ...       "--out", out, "--no-progress"])
    0
    >>> with h5py.File(f"{out}/metaworld_mt10.hdf5") as f:
    ...     demo = f["data/demo_0"]
    ...     demo["actions"].shape[1], demo["obs/state"].shape[1], demo.attrs["task"], int(demo["dones"][-1])
    (4, 39, 'drawer-close-v3', 1)
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import numpy as np

from ...errors import ConfigError
from ...rollout import rollout
from ...vocabulary import CLASS_NAMES
from ...training.demos import THRESHOLD_FLAGS, Recording, task_demos, write_total

#: The core's action layout preset of Meta-World's actions.
LAYOUT = "metaworld"


class MetaWorldRecording(Recording):
    """A :class:`~prigo_harness.training.demos.Recording` of a Meta-World episode: the flat
    observation under ``obs/state`` and MuJoCo's state from the env itself."""

    def before(self, env: Any, obs: np.ndarray, action: np.ndarray, intended: np.ndarray) -> None:
        self.obs.setdefault("state", []).append(np.asarray(obs, dtype=np.float64))
        self.states.append(env.unwrapped.sim_state())
        self.actions.append(action)
        self.intended_actions.append(intended)


def record_episode(env: Any, init_state: int, noise: float, seed: int) -> dict[str, Any]:
    """Meta-World's scripted policy once on ``env``; the episode's arrays and its success."""
    from .expert import MetaWorldExpert

    rec = MetaWorldRecording()
    expert = MetaWorldExpert(env, noise=noise, seed=seed)
    outcome = rollout(
        env, expert, seed=seed, init_state=init_state,
        before_step=lambda obs, action: rec.before(env, obs, action, expert.intended),
        on_step=lambda t: rec.after(t.reward, t.terminated),
    )
    out = rec.arrays()
    out["success"] = outcome.success
    return out


def metaworld_main(args: argparse.Namespace) -> int:
    """``demos`` for a Meta-World suite (``args`` from the demos command line)."""
    import h5py
    from tqdm import tqdm

    from ... import envs
    from ...envs.spec import load_suite

    if args.variant != "nominal" or args.render:
        raise ConfigError("Meta-World demos are nominal and state-only (no --variant, no --render)")
    suite = load_suite(args.suite)
    keys = args.tasks if args.tasks else [t.name for t in suite.tasks]
    tasks = [suite.task(int(k) if str(k).isdigit() else k) for k in keys]
    thr = {k: getattr(args, k) for k in THRESHOLD_FLAGS}
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / f"{suite.name}.hdf5"
    bar = tqdm(total=len(tasks) * args.episodes, desc=f"demos {suite.name}", disable=args.no_progress, file=sys.stderr)
    with h5py.File(path, "a") as f:
        data = f.require_group("data")
        data.attrs.update(suite=suite.name, variant="nominal", labels_from=args.labels_from, action_layout=LAYOUT)
        data.attrs["env_args"] = json.dumps(
            {"env_name": envs.env_id(suite.name), "type": "gymnasium", "env_kwargs": {"suite": suite.name},
             "benchmark": suite.benchmark, "benchmark_seed": suite.seed, "controller": "metaworld_mocap",
             "step_budget": suite.step_budget}
        )
        data.attrs["label_thresholds"] = json.dumps(thr)
        data.attrs["labels_taxonomy"] = json.dumps(list(CLASS_NAMES))
        for task in tasks:
            env = envs.make(suite.name, task.index)
            task_demos(f, env, suite, task, args, thr, record_episode, bar.update, LAYOUT)
            env.close()
        write_total(data)
    bar.close()
    print(f"wrote {path}", file=sys.stderr)
    return 0
