"""``dagger``: one round of DAgger with the re-entrant scripted experts.

The current policy runs its own episodes (unguided, through the harness's wrapper) from
fresh training init states of each task; at every state it visits, a fresh expert
constructed on that state (:class:`~prigo_harness.envs.experts.Expert` with
``takeover=True``: it decides from the state where in its plan it is) says what it would
do, and that intended action is the state's label. The episode is recorded up to its end,
or up to the first step after which the task is impossible (an object off the table or a
container tipped: no label can fix it), as a demo whose ``actions`` and
``intended_actions`` are the expert's labels and whose ``policy_actions`` are what the
policy executed. ``train-policy --extra-demos`` then learns the aggregate.

Round ``r`` starts at training init state ``TRAINING_INIT_START + r * ROUND_STRIDE`` (the
scripted demos use ``TRAINING_INIT_START ..``), so no round reuses another's states, and
none is an evaluation or calibration state.

Example (a two-step policy on the button, one DAgger episode of 16 steps):
    >>> import tempfile, h5py
    >>> from pathlib import Path
    >>> from prigo_harness.training import demos, train
    >>> d = Path(tempfile.mkdtemp())
    >>> demos.main(["--suite", "libero_goal", "--tasks", "press_the_button", "--episodes", "1",
    ...             "--out", str(d), "--no-progress"])
    0
    >>> train.main_policy(["--suite", "libero_goal", "--kind", "flow", "--demos", str(d), "--out", str(d / "fp"),
    ...                    "--steps", "2", "--no-progress"])
    0
    >>> main(["--suite", "libero_goal", "--policy", str(d / "fp"), "--round", "1", "--episodes", "1",
    ...       "--tasks", "press_the_button", "--step-budget", "16", "--out", str(d / "dagger.hdf5"), "--no-progress"])
    0
    >>> with h5py.File(d / "dagger.hdf5") as f:
    ...     g = f["data/demo_0"]
    ...     int(g.attrs["init_state"]), int(g.attrs["round"]), g["actions"].shape, g["policy_actions"].shape
    (11000, 1, (16, 7), (16, 7))
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Optional, Sequence

import gymnasium as gym
import numpy as np

from ..envs.spec import TRAINING_INIT_START
from ..errors import ConfigError, SimulationError
from ..vocabulary import CLASS_NAMES, DEFAULT_THRESHOLDS, LIBERO_SUITES
from .demos import Recording, append_demo, label_actions, write_total

#: Training init states between two rounds' first states.
ROUND_STRIDE = 10_000


class ExpertLabels(gym.Wrapper):
    """Records every step the policy takes: the observation and simulator state before it,
    the executed action, and the label a fresh re-entrant expert gives that state."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.rec = Recording()
        self.policy_actions: list[np.ndarray] = []
        self.obs: Any = None
        #: Steps recorded before the task became impossible (None: it never did).
        self.possible_until: Optional[int] = None

    def reset(self, **kw: Any) -> tuple[Any, dict]:
        self.obs, info = self.env.reset(**kw)
        return self.obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict]:
        from ..envs.experts import Expert
        from ..envs.experts.takeover import impossible

        raw = self.env.unwrapped
        if self.possible_until is None and impossible(raw):
            self.possible_until = len(self.rec.actions)
        if self.possible_until is None:
            expert = Expert(raw, takeover=True)
            expert.act(self.obs)
            label = np.asarray(expert.intended, dtype=np.float32)
            self.rec.before(self.env, self.obs, label, label)
            self.policy_actions.append(np.asarray(action, dtype=np.float32))
        self.obs, reward, terminated, truncated, info = self.env.step(action)
        if self.possible_until is None:
            self.rec.after(float(reward), bool(terminated))
        return self.obs, reward, terminated, truncated, info


def dagger_episode(suite: str, task: int, policy: Any, init_state: int, seed: int, step_budget: Optional[int]) -> dict[str, Any]:
    """One policy episode labelled by the expert (see the module docstring)."""
    from .. import envs
    from ..policies.native import NativeChunkPolicy
    from ..policies.wrapper import PrimitiveGuidanceWrapper
    from ..rollout import rollout

    env = ExpertLabels(envs.make(suite, task, step_budget=step_budget))
    w = PrimitiveGuidanceWrapper(env, NativeChunkPolicy(policy), n_action_steps=policy.n_action_steps)
    try:
        out = rollout(w, seed=seed, init_state=init_state)
        success = out.success
    except SimulationError:  # the policy broke the physics: keep what came before
        success = False
    finally:
        w.close()
    ep = env.rec.arrays()
    ep["policy_actions"] = np.asarray(env.policy_actions)
    ep["success"] = success
    return ep


def parse_args(argv: Optional[Sequence[str]]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="prigo_harness dagger", description=__doc__.split("\n\n")[0])
    ap.add_argument("--suite", required=True, choices=LIBERO_SUITES)
    ap.add_argument("--policy", type=Path, required=True, help="the current policy's checkpoint")
    ap.add_argument("--round", type=int, required=True, help="round number (>= 1): picks its own training init states")
    ap.add_argument("--episodes", type=int, required=True, help="policy episodes per task")
    ap.add_argument("--tasks", nargs="*", default=None, help="task names or indices (default: all)")
    ap.add_argument("--step-budget", type=int, default=None, help="override the suite's step budget")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True, help="HDF5 file the labelled episodes are appended to")
    ap.add_argument("--no-progress", action="store_true")
    return ap.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> int:
    import h5py
    from tqdm import tqdm

    from ..envs.spec import load_suite
    from ..policies.checkpoints import load_policy

    a = parse_args(argv)
    if a.round < 1 or a.episodes < 1:
        raise ConfigError(f"--round and --episodes must be >= 1, got {a.round} and {a.episodes}")
    spec = load_suite(a.suite)
    tasks = [spec.task(int(k) if str(k).isdigit() else k) for k in (a.tasks or range(len(spec.tasks)))]
    policy = load_policy(a.policy)
    first = TRAINING_INIT_START + a.round * ROUND_STRIDE
    thr = DEFAULT_THRESHOLDS._asdict()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    bar = tqdm(total=len(tasks) * a.episodes, desc=f"dagger {a.suite} round {a.round}", disable=a.no_progress, file=sys.stderr)
    with h5py.File(a.out, "a") as f:
        data = f.require_group("data")
        data.attrs.update(suite=a.suite, variant="nominal", label_thresholds=json.dumps(thr), labels_from="intended",
                          labels_taxonomy=json.dumps(list(CLASS_NAMES)), source="dagger")
        done = {(str(g.attrs["task"]), int(g.attrs["init_state"])) for g in data.values()}
        for task in tasks:
            for k in range(a.episodes):
                init, seed = first + k, a.seed * 100_003 + task.index * 1009 + a.round * 101 + k
                if (task.name, init) in done:  # a rerun after a kill appends only what is missing
                    bar.update(1)
                    continue
                ep = dagger_episode(a.suite, task.index, policy, init, seed, a.step_budget)
                bar.update(1)
                if len(ep["actions"]) == 0:
                    continue
                labels = label_actions(ep["intended_actions"].astype(np.float64), **thr)
                append_demo(f, ep, labels, {"task": task.name, "task_index": task.index, "instruction": task.instruction,
                                            "init_state": init, "success": bool(ep["success"]), "noise": 0.0, "seed": seed,
                                            "round": a.round, "policy": str(a.policy)})
        write_total(data)
    bar.close()
    print(f"wrote {a.out}", file=sys.stderr)
    return 0

