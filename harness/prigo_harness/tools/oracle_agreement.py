"""How far apart the three primitive sources are on the expert's own episodes.

PANet's *online accuracy* (issue 24's goal: 70%) scores PANet's argmax against the oracle's
target on the states a guided policy visits. Two things separate that from PANet's held-out
accuracy on expert episodes (76-84%): the states (the policy's, not the expert's) and the
target (the oracle's look-ahead, a *fresh* expert started at each chunk, not the labels of the
running expert that the PANets learn, Eq. 2 of its intended actions). This tool measures the
second alone: it runs the scripted expert as the demos do (exploration noise 0.05, intended
actions recorded) and at every chunk boundary asks both the oracle (a fresh expert's
look-ahead in a scratch env, :class:`~prigo_harness.policies.oracle.OraclePredictor`) and the
PANet, then scores each executed step, as ``run`` scores the oracle arm's steps:

- ``oracle = running``: the oracle's class against the running expert's label (Eq. 2 of its
  intended actions; no event window): the ceiling of a PANet that learned the running
  labels perfectly, scored against the oracle, on the expert's own states;
- ``PANet = running``: what PANet learned, on these (unseen) episodes;
- ``PANet = oracle``: online accuracy's definition, on the expert's states instead of a policy's.

``python -m prigo_harness oracle-agreement --suite libero_object`` runs the ten calibration
states (50-59) of every task; nothing is tuned on them.

Example (one short episode; the three rates are shares of its executed steps):
    >>> from prigo_harness.tools.oracle_agreement import agreement
    >>> a = agreement("libero_goal", ["press_the_button"], [50])
    >>> a.steps > 0, 0.0 <= a.rate("oracle", "running") <= 1.0
    (True, True)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from ..cli import command_parser
from ..errors import ConfigError
from ..suite_kinds import kind_of
from ..vocabulary import SUITES, TAXONOMIES

#: The pairs of sources (the oracle, the running expert's labels, PANet), in report order.
PAIRS = (("oracle", "running"), ("panet", "running"), ("panet", "oracle"))


@dataclass
class Agreement:
    """Executed steps and, per pair of sources, how many agree and how many of the
    disagreements swap push and pull (or push+rotation and pull+rotation)."""

    class_names: Sequence[str]
    steps: int = 0
    #: Executed steps whose oracle class is its chunk's most frequent one: the most that one
    #: class per chunk (a PANet of the paper's single prediction) can score against the oracle.
    chunk_mode: int = 0
    #: Chunks, and those whose first step's oracle class is PANet's: the primitive of the
    #: next action, which is what PANet learns to predict (the paper's supplement).
    chunks: int = 0
    first_agree: int = 0
    #: Chunks whose first step's oracle class is the running expert's label: the fresh
    #: expert's first action is where it differs most (it may first rise clear, turn the
    #: wrist upright or wait for the fingers, :class:`~prigo_harness.envs.experts.Expert`).
    first_oracle_running: int = 0
    agree: dict = field(default_factory=lambda: {p: 0 for p in PAIRS})
    swaps: dict = field(default_factory=lambda: {p: 0 for p in PAIRS})

    def add(self, labels: dict[str, np.ndarray]) -> None:
        n = len(labels["running"])
        self.steps += n
        for a, b in PAIRS:
            x, y = labels[a][:n], labels[b][:n]
            self.agree[(a, b)] += int(np.sum(x == y))
            self.swaps[(a, b)] += int(sum(self._swap(i, j) for i, j in zip(x, y) if i != j))
        chunk = labels["chunk"][:n]
        for c in np.unique(chunk):
            self.chunk_mode += int(np.bincount(labels["oracle"][:n][chunk == c]).max())
        first = np.flatnonzero(np.r_[True, chunk[1:] != chunk[:-1]])
        self.chunks += len(first)
        self.first_agree += int(np.sum(labels["panet"][first] == labels["oracle"][first]))
        self.first_oracle_running += int(np.sum(labels["running"][first] == labels["oracle"][first]))

    def _swap(self, i: int, j: int) -> bool:
        pair = {self.class_names[i], self.class_names[j]}
        return pair in ({"push", "pull"}, {"push+rotation", "pull+rotation"})

    def rate(self, a: str, b: str) -> float:
        return self.agree[(a, b)] / self.steps if self.steps else float("nan")

    def swap_share(self, a: str, b: str) -> float:
        miss = self.steps - self.agree[(a, b)]
        return self.swaps[(a, b)] / miss if miss else float("nan")

    def merge(self, other: "Agreement") -> None:
        self.steps += other.steps
        self.chunk_mode += other.chunk_mode
        self.chunks += other.chunks
        self.first_agree += other.first_agree
        self.first_oracle_running += other.first_oracle_running
        for p in PAIRS:
            self.agree[p] += other.agree[p]
            self.swaps[p] += other.swaps[p]


def episode_labels(env, scratch, model, horizon: int, taxonomy: str, init_state: int, seed: int, noise: float,
                   n_action_steps: int) -> dict[str, np.ndarray]:
    """One noisy expert episode from ``init_state``: per executed step, the oracle's class
    (a look-ahead of the policy's ``horizon``), the running expert's label, PANet's argmax
    (a PANet of one prediction per chunk, the paper's, holds it for the chunk, as ``run``
    scores it) and the chunk's index (chunk boundaries every ``n_action_steps``)."""
    from .. import method
    from ..envs.experts import Expert
    from ..policies.native import NativePredictor
    from ..policies.oracle import OraclePredictor
    from ..vocabulary import Thresholds

    panet = NativePredictor(model)
    thr = Thresholds(*model.thresholds)
    if not 1 <= n_action_steps <= horizon:
        raise ConfigError(f"--n-action-steps must be in 1..{horizon} (the policy's horizon), got {n_action_steps}")
    oracle = OraclePredictor(env, scratch, horizon, taxonomy, thr, smoothing=0.0)
    expert = Expert(env.unwrapped, noise=noise, seed=seed)
    obs, info = env.reset(seed=seed, options={"init_state": init_state})
    oracle.reset(obs)
    panet.reset(obs)
    instruction = info.get("instruction", "")
    intended, ora, pan, chunk = [], [], [], []
    t, done = 0, False
    while not done:
        if t % n_action_steps == 0:
            ora.extend(np.argmax(oracle.predict(obs, instruction), axis=-1)[:n_action_steps].tolist())
            p = panet.predict(obs, instruction)
            pan.extend(np.argmax(p, axis=-1)[:n_action_steps].tolist() if p.ndim == 2 else [int(np.argmax(p))] * n_action_steps)
            chunk.extend([t // n_action_steps] * n_action_steps)
        action = expert.act(obs)
        intended.append(np.asarray(expert.intended, dtype=np.float64))
        obs, _, terminated, truncated, _ = env.step(action)
        panet.observe(obs)
        done = terminated or truncated
        t += 1
    running = method.hard_labels(np.stack(intended), trans=thr.trans, rot=thr.rot, grip=thr.grip, taxonomy=taxonomy,
                                 layout=method.ActionLayout.preset("libero"))
    return {"running": np.asarray(running, dtype=np.int64), "oracle": np.asarray(ora[:t], dtype=np.int64),
            "panet": np.asarray(pan[:t], dtype=np.int64), "chunk": np.asarray(chunk[:t], dtype=np.int64)}


def agreement(suite: str, tasks: Optional[Sequence[str]], init_states: Sequence[int], taxonomy: str = "full",
              checkpoints: Optional[Path] = None, noise: float = 0.05, seed: int = 0, n_action_steps: int = 8,
              per_task: Optional[dict] = None) -> Agreement:
    """The three sources' agreement over ``tasks`` (default: all) x ``init_states``;
    ``per_task`` (a dict) also receives each task's own :class:`Agreement`."""
    from .. import envs, method
    from ..envs.spec import load_suite
    from ..policies.checkpoints import load_panet, load_policy

    if suite not in SUITES or kind_of(suite).chained:
        raise ConfigError(f"oracle-agreement runs the LIBERO-style suites, not {suite}")
    spec = load_suite(suite)
    names = [t.name for t in spec.tasks]
    chosen = names if not tasks else list(tasks)
    unknown = [t for t in chosen if t not in names]
    if unknown:
        raise ConfigError(f"unknown tasks of {suite}: {', '.join(unknown)}")
    model = load_panet(suite, taxonomy, root=checkpoints)
    horizon = load_policy(suite, "fp", root=checkpoints).horizon  # the oracle looks ahead one policy chunk
    total = Agreement(method.class_names(taxonomy))
    for name in chosen:
        env, scratch = envs.make(suite, task=name), envs.make(suite, task=name)
        mine = Agreement(total.class_names)
        try:
            for s in init_states:
                mine.add(episode_labels(env, scratch, model, horizon, taxonomy, s, seed * 100_003 + s, noise, n_action_steps))
        finally:
            env.close()
            scratch.close()
        total.merge(mine)
        if per_task is not None:
            per_task[name] = mine
    return total


@dataclass
class OnlineSplit:
    """PANet against the oracle on a run's oracle-arm steps (the states a guided policy
    visited): online accuracy over every executed step, at each chunk's first step, and
    the most one class per chunk could score there (chunks every ``n_action_steps``)."""

    steps: int = 0
    hits: int = 0
    chunks: int = 0
    first_hits: int = 0
    chunk_mode: int = 0


def online_split(records: Sequence[dict], suite: str, policy: str, n_action_steps: int = 8) -> OnlineSplit:
    """:class:`OnlineSplit` of one suite and policy's oracle arm (full taxonomy, unflipped)."""
    from ..report.flip_curve import online_accuracy

    mine = [r for r in records if (r.get("suite"), r.get("policy"), r.get("taxonomy")) == (suite, policy, "full")]
    out = OnlineSplit()
    out.hits, out.steps = online_accuracy(mine)  # the oracle arm's steps, as the flip curve scores them
    for r in mine:
        t = r.get("timeline") or {}
        if r.get("arm") != "oracle" or not t.get("oracle"):
            continue
        o, p = np.asarray(t["oracle"]), np.asarray(t["panet"])
        for i in range(0, len(o), n_action_steps):
            out.chunks += 1
            out.first_hits += int(o[i] == p[i])
            out.chunk_mode += int(np.bincount(o[i:i + n_action_steps]).max())
    return out


def _pct(k: int, n: int) -> str:
    """k of n in %, with its 95% Wilson interval."""
    from .. import _core

    lo, hi = _core.wilson_interval(k, n)
    return f"{100 * k / max(n, 1):.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"


def table(suite: str, total: Agreement, per_task: dict, inits: Sequence[int]) -> str:
    def cell(a: Agreement, x: str, y: str) -> str:
        return _pct(a.agree[(x, y)], a.steps)

    def row(name: str, a: Agreement) -> str:
        return (f"| {name} | {a.steps} | {cell(a, 'oracle', 'running')} | {_pct(a.first_oracle_running, a.chunks)} "
                f"| {cell(a, 'panet', 'running')} | {cell(a, 'panet', 'oracle')} "
                f"| {_pct(a.first_agree, a.chunks)} | {100 * a.chunk_mode / max(a.steps, 1):.1f} | {100 * a.swap_share('oracle', 'running'):.1f}% "
                f"| {100 * a.swap_share('panet', 'oracle'):.1f}% |")

    head = ["| task | steps | oracle = running | oracle = running, each chunk's first step | PANet = running | PANet = oracle | PANet = oracle, each chunk's first step | one class per chunk: ceiling against the oracle "
            "| oracle / running misses that swap push and pull | PANet / oracle misses that swap |", "|---|---|---|---|---|---|---|---|---|---|"]
    rows = [row(n, a) for n, a in per_task.items()] + [row("**all**", total)]
    return "\n".join([f"### {suite} (init states {inits[0]}-{inits[-1]}, % of executed steps [95% Wilson])", "", *head, *rows, ""])


def run_table(suite: str, run: Path, n_action_steps: int) -> str:
    """PANet against the oracle on the policies' own states: the oracle arm of ``run``."""
    from ..run.records import read_run_records

    records = read_run_records(run)
    lines = [f"On the policies' own states (the oracle arm of `{run}`):", "",
             "| policy | steps | PANet = oracle | PANet = oracle, each chunk's first step | one class per chunk: ceiling against the oracle |",
             "|---|---|---|---|---|"]
    for policy in sorted({r.get("policy") for r in records if r.get("arm") == "oracle" and r.get("suite") == suite}):
        o = online_split(records, suite, policy, n_action_steps)
        if not o.steps:
            continue
        lines.append(f"| {policy} | {o.steps} | {_pct(o.hits, o.steps)} | {_pct(o.first_hits, o.chunks)} | {100 * o.chunk_mode / o.steps:.1f} |")
    return "\n".join([*lines, ""])


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = command_parser("oracle-agreement", __doc__.split("\n\n")[0])
    ap.add_argument("--suite", required=True, choices=[s for s in SUITES if not kind_of(s).chained])
    ap.add_argument("--tasks", nargs="*", default=None, help="task names (default: all)")
    ap.add_argument("--init-states", type=int, default=10, help="init states per task, from --first-init-state on")
    ap.add_argument("--first-init-state", type=int, default=50, help="the calibration states (never an evaluation state)")
    ap.add_argument("--taxonomy", default="full", choices=TAXONOMIES)
    ap.add_argument("--checkpoints", type=Path, default=None, help="checkpoint root (default: the shipped checkpoints)")
    ap.add_argument("--noise", type=float, default=0.05, help="the expert's exploration noise, as in the demos")
    ap.add_argument("--n-action-steps", type=int, default=8, help="executed steps per chunk, as run's")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--run", type=Path, default=None,
                    help="a run folder with an oracle arm on this suite: PANet against the oracle on its policies' states too")
    ap.add_argument("--out", type=Path, default=None, help="append the table to this Markdown file")
    a = ap.parse_args(argv)
    if a.init_states < 1 or a.first_init_state < 50:
        raise ConfigError("--init-states must be >= 1 and --first-init-state >= 50 (0-49 are evaluation states)")
    inits = list(range(a.first_init_state, a.first_init_state + a.init_states))
    per_task: dict = {}
    total = agreement(a.suite, a.tasks, inits, a.taxonomy, a.checkpoints, a.noise, a.seed, a.n_action_steps, per_task)
    text = table(a.suite, total, per_task, inits)
    if a.run is not None:
        text += "\n" + run_table(a.suite, a.run, a.n_action_steps)
    print(text)
    if a.out is not None:
        with open(a.out, "a") as f:
            f.write(text + "\n")
    return 0
