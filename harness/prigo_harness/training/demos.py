"""Scripted-expert demonstrations in LIBERO/robomimic-style HDF5, with hard primitive labels.

``python -m prigo_harness demos --suite libero_goal --episodes 50 --out demos/`` writes
``demos/<suite>.hdf5`` (``<suite>_shifted.hdf5`` for the shifted variant)::

    data                       attrs: env_args (JSON), suite, variant, total, label thresholds
    data/demo_<k>              attrs: task, task_index, instruction, init_state, num_samples,
                                      success, noise, seed
    data/demo_<k>/actions      (T, 7) float32   OSC_POSE delta actions, gripper -1 open / +1 close
    data/demo_<k>/intended_actions (T, 7) float32  the expert's action before its exploration noise
    data/demo_<k>/obs/<key>    (T, ...)         observation before each action
    data/demo_<k>/states       (T, S) float64   MuJoCo state (time, qpos, qvel) before each action
    data/demo_<k>/rewards      (T,) float32
    data/demo_<k>/dones        (T,) uint8       1 at the final (successful) step
    data/demo_<k>/labels       (T,) uint8       hard primitive label of each action (core), from
                                                the intended actions unless --labels-from executed

Demos start from training init states (``--first-init-state``, default
:data:`~prigo_harness.envs.spec.TRAINING_INIT_START` = 1000, drawn by the same seeded rule
as the others), never from the evaluation (0-49) or calibration (50-59) ones, and each
demo records the state it started from (``init_state``): the checkpoints trained on them
record the states they learned from, and ``run`` refuses to evaluate on those. Only
successful episodes are kept (as in LIBERO); a failed attempt is retried from the
next training init state. Each demo is written in one go after its episode ends, so an
interrupted run leaves a valid file with every finished demo; rerunning appends.

Default label thresholds (``--trans 0.1 --rot 0.15 --grip 0.5``, in normalized action
units) come from the measured distribution of expert actions (see
``results/primitive_histograms.md``): noise-free holding phases have translation norms
below 0.05 (about 0.09 with the default noise of 0.05 per dimension) while moving phases
run at 0.3 or more (translation-norm quartiles 0.31 / 0.38 / 0.84); wrist corrections
stay near 0.09 (median rotation norm) while deliberate turns run at 0.5 (95th percentile
0.32); gripper commands switch between -1 and +1, a width change of 1.

Example (one demo of pressing the button, about 3 s):
    >>> import tempfile, h5py
    >>> from prigo_harness.training.demos import main
    >>> out = tempfile.mkdtemp()
    >>> main(["--suite", "libero_goal", "--tasks", "press_the_button", "--episodes", "1",
    ...       "--out", out, "--no-progress"])
    0
    >>> with h5py.File(f"{out}/libero_goal.hdf5") as f:
    ...     demo = f["data/demo_0"]
    ...     demo.attrs["task"], int(demo.attrs["num_samples"]), demo["labels"].shape, int(demo["dones"][-1])
    ('press_the_button', 56, (56,), 1)
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

from ..cli import command_parser
from ..envs.spec import TRAINING_INIT_START
from ..errors import ConfigError, PriGoError
from ..rollout import rollout
from ..suite_kinds import kind_of
from ..vocabulary import DEFAULT_THRESHOLDS, LABEL_SOURCE_KEYS, LABEL_SOURCES

# Thresholds as --trans/--rot/--grip flags and as the file's label_thresholds attribute.
THRESHOLD_FLAGS = DEFAULT_THRESHOLDS._asdict()


def label_actions(actions: np.ndarray, trans: float, rot: float, grip: float, layout: str = "libero") -> np.ndarray:
    """Hard primitive labels of one trajectory from the native core (imported lazily);
    ``layout`` names the core's action layout preset (``metaworld``: 4-D, no rotation)."""
    try:
        from ..method import ActionLayout, hard_labels
    except ImportError as e:  # the native extension is not built
        raise PriGoError("hard labels need the native core (prigo_harness._core); build it or pass --no-labels") from e
    return np.asarray(hard_labels(actions, trans=trans, rot=rot, grip=grip, layout=ActionLayout.preset(layout)), dtype=np.uint8)


class Recording:
    """One demo as it is recorded: the observation and the simulator state each action
    is applied to, the executed and the intended action, and the env's reward and done flag."""

    def __init__(self) -> None:
        self.obs: dict[str, list[np.ndarray]] = {}
        self.states: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []
        self.intended_actions: list[np.ndarray] = []
        self.rewards: list[float] = []
        self.dones: list[int] = []

    def before(self, env: Any, obs: dict[str, np.ndarray], action: np.ndarray, intended: np.ndarray) -> None:
        for k, v in obs.items():
            self.obs.setdefault(k, []).append(v)
        # (time, qpos, qvel) before the step; the expert only reads the simulator.
        self.states.append(env.unwrapped.sim_env.sim.get_state().flatten())
        self.actions.append(action)
        self.intended_actions.append(intended)

    def after(self, reward: float, done: bool) -> None:
        self.rewards.append(reward)
        self.dones.append(int(done))

    def arrays(self) -> dict[str, Any]:
        keys = ("actions", "intended_actions", "states", "rewards", "dones")
        out: dict[str, Any] = {k: np.asarray(getattr(self, k)) for k in keys}
        out["obs"] = {k: np.asarray(v) for k, v in self.obs.items()}
        return out


def scripted_expert(env: Any, noise: float, seed: int) -> Any:
    """The robosuite scene's scripted expert (LIBERO-style suites and chains) on ``env``."""
    from ..envs.experts import Expert

    return Expert(env.unwrapped, noise=noise, seed=seed)


def record_expert(env: Any, expert: Any, **rollout_args: Any) -> dict[str, Any]:
    """Runs ``expert`` on ``env`` through :func:`~prigo_harness.rollout.rollout` (with
    ``rollout_args``: seed, init state) and records every step; returns the episode's
    arrays and whether it succeeded."""
    rec = Recording()
    outcome = rollout(
        env, expert, **rollout_args,
        before_step=lambda obs, action: rec.before(env, obs, action, expert.intended),
        on_step=lambda t: rec.after(t.reward, t.terminated),
    )
    return {**rec.arrays(), "success": outcome.success}


def write_demo(group: Any, ep: dict[str, Any], labels: np.ndarray | None, attrs: dict[str, Any]) -> None:
    """Writes one episode into an (empty) HDF5 group."""
    group.create_dataset("actions", data=ep["actions"].astype(np.float32))
    if "intended_actions" in ep:
        group.create_dataset("intended_actions", data=ep["intended_actions"].astype(np.float32))
    group.create_dataset("states", data=ep["states"])
    group.create_dataset("rewards", data=ep["rewards"].astype(np.float32))
    group.create_dataset("dones", data=ep["dones"].astype(np.uint8))
    if labels is not None:
        group.create_dataset("labels", data=labels)
    for k in ("lookahead_actions", "oracle_labels", "chunk_start"):  # panet-dagger's: the oracle's look-ahead, its classes, chunk starts
        if k in ep:
            group.create_dataset(k, data=ep[k].astype(np.float32) if ep[k].dtype.kind == "f" else ep[k])
    obs = group.create_group("obs")
    for k, v in ep["obs"].items():
        obs.create_dataset(k, data=v, compression="gzip" if v.dtype == np.uint8 else None)
    for k, v in attrs.items():
        group.attrs[k] = v
    group.attrs["num_samples"] = len(ep["actions"])


def append_demo(f: Any, ep: dict[str, Any], labels: np.ndarray | None, attrs: dict[str, Any]) -> None:
    """Writes ``ep`` as the next ``data/demo_<k>`` and flushes; a failed write leaves no
    half-written demo behind."""
    data = f["data"]
    name = f"demo_{len([k for k in data if k.startswith('demo_')])}"
    try:
        write_demo(data.create_group(name), ep, labels, attrs)
    except BaseException:
        del data[name]
        raise
    f.flush()


def dagger_policy(path: Path) -> Optional[str]:
    """The digest of the policy whose DAgger episodes a file holds (``None``: no file, or
    one written before DAgger files named their policy)."""
    import h5py

    if not Path(path).is_file():
        return None
    with h5py.File(path, "r") as f:
        d = f["data"].attrs.get("policy_digest") if "data" in f else None
    return None if d is None else str(d)


def drop_if_other_policy(path: Path, policy: Path) -> None:
    """Deletes the DAgger work file ``path`` unless it holds ``policy``'s episodes (a round
    before a retraining, or a file that names no policy): a build then records the round
    afresh, where ``dagger_header`` would refuse to append to it."""
    from ..policies.checkpoints import digest

    if Path(path).is_file() and dagger_policy(Path(path)) != digest(policy):
        Path(path).unlink()


def dagger_header(data: Any, suite: str, thresholds: dict[str, float], policy: Path) -> None:
    """The attributes of a DAgger file's ``data`` group (``dagger``, LIBERO-style suites and
    chains): labels of the expert's intended actions in the full taxonomy, and the digest of
    the round's policy. A rerun after a kill appends only the missing episodes, so a file that
    already holds episodes of another policy (or of an unnamed one) is a ConfigError: its
    episodes are not this policy's round."""
    import json

    from ..policies.checkpoints import digest
    from ..vocabulary import CLASS_NAMES

    mine, have = digest(policy), data.attrs.get("policy_digest")
    if any(k.startswith("demo_") for k in data) and have != mine:
        raise ConfigError(f"{data.file.filename} holds DAgger episodes of another policy ({have or 'not named'}, "
                          f"not {mine} of {policy}); delete it to run this policy's round")
    data.attrs.update(suite=suite, variant="nominal", label_thresholds=json.dumps(thresholds), labels_from="intended",
                      labels_taxonomy=json.dumps(list(CLASS_NAMES)), source="dagger", policy_digest=mine)


def write_total(data: Any) -> None:
    """Sets the file's ``total`` attribute: steps over all demos."""
    data.attrs["total"] = sum(int(data[k].attrs["num_samples"]) for k in data if k.startswith("demo_"))


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = command_parser("demos", "Write scripted-expert demonstrations (HDF5).")
    ap.add_argument("--suite", required=True)
    ap.add_argument("--tasks", nargs="*", default=None, help="task names or indices (default: all)")
    ap.add_argument("--episodes", type=int, required=True, help="successful demos per task")
    ap.add_argument("--out", type=Path, required=True, help="output directory")
    ap.add_argument("--variant", default="nominal")
    ap.add_argument("--noise", type=float, default=0.05, help="std of the expert's arm-action noise")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--first-init-state", type=int, default=TRAINING_INIT_START,
                    help="first training init state of each task (evaluation and calibration states are refused)")
    ap.add_argument("--render", action="store_true", help="also record agentview images (needs MUJOCO_GL)")
    ap.add_argument("--no-labels", action="store_true", help="skip the core's hard labels")
    ap.add_argument("--labels-from", choices=LABEL_SOURCES, default=LABEL_SOURCES[0],
                    help="label the expert's intended (noise-free) actions or the executed ones")
    for k, v in THRESHOLD_FLAGS.items():
        ap.add_argument(f"--{k}", type=float, default=v, help="label threshold")
    ap.add_argument("--no-progress", action="store_true")
    return ap.parse_args(argv)


def demo_labels(args: argparse.Namespace, ep: dict[str, Any], thr: dict[str, float], layout: str = "libero") -> np.ndarray | None:
    """The hard labels of one demo's actions (``--labels-from``), or None (``--no-labels``)."""
    if args.no_labels:
        return None
    return label_actions(ep[LABEL_SOURCE_KEYS[args.labels_from]].astype(np.float64), **thr, layout=layout)


def task_demos(f: Any, env: Any, suite: Any, task: Any, args: argparse.Namespace, thr: dict[str, float],
               record: Callable[[Any, int, float, int], dict[str, Any]], done_one: Callable[[int], Any],
               layout: str = "libero") -> None:
    """``args.episodes`` successful demos of one task appended to ``f``: ``record(env, init,
    noise, seed)`` runs one expert episode; a failed attempt is retried from the next init
    state, with its own seed."""
    done, attempt = 0, 0
    while done < args.episodes:
        if attempt >= 4 * args.episodes + 10:
            raise PriGoError(f"expert keeps failing on {task.name!r}: {done} of {attempt} attempts succeeded")
        init = args.first_init_state + attempt
        seed = args.seed * 100_003 + task.index * 1009 + attempt
        ep = record(env, init, args.noise, seed)
        attempt += 1
        if not ep["success"]:
            continue
        append_demo(f, ep, demo_labels(args, ep, thr, layout), {
            "task": task.name, "task_index": task.index, "instruction": task.instruction,
            "init_state": init, "success": True, "noise": args.noise, "seed": seed,
        })
        done += 1
        done_one(1)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m prigo_harness demos``; returns the exit status."""
    args = parse_args(argv)
    if args.episodes <= 0:
        raise ConfigError(f"--episodes must be positive, got {args.episodes}")
    if args.first_init_state < TRAINING_INIT_START:
        raise ConfigError(f"--first-init-state {args.first_init_state} is an evaluation or calibration state; demos start "
                          f"at {TRAINING_INIT_START} or later")
    kind = kind_of(args.suite)
    return int(kind.load(kind.demos)(args))


if __name__ == "__main__":
    raise SystemExit(main())
