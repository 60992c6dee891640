"""``panet-dagger``: PANet's own DAgger: the states a guided policy visits, labelled with the oracle's target.

PANet's *online accuracy* (issue 24's goal: 70%) scores its argmax against the oracle's
target on the states a guided policy visits: Table 1's oracle arm, where the policy is
guided by a fresh scripted expert's look-ahead at each chunk
(:class:`~prigo_harness.policies.oracle.OraclePredictor`). The PANets learn something else:
the *running* expert's labels (Eq. 2 of its intended actions), on the expert's states (the
demos) and on the expert's part of the policies' DAgger episodes. On the expert's own
states the two targets agree on only 68-77% of the steps (``oracle-agreement``): a fresh
expert first turns the wrist upright and rises clear where a running one goes straight on.

This command records the oracle arm's episodes themselves (the policy guided by the oracle,
exactly as ``run --arms oracle`` runs it, through the run's own
:class:`~prigo_harness.run.worker.Worker`) from training init states of their own
(:data:`~prigo_harness.envs.spec.PANET_DAGGER_ROUND`'s, none a policy's DAgger state), and
stores at every executed step the oracle's look-ahead for that step (position ``j`` of its
chunk: the look-ahead's ``j``-th action, ``lookahead_actions``). The step's
``intended_actions``, what ``train-panet --extra-demos`` learns, hold the oracle's target
where the policies go: with ``--target chunk`` (the default) the look-ahead action of the
chunk's most frequent oracle class at every step of the chunk, since a PANet of one
prediction per chunk (the paper's) is scored against all of the chunk's steps; with
``--target position`` the step's own look-ahead action. Labelled as one trajectory per episode, a chunk's first action takes the
previous chunk's last width as its previous one, where the oracle labels each look-ahead
alone: the file keeps the oracle's own classes as ``oracle_labels`` and the command prints
how many steps differ. :func:`online_accuracy` scores a PANet on such a file offline
(PANet's prediction at each chunk's first step, held for the chunk, against the oracle's
class of each executed step, as ``run`` scores the oracle arm): on a file recorded from the
calibration states (``--first-init-state 50``, measurement only; such a file is refused as
training data by ``run``'s training-state check of the PANet that learned it) two PANets
are compared on identical states.

Example (one short oracle-arm episode of the shipped FP on the button; the file's steps
carry the oracle's look-ahead, and the shipped PANet is scored on them):
    >>> import tempfile, h5py
    >>> from pathlib import Path
    >>> out = Path(tempfile.mkdtemp()) / "panet_dagger.hdf5"
    >>> main(["--suite", "libero_goal", "--policies", "fp", "--tasks", "press_the_button", "--episodes", "1",
    ...       "--step-budget", "24", "--out", str(out), "--no-progress"])
    0
    >>> with h5py.File(out) as f:
    ...     g = f["data/demo_0"]
    ...     int(g.attrs["init_state"]), len(g["actions"]), int(g["chunk_start"][:].sum())
    (81000, 24, 3)
    >>> hits, steps = online_accuracy(out, "libero_goal")
    >>> steps, 0 <= hits <= steps
    (24, True)
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any, NamedTuple, Optional, Sequence

import gymnasium as gym
import numpy as np

from ..cli import command_parser
from ..envs.spec import DAGGER_ROUND_STRIDE, PANET_DAGGER_ROUND, TRAINING_INIT_START
from ..errors import ConfigError
from ..suite_kinds import LIBERO
from ..vocabulary import DEFAULT_THRESHOLDS, PANET_DAGGER_TARGETS, POLICIES
from .demos import Recording, append_demo, dagger_header, label_actions, write_total

#: The first training init state of PANet's DAgger (81000).
PANET_DAGGER_START = TRAINING_INIT_START + PANET_DAGGER_ROUND * DAGGER_ROUND_STRIDE
#: ``build-reference``'s oracle-arm episodes per task and policy for the PANets (0: none):
#: learned alone, 20 raised PANet's online accuracy on the calibration states from 45.7-58.9%
#: to 62.6-75.9% (results/panet/online_accuracy_suites.md).
PANET_DAGGER_EPISODES = 20


class LookaheadRecorder(gym.Wrapper):
    """The env the guided policy steps, recording each step as a demo step: the
    observation and simulator state the action is applied to, the executed action, and the
    oracle's intended action and class at the step's position in its chunk (read from the
    worker's fixed target, which predicts once per chunk before the chunk's steps)."""

    def __init__(self, env: gym.Env, worker: Any) -> None:
        super().__init__(env)
        self.worker = worker
        self.rec = Recording()
        self.oracle_labels: list[int] = []
        self.chunk_start: list[int] = []
        self._obs: Optional[dict] = None
        self._seen: Any = None
        self._j = 0

    def reset(self, **kwargs: Any):
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def step(self, action: Any):
        oracle = self.worker.fixed.oracle
        if oracle.last_actions is not self._seen:  # a new chunk's look-ahead
            self._seen, self._j = oracle.last_actions, 0
        self.chunk_start.append(int(self._j == 0))
        self.rec.before(self.env, self._obs, np.asarray(action, dtype=np.float64), oracle.last_actions[self._j])
        self.oracle_labels.append(int(oracle.last_labels[self._j]))
        self._j += 1
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.rec.after(float(reward), bool(terminated))
        self._obs = obs
        return obs, reward, terminated, truncated, info

    def episode(self) -> dict[str, Any]:
        ep = self.rec.arrays()
        return {**ep, "lookahead_actions": ep["intended_actions"], "oracle_labels": np.asarray(self.oracle_labels, dtype=np.uint8),
                "chunk_start": np.asarray(self.chunk_start, dtype=np.uint8)}


def chunk_spans(chunk_start: np.ndarray) -> list[tuple[int, int]]:
    """(first, end) steps of each chunk of an episode, from its ``chunk_start`` flags."""
    bounds = [*np.flatnonzero(chunk_start), len(chunk_start)]
    if bounds[0] != 0:
        raise ConfigError("an episode's first step must start a chunk")
    return list(zip(bounds[:-1], bounds[1:]))


def chunk_target(lookahead: np.ndarray, oracle_labels: np.ndarray, chunk_start: np.ndarray) -> np.ndarray:
    """Each step's target under ``--target chunk``: for every chunk, the look-ahead action at
    the chunk's first step of its most frequent oracle class (ties: the lower class), at
    every step of the chunk."""
    out = np.array(lookahead, copy=True)
    for a, b in chunk_spans(chunk_start):
        mode = np.bincount(oracle_labels[a:b]).argmax()
        out[a:b] = lookahead[a + int(np.flatnonzero(oracle_labels[a:b] == mode)[0])]
    return out


def record_episode(worker: Any, key: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """One oracle-arm episode of ``key`` (arm ``oracle``, full taxonomy): its recorded
    steps and its run record."""
    taps: list[LookaheadRecorder] = []

    def tap(env: gym.Env) -> LookaheadRecorder:
        taps.append(LookaheadRecorder(env, worker))
        return taps[-1]

    rec = worker.run(key, tap=tap)
    if "error" in rec:
        raise ConfigError(f"{key.slug()}: {rec['error']['type']}: {rec['error']['message']}")
    return taps[0].episode(), rec


def online_accuracy(path: Path, suite: str, panet: Optional[Path] = None, checkpoints: Optional[Path] = None) -> tuple[int, int]:
    """(hits, steps): a full-taxonomy PANet (``panet``, default the suite's shipped one)
    against the oracle's class of every executed step of the file's episodes; its
    prediction at each chunk's first step (from the observation history the wrapper gives
    it there) holds for the chunk, as ``run`` scores the oracle arm."""
    per = episode_hits(path, suite, panet, checkpoints)
    return sum(h for h, _ in per), sum(n for _, n in per)


def episode_hits(path: Path, suite: str, panet: Optional[Path] = None, checkpoints: Optional[Path] = None) -> list[tuple[int, int]]:
    """:func:`online_accuracy` per episode of the file, in its order."""
    return [(int(np.sum(e.pred == e.oracle)), len(e.oracle)) for e in episode_predictions(path, suite, panet, checkpoints)]


class ScoredEpisode(NamedTuple):
    """One recorded episode's steps: the oracle's class, PANet's (predicted at the chunk's
    first step, as the run predicts it) and whether the step starts a chunk."""

    oracle: np.ndarray
    pred: np.ndarray
    chunk_start: np.ndarray


def episode_predictions(path: Path, suite: str, panet: Optional[Path] = None,
                        checkpoints: Optional[Path] = None) -> list[ScoredEpisode]:
    """PANet's class at every executed step of the file's episodes, in their order."""
    import h5py

    from ..policies.checkpoints import load_panet
    from ..policies.native import NativePredictor, executed_classes

    model = load_panet(panet) if panet else load_panet(suite, "full", root=checkpoints)
    if model.taxonomy != "full":
        raise ConfigError(f"online accuracy scores full-taxonomy PANets against the oracle's classes, not {model.taxonomy}")
    predictor = NativePredictor(model)
    out = []
    try:
        f = h5py.File(path, "r")
    except OSError as e:  # missing, not HDF5, or still open for writing by panet-dagger
        raise ConfigError(f"cannot read the panet-dagger file {path}: {e}") from e
    with f:
        data = f.get("data")
        if data is None or data.attrs.get("source") != "panet_dagger":
            raise ConfigError(f"{path} was not written by panet-dagger (its steps carry no oracle look-ahead)")
        for name in sorted(data, key=lambda k: int(k.split("_")[1])):
            g = data[name]
            obs = {k: np.asarray(v) for k, v in g["obs"].items()}
            at = lambda t: {k: v[t] for k, v in obs.items()}  # noqa: E731
            oracle, starts = np.asarray(g["oracle_labels"]), np.asarray(g["chunk_start"])
            predictor.reset(at(0))
            pred = np.full(len(oracle), -1)
            for a, b in chunk_spans(starts):  # one prediction per chunk, at its first step
                pred[a:b] = executed_classes(predictor.predict(at(a), str(g.attrs["instruction"])), b - a)
                for t in range(a + 1, min(b + 1, len(oracle))):
                    predictor.observe(at(t))
            out.append(ScoredEpisode(oracle, pred, starts))
    return out


def held_ceiling(episodes: Sequence[ScoredEpisode]) -> tuple[int, int]:
    """(hits, steps) of the best a single class held per chunk can score: each chunk's
    most frequent oracle class (the paper's one prediction per chunk, H = 1)."""
    hits = steps = 0
    for e in episodes:
        hits += sum(int(np.bincount(e.oracle[a:b]).max()) for a, b in chunk_spans(e.chunk_start))
        steps += len(e.oracle)
    return hits, steps


def build_files(suite: str, checkpoints: Path, work: Path, episodes: int, seed: int, tasks: Sequence[str], jobs: int = 2) -> list[Path]:
    """``build-reference``'s PANet DAgger: each installed policy's oracle-arm episodes
    (``episodes`` per task of ``tasks``, the tasks the demos hold; this command's training
    states) in ``work``, one process per policy (``jobs`` at once); a work file of another
    policy (the one before a rebuild) starts afresh, and a rerun after a kill appends only
    what is missing."""
    from ..envs.spec import load_suite
    from ..policies.checkpoints import checkpoint_path
    from ..run.worker import spawned_pool
    from .demos import drop_if_other_policy

    outs = {p: work / f"panet_dagger_{p}.hdf5" for p in POLICIES}
    for p, out in outs.items():
        drop_if_other_policy(out, checkpoint_path(suite, p, root=checkpoints))
    work.mkdir(parents=True, exist_ok=True)
    # The tasks in the suite's order, as panet-dagger runs them by default: a build of some
    # tasks and one of all record the same episodes in the same order.
    order = [t.name for t in load_suite(suite).tasks if t.name in set(tasks)]
    runs = [["--suite", suite, "--policies", p, "--checkpoints", str(checkpoints), "--episodes", str(episodes), "--seed", str(seed),
             "--tasks", *order, "--out", str(out), "--no-progress"] for p, out in outs.items()]
    with spawned_pool(min(jobs, len(runs))) as pool:
        list(pool.map(main, runs))
    return list(outs.values())


def parse_args(argv: Optional[Sequence[str]]):
    ap = command_parser("panet-dagger", __doc__)
    ap.add_argument("--suite", required=True, choices=LIBERO.suites)
    ap.add_argument("--policies", nargs="+", default=list(POLICIES), choices=POLICIES, help="the guided policies whose states are recorded")
    ap.add_argument("--checkpoints", type=Path, default=None, help="checkpoint root (default: the shipped ones)")
    ap.add_argument("--episodes", type=int, required=True, help="episodes per task and policy")
    ap.add_argument("--tasks", nargs="*", default=None, help="task names or indices (default: all)")
    ap.add_argument("--first-init-state", type=int, default=PANET_DAGGER_START,
                    help="the episodes' first init state (a calibration state, 50, records a file to measure on, not to learn)")
    ap.add_argument("--target", choices=PANET_DAGGER_TARGETS, default=PANET_DAGGER_TARGETS[0],
                    help="each step's intended action: the look-ahead action of its chunk's most frequent oracle class, "
                         "or the look-ahead's own at the step's position")
    ap.add_argument("--step-budget", type=int, default=None, help="override the suite's step budget")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True, help="HDF5 file the episodes are appended to (one policy: one file; more: <stem>_<policy>.hdf5)")
    ap.add_argument("--no-progress", action="store_true")
    return ap.parse_args(argv)


def main(argv: Optional[Sequence[str]] = None) -> int:
    import dataclasses

    import h5py
    from tqdm import tqdm

    from ..envs.spec import load_suite
    from ..policies.checkpoints import checkpoint_path
    from ..run.config import RunConfig
    from ..run.episodes import EpisodeKey
    from ..run.worker import Worker, one_thread_per_worker

    a = parse_args(argv)
    if a.episodes < 1:
        raise ConfigError(f"--episodes must be >= 1, got {a.episodes}")
    one_thread_per_worker()  # the run's workers' networks: single-threaded, the same numbers
    spec = load_suite(a.suite)
    roles = {spec.role_of(spec.check_init_state(i)) for i in (a.first_init_state, a.first_init_state + a.episodes - 1)}
    if "evaluation" in roles or len(roles) > 1:
        raise ConfigError(f"--first-init-state {a.first_init_state} and --episodes {a.episodes} must stay within the training "
                          f"(from {TRAINING_INIT_START}) or the calibration states ({spec.num_init_states}-{spec.total_init_states - 1}); "
                          "evaluation states are never recorded")
    tasks = [spec.task(int(k) if str(k).isdigit() else k) for k in (a.tasks or range(len(spec.tasks)))]
    cfg = dataclasses.replace(RunConfig(), suites=(a.suite,), policies=tuple(a.policies), arms=("oracle",), step_budget=a.step_budget)
    worker = Worker(cfg, str(a.checkpoints) if a.checkpoints else None)
    thr = DEFAULT_THRESHOLDS._asdict()
    bar = tqdm(total=len(tasks) * a.episodes * len(a.policies), desc=f"panet-dagger {a.suite}", disable=a.no_progress, file=sys.stderr)
    differ = total = 0
    try:
        for policy in a.policies:
            out = a.out if len(a.policies) == 1 else a.out.with_name(f"{a.out.stem}_{policy}{a.out.suffix}")
            out.parent.mkdir(parents=True, exist_ok=True)
            with h5py.File(out, "a") as f:
                data = f.require_group("data")
                dagger_header(data, a.suite, thr, checkpoint_path(a.suite, policy, root=a.checkpoints))
                if any(k.startswith("demo_") for k in data) and data.attrs.get("target") != a.target:
                    raise ConfigError(f"{out} holds episodes of --target {data.attrs.get('target')}, not {a.target}; "
                                      "delete it or write another file")
                data.attrs.update(source="panet_dagger", target=a.target)
                done = {(str(g.attrs["task"]), int(g.attrs["init_state"])) for g in data.values()}
                for task in tasks:
                    for k in range(a.episodes):
                        init = a.first_init_state + k
                        if (task.name, init) in done:  # a rerun after a kill appends only what is missing
                            bar.update(1)
                            continue
                        key = EpisodeKey(a.suite, task.index, init, a.seed, policy, "oracle", "full")
                        ep, rec = record_episode(worker, key)
                        look = label_actions(ep["lookahead_actions"].astype(np.float64), **thr)
                        differ += int(np.sum(look != ep["oracle_labels"]))
                        total += len(look)
                        labels = look  # --target position: the intended actions are the look-ahead's
                        if a.target == "chunk":
                            ep["intended_actions"] = chunk_target(ep["lookahead_actions"], ep["oracle_labels"], ep["chunk_start"])
                            labels = label_actions(ep["intended_actions"].astype(np.float64), **thr)
                        append_demo(f, ep, labels, {"task": task.name, "task_index": task.index, "instruction": task.instruction,
                                                    "init_state": init, "role": spec.role_of(init), "success": bool(rec.get("success")),
                                                    "noise": 0.0, "seed": key.env_seed, "policy": policy})
                        bar.update(1)
                write_total(data)
            print(f"wrote {out}", file=sys.stderr)
    finally:
        bar.close()
        worker.close()
    if total:
        print(f"{differ} of {total} steps ({100 * differ / total:.1f}%) labelled otherwise as one trajectory than by the oracle "
              "(a look-ahead's first action labelled by its own width)", file=sys.stderr)
    return 0
