"""``dagger``: one round of DAgger with the re-entrant scripted experts.

The current policy runs its own episodes (unguided, through the harness's wrapper) from
fresh training init states of each task; after ``k`` steps (a whole number of chunks,
drawn per episode) a fresh expert takes over from the state the policy reached
(:class:`~prigo_harness.envs.experts.Expert` with ``takeover=True``, as
:mod:`~prigo_harness.envs.experts.takeover` measures it) and finishes the task; the
expert's part is recorded as a demo (its executed actions with the demos' exploration
noise, and its intended ones), so the policy learns how to recover from where it drifts.
Episodes where the policy succeeded first, left the task impossible (an object off the
table, a container tipped) or the expert failed add nothing.

Why not a label per visited state: a fresh expert decides its stage from the state at
each step, and along an expert's own trajectory it agreed with the running expert on only
24% of the steps (libero_goal, put the bowl on the plate): per-state labels would be a
chunk of unrelated first moves, not a trajectory a chunking policy can learn.

Round ``r`` starts at training init state ``TRAINING_INIT_START + r * DAGGER_ROUND_STRIDE`` (the
scripted demos use ``TRAINING_INIT_START ..``), so no round reuses another's states, and
none is an evaluation or calibration state. ``train-policy --extra-demos`` then learns the
aggregate.

Example (a two-step policy on the button, one DAgger episode: the policy's steps, then the expert):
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
    ...       "--tasks", "press_the_button", "--out", str(d / "dagger.hdf5"), "--no-progress"])
    0
    >>> with h5py.File(d / "dagger.hdf5") as f:
    ...     g = f["data/demo_0"]
    ...     int(g.attrs["init_state"]), int(g.attrs["round"]), int(g.attrs["takeover_step"]) % 8, bool(g["dones"][-1])
    (11000, 1, 0, True)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from ..cli import command_parser
from ..envs.spec import DAGGER_ROUND_STRIDE, PANET_DAGGER_ROUND, TRAINING_INIT_START
from ..errors import ConfigError, SimulationError
from ..suite_kinds import KINDS, kind_of
from ..vocabulary import DEFAULT_THRESHOLDS
from .demos import append_demo, dagger_header, label_actions, record_expert, write_total



def dagger_episode(suite: str, task: int, policy: Any, init_state: int, seed: int, k: int, noise: float,
                   step_budget: Optional[int]) -> Optional[dict[str, Any]]:
    """The policy for ``k`` env steps from ``init_state`` (unguided), then a fresh expert
    taking over from the state it reached, recorded as a demo (the expert's noisy executed
    and intended actions); None when there is nothing to learn (the policy succeeded
    first, or left the task impossible) or the expert failed."""
    from .. import envs
    from ..envs.experts import Expert
    from ..envs.experts.takeover import Resume, impossible
    from ..policies.wrapper import PrimitiveGuidanceWrapper
    from ..rollout import rollout

    env = envs.make(suite, task, step_budget=step_budget)
    raw = env.unwrapped
    w = PrimitiveGuidanceWrapper(env, policy, n_action_steps=policy.n_action_steps)
    last: dict[str, Any] = {}

    def keep(t: Any) -> None:
        last["obs"], last["info"] = t.next_obs, t.info

    try:
        out = rollout(w, seed=seed, init_state=init_state, max_steps=max(1, k // policy.n_action_steps), on_step=keep)
        if out.terminated or out.truncated or impossible(raw):
            return None
        expert = Expert(raw, noise=noise, seed=seed, takeover=True)
        ep = record_expert(Resume(env, last["obs"], last["info"]), expert, seed=None)
    except SimulationError:  # the policy's or the expert's motion broke the physics
        return None
    finally:
        w.close()
    if not ep["success"] or not len(ep["actions"]):
        return None
    return {**ep, "takeover_step": int(raw.steps - len(ep["actions"]))}


def parse_args(argv: Optional[Sequence[str]]) -> argparse.Namespace:
    ap = command_parser("dagger", __doc__.split("\n\n")[0])
    ap.add_argument("--suite", required=True, choices=[s for k in KINDS if k.dagger for s in k.suites])
    ap.add_argument("--policy", type=Path, required=True, help="the current policy's checkpoint")
    ap.add_argument("--round", type=int, required=True, help="round number (>= 1): picks its own training init states")
    ap.add_argument("--episodes", type=int, required=True, help="policy episodes per task")
    ap.add_argument("--tasks", nargs="*", default=None, help="task names or indices (default: all; not for the chains)")
    ap.add_argument("--chains", type=int, default=None,
                    help="chains: chains of the round (default: --episodes per subtask, kinds/chains/dagger.py)")
    ap.add_argument("--step-budget", type=int, default=None, help="override the suite's step budget")
    ap.add_argument("--noise", type=float, default=0.05, help="std of the expert's arm-action noise (as the demos')")
    ap.add_argument("--max-takeover", type=float, default=0.6,
                    help="the policy's steps before the expert takes over: a multiple of its chunk, uniform up to this "
                         "fraction of the step budget (default 0.6)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True, help="HDF5 file the labelled episodes are appended to")
    ap.add_argument("--no-progress", action="store_true")
    return ap.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> int:
    a = parse_args(argv)
    if a.round < 1 or a.episodes < 1:
        raise ConfigError(f"--round and --episodes must be >= 1, got {a.round} and {a.episodes}")
    if a.round >= PANET_DAGGER_ROUND:
        raise ConfigError(f"--round must be below {PANET_DAGGER_ROUND}: that round's training states are PANet's (panet-dagger)")
    kind = kind_of(a.suite)
    return kind.load(kind.dagger)(a)


def tasks_main(a: argparse.Namespace) -> int:
    """One DAgger round on the tasks of a suite whose episodes are tasks (:func:`main`'s
    parsed arguments): ``--episodes`` per task, appended to ``--out``."""
    import h5py
    from tqdm import tqdm

    from ..envs.experts.takeover import takeover_steps
    from ..envs.spec import load_suite
    from ..policies.factory import policy_from_checkpoint

    spec = load_suite(a.suite)
    tasks = [spec.task(int(k) if str(k).isdigit() else k) for k in (a.tasks or range(len(spec.tasks)))]
    policy = policy_from_checkpoint(a.policy)
    first = TRAINING_INIT_START + a.round * DAGGER_ROUND_STRIDE
    budget = a.step_budget or spec.step_budget
    thr = DEFAULT_THRESHOLDS._asdict()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    bar = tqdm(total=len(tasks) * a.episodes, desc=f"dagger {a.suite} round {a.round}", disable=a.no_progress, file=sys.stderr)
    with h5py.File(a.out, "a") as f:
        data = f.require_group("data")
        dagger_header(data, a.suite, thr, a.policy)
        done = {(str(g.attrs["task"]), int(g.attrs["init_state"])) for g in data.values()}
        for task in tasks:
            for k in range(a.episodes):
                init, seed = first + k, a.seed * 100_003 + task.index * 1009 + a.round * 101 + k
                if (task.name, init) in done:  # a rerun after a kill appends only what is missing
                    bar.update(1)
                    continue
                # The takeover step: drawn per episode from its own seed, so a rerun draws the same.
                steps = takeover_steps(seed, a.max_takeover, budget, policy.n_action_steps)
                ep = dagger_episode(a.suite, task.index, policy, init, seed, steps, a.noise, a.step_budget)
                bar.update(1)
                if ep is None:
                    continue
                labels = label_actions(ep["intended_actions"].astype(np.float64), **thr)
                append_demo(f, ep, labels, {"task": task.name, "task_index": task.index, "instruction": task.instruction,
                                            "init_state": init, "success": True, "noise": a.noise, "seed": seed,
                                            "round": a.round, "takeover_step": ep["takeover_step"], "policy": str(a.policy)})
        write_total(data)
    bar.close()
    print(f"wrote {a.out}", file=sys.stderr)
    return 0

