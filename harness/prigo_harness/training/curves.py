"""``learning-curves``: unguided success of policy checkpoints on calibration init states,
against training steps, and the checkpoint each run would select.

A training run with ``train-policy --snapshot-every N`` leaves its EMA weights every N
steps in ``<out>.snapshots/step_<k>``; this command rolls out every snapshot and the final
checkpoint, unguided (the harness's wrapper, sampled as a run samples it: DP DDPM-10, FP
Euler-10), on a suite's calibration init states (50-59: never a state a table reports,
never a training state),
and appends one row per (run, step) to ``<out>/curves.csv``: success, its 95% Wilson
interval, and what the run learned from (demos per task, the action source, its data
hash). Rows already in the CSV are kept, so a killed evaluation resumes. ``curves.png``
plots them and ``selection.json`` names each run's best step (ties: the earlier one), as
Diffusion Policy reports its best checkpoint, but selected on states the tables never use.

The chains are selected on whole chains (five per calibration state, from the block
``vocabulary.SELECTION_CHAINS`` that neither evaluation nor the demos use), scored as
Table 3 scores them: a subtask counts only after the ones before it. Rolled out alone from
the initial scene, six of the 24 subtasks could never succeed (their preconditions, e.g. an
open drawer, do not hold there), which is what the first chains build selected on.

Example (a two-step policy, one task, one calibration state):
    >>> import tempfile
    >>> from pathlib import Path
    >>> from prigo_harness.training import demos, train
    >>> d = Path(tempfile.mkdtemp())
    >>> demos.main(["--suite", "libero_goal", "--tasks", "press_the_button", "--episodes", "1",
    ...             "--out", str(d), "--no-progress"])
    0
    >>> train.main_policy(["--suite", "libero_goal", "--kind", "flow", "--demos", str(d), "--out", str(d / "fp"),
    ...                    "--steps", "2", "--snapshot-every", "1", "--no-progress"])
    0
    >>> main(["--suite", "libero_goal", "--run", f"fp={d / 'fp'}", "--tasks", "press_the_button",
    ...       "--init-states", "1", "--out", str(d / "curves"), "--no-plot"])
    0
    >>> import csv
    >>> [(r["run"], r["step"], r["n"]) for r in csv.DictReader(open(d / "curves" / "curves.csv"))]
    [('fp', '1', '1'), ('fp', '2', '1')]
"""

from __future__ import annotations

import csv
import json
import sys
import time
from pathlib import Path
from typing import Any, Optional, Sequence

from ..cli import command_parser
from ..envs.spec import TRAINING_INIT_START
from ..errors import ConfigError
from ..suite_kinds import kind_of
from ..vocabulary import CHAIN_LENGTH, CHAIN_SUITE, SELECTION_CHAINS
from .train import snapshot_dir

#: Selection chains per selection init state (10 states: the 50 ``SELECTION_CHAINS``).
CHAINS_PER_STATE = 5

#: First of the held-out training states that select checkpoints where a suite has no
#: calibration states (far above any demo's or DAgger round's: training/dagger.py).
HELD_OUT_TRAINING = TRAINING_INIT_START + 90_000

COLUMNS = ("run", "kind", "step", "steps_total", "demos_per_task", "actions_from", "success", "wins", "n", "lo", "hi",
           "inits", "data_hash", "seconds", "sampler", "checkpoint")


def checkpoints_of(final: Path) -> list[tuple[int, Path]]:
    """(step, checkpoint) of a run: its snapshots, then the final checkpoint (a run still
    training has only its snapshots so far: the curve grows as it goes on)."""
    from ..policies.checkpoints import load_policy, meta

    final = Path(final).with_suffix(".json")
    out = [(int(p.stem.split("_")[1]), p) for p in sorted(snapshot_dir(final).glob("step_*.json"))]
    if not final.is_file():
        if not out:
            raise ConfigError(f"no checkpoint at {final} and no snapshots in {snapshot_dir(final)}")
        return out
    return out + [(int(meta(load_policy(final))["training"]["steps"]), final)]


def task_env(suite: str, task: int) -> Any:
    """The env of one task; for the chains suite, one subtask alone on the chain scene
    (:func:`prigo_harness.envs.make` builds whole chains only)."""
    from .. import envs

    if kind_of(suite).chained:
        from ..envs.gym_env import SuiteEnv

        return SuiteEnv(suite, task)
    return envs.make(suite, task)


def selection_states(suite: str, n: Optional[int] = None) -> list[int]:
    """The init states checkpoints are selected on: the suite's calibration states (50-59),
    or, for a suite without them (Meta-World: its 50 variations are all evaluation), ten
    training states that no demo or DAgger round uses (:data:`HELD_OUT_TRAINING`)."""
    from ..envs.spec import load_suite

    spec = load_suite(suite)
    have = spec.calibration_init_states or 10
    n = have if n is None else n
    if not 1 <= n <= have:
        raise ConfigError(f"{suite} has {have} selection init states, asked for {n}")
    first = spec.num_init_states if spec.calibration_init_states else HELD_OUT_TRAINING
    return list(range(first, first + n))


def selection_chains(states: int) -> list[int]:
    """The chains that select the chains' checkpoints for ``states`` selection init states:
    the first :data:`CHAINS_PER_STATE` per state of ``vocabulary.SELECTION_CHAINS``."""
    return list(SELECTION_CHAINS)[:CHAINS_PER_STATE * states]


def task_successes(path: str, suite: str, task: str, inits: list[int], seed: int, sampler: tuple = (None, None)) -> int:
    """Unguided successes of one policy checkpoint on one task (the harness's wrapper with
    ``sampler``, (name, steps), or (None, None) as a run samples it), episode i
    seeded ``seed + i``."""
    from ..envs.spec import load_suite
    from ..policies.factory import policy_from_checkpoint
    from ..policies.wrapper import PrimitiveGuidanceWrapper
    from ..rollout import rollout

    p = policy_from_checkpoint(path, *sampler)
    w = PrimitiveGuidanceWrapper(task_env(suite, load_suite(suite).task(task).index), p, n_action_steps=p.n_action_steps)
    try:
        return sum(rollout(w, seed=seed + i, init_state=i).success for i in inits)
    finally:
        w.close()


def chain_completions(path: str, chains: list[int], inits: list[int], seed: int, sampler: tuple = (None, None)) -> int:
    """Subtasks one policy checkpoint completes in a row, summed over whole chains (the
    harness's wrapper, unguided), chain ``c`` from init state ``inits[j]`` seeded ``seed + c``."""
    from .. import envs
    from ..policies.factory import policy_from_checkpoint
    from ..policies.wrapper import PrimitiveGuidanceWrapper
    from ..rollout import rollout

    p = policy_from_checkpoint(path, *sampler)
    w = PrimitiveGuidanceWrapper(envs.make(CHAIN_SUITE, chain=chains[0]), p, n_action_steps=p.n_action_steps)
    try:
        return sum(int(rollout(w, seed=seed + c, init_state=i, chain=c).info["subtasks_done"]) for c, i in zip(chains, inits))
    finally:
        w.close()


def sampler_name(sampler: tuple) -> str:
    """A curve row's ``sampler``: ``NAME`` or ``NAME-STEPS``; empty for the core's default
    (DDIM-10 / Euler-10), which is what every row made before this column meant."""
    name, steps = sampler
    return "" if name is None and steps is None else f"{name or 'default'}{'' if steps is None else f'-{steps}'}"


def rolled_out_on(suite: str, inits: list[int]) -> str:
    """What a selection rollout covers, as its rows name it (``inits``; the chains: which
    selection chains from which states).

    >>> rolled_out_on("libero_goal", [50, 51]), rolled_out_on("chains", list(range(50, 60)))
    ('50-51', 'chains 1000-1049 from 50-59')
    """
    where = f"{inits[0]}-{inits[-1]}"
    if kind_of(suite).chained:
        chains = selection_chains(len(inits))
        where = f"chains {chains[0]}-{chains[-1]} from {where}"
    return where


def _header(path: Path) -> tuple:
    with open(path, newline="") as f:
        return tuple(next(csv.reader(f), ()))


def _identity(row: dict[str, str]) -> tuple:
    """What a curve row measured: its data, states, sampler and the checkpoint's digest. The
    digest, because a run trained again on the same data for another schedule (``--dp-steps``,
    ``--policy-steps``) writes other weights under the same run name and step; a row of an
    older file has none, so it is rolled out again."""
    return row["data_hash"], row["inits"], row.get("sampler") or "", row.get("checkpoint") or ""


def write_rows(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    """``rows`` as a curves CSV of :data:`COLUMNS` (a column a row lacks is left empty)."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, COLUMNS)
        w.writeheader()
        w.writerows({k: r.get(k, "") for k in COLUMNS} for r in rows)


def read_rows(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def rollout_wins(pool: Any, ck: str, suite: str, tasks: Sequence[str], inits: list[int], seed: int, sampler: tuple,
                 jobs: int) -> tuple[int, int]:
    """(wins, n) of one checkpoint on the selection states at ``seed``, rolled out in
    ``pool``: a task suite every task from each of ``inits``, the chains their selection
    chains (:func:`selection_chains`, chain j from ``inits[j % len(inits)]``)."""
    if kind_of(suite).chained:
        chains = selection_chains(len(inits))
        starts = [inits[j % len(inits)] for j in range(len(chains))]
        parts = [(chains[k::jobs], starts[k::jobs]) for k in range(min(jobs, len(chains)))]
        wins = sum(pool.map(chain_completions, [ck] * len(parts), [c for c, _ in parts], [i for _, i in parts],
                            [seed] * len(parts), [sampler] * len(parts)))
        return wins, CHAIN_LENGTH * len(chains)
    wins = sum(pool.map(task_successes, [ck] * len(tasks), [suite] * len(tasks), tasks, [inits] * len(tasks),
                        [seed] * len(tasks), [sampler] * len(tasks)))
    return wins, len(tasks) * len(inits)


def late_steps(steps: Sequence[int], select_from: float) -> list[int]:
    """The steps of one run's checkpoints at ``select_from`` of its last step or later.

    >>> late_steps([3000, 6000, 9000, 12000, 15000, 18000, 21000, 24000], 0.5)
    [12000, 15000, 18000, 21000, 24000]
    >>> late_steps([1, 2], 0.0), late_steps([1, 2], 0.99)
    ([1, 2], [2])
    """
    last = max(steps, default=0)
    return [s for s in steps if s >= select_from * last]


def late_rows(rows: Sequence[dict[str, str]], select_from: float) -> list[dict[str, str]]:
    """The curve rows of each run at ``select_from`` of its last step or later."""
    steps: dict[str, list[int]] = {}
    for r in rows:
        steps.setdefault(r["run"], []).append(int(r["step"]))
    late = {run: set(late_steps(s, select_from)) for run, s in steps.items()}
    return [r for r in rows if int(r["step"]) in late[r["run"]]]


def evaluate(runs: dict[str, Path], suite: str, tasks: Sequence[str], inits: list[int], out: Path, seed: int, jobs: int,
             sampler: tuple = (None, None), select_from: float = 0.0) -> list[dict[str, str]]:
    """Evaluates every checkpoint of every run not yet in ``out/curves.csv`` with its data
    (a row of a checkpoint since retrained, on other data or for another schedule, is
    dropped); returns all rows. ``select_from`` > 0 leaves out each run's checkpoints
    before that fraction of its steps (:func:`late_steps`).

    A task suite rolls out every task from each of ``inits``; the chains roll out whole
    chains, :data:`CHAINS_PER_STATE` per init state (the first of
    ``vocabulary.SELECTION_CHAINS``, chain j from ``inits[j % len(inits)]``), what their
    table scores: a row's ``wins`` are the subtasks completed in a row, ``n`` five per
    chain, so ``5 * success`` is the average length."""
    from .. import _core
    from ..policies.checkpoints import digest, load_policy, meta
    from ..policies.factory import sampler_for
    from ..run.worker import spawned_pool

    path = out / "curves.csv"
    out.mkdir(parents=True, exist_ok=True)
    cks = {name: dict(checkpoints_of(final)) for name, final in runs.items()}
    metas = {(name, step): (ck, meta(load_policy(ck))) for name, by_step in cks.items() for step, ck in by_step.items()}
    # every checkpoint's identity drops the stale rows below; only the late ones are rolled out
    rolled = {(name, step) for name, by_step in cks.items() for step in late_steps(list(by_step), select_from)}
    chained = kind_of(suite).chained
    where = rolled_out_on(suite, inits)  # a row of other states is not reused
    rows = read_rows(path)
    # Each checkpoint's sampler, named in its rows, so that rows of an older default are not reused.
    used = {key: sampler_for(m["config"]["kind"], *sampler) for key, (_, m) in metas.items()}
    current = {key: (m["data_hash"], where, sampler_name(used[key]), digest(ck)) for key, (ck, m) in metas.items()}
    kept = [r for r in rows if current.get((r["run"], int(r["step"])), _identity(r)) == _identity(r)]
    stale_header = path.is_file() and _header(path) != COLUMNS
    # Rows of a checkpoint since trained on other data, or of other states or sampler, go; an
    # older file's header gains the newer columns.
    if len(kept) < len(rows) or not path.is_file() or stale_header:
        write_rows(path, kept)
    rows = kept
    done = {(r["run"], int(r["step"])) for r in rows}
    with open(path, "a", newline="") as f, spawned_pool(jobs) as pool:
        w = csv.DictWriter(f, COLUMNS)
        for (name, step), (ck, m) in metas.items():
            if (name, step) in done or (name, step) not in rolled:
                continue
            final = runs[name]
            t0 = time.perf_counter()
            wins, n = rollout_wins(pool, str(ck), suite, tasks, inits, seed, used[name, step], jobs)
            lo, hi = _core.wilson_interval(wins, n)
            info = m.get("info") or {}
            learned = info.get("training_states", {})
            per_task = learned.get("init_states", {})
            row = {"run": name, "kind": m["config"]["kind"], "step": step,
                   "steps_total": m["training"]["steps"] if ck == Path(final).with_suffix(".json") else "",
                   "demos_per_task": len(learned.get("chains", [])) if chained else min((len(v) for v in per_task.values()), default=""),
                   "actions_from": info.get("actions_from", "executed"), "success": f"{wins / n:.4f}", "wins": wins, "n": n,
                   "lo": f"{lo:.4f}", "hi": f"{hi:.4f}", "inits": where, "data_hash": m["data_hash"],
                   "seconds": f"{time.perf_counter() - t0:.1f}", "sampler": sampler_name(used[name, step]),
                   "checkpoint": current[name, step][3]}
            w.writerow(row)
            f.flush()
            rows.append({k: str(v) for k, v in row.items()})
            print(f"{name} step {step}: {wins}/{n}", file=sys.stderr)
    return rows


def selection(rows: list[dict[str, str]]) -> dict[str, Any]:
    """Each run's best step by calibration success (ties: the earlier step)."""
    best: dict[str, dict[str, str]] = {}
    for r in sorted(rows, key=lambda r: (r["run"], int(r["step"]))):
        if r["run"] not in best or float(r["success"]) > float(best[r["run"]]["success"]):
            best[r["run"]] = r
    return {k: {"step": int(v["step"]), "success": float(v["success"]), "n": int(v["n"]), "inits": v.get("inits", "")}
            for k, v in best.items()}


def plot(rows: list[dict[str, str]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for name in dict.fromkeys(r["run"] for r in rows):
        rs = sorted((r for r in rows if r["run"] == name), key=lambda r: int(r["step"]))
        x = [int(r["step"]) for r in rs]
        y = [100 * float(r["success"]) for r in rs]
        lo = [100 * float(r["lo"]) for r in rs]
        hi = [100 * float(r["hi"]) for r in rs]
        ax.plot(x, y, marker="o", label=name)
        ax.fill_between(x, lo, hi, alpha=0.15)
    ax.set_xlabel("training steps")
    ax.set_ylabel("unguided success on calibration states (%)")
    ax.set_ylim(0, 100)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def summarize(rows: list[dict[str, str]], out: Path, suite: str, with_plot: bool = True) -> None:
    """``out/selection.json`` (each run's best step) and ``out/curves.png`` of ``rows``."""
    (out / "selection.json").write_text(json.dumps(selection(rows), indent=1) + "\n")
    if with_plot:
        inits = sorted({r["inits"] for r in rows})
        plot(rows, out / "curves.png", f"{suite}: unguided success on selection init states {', '.join(inits)}")


def publish(rows: list[dict[str, str]], out: Path, suite: str) -> None:
    """``rows`` as committed beside the results: ``out/curves.csv`` (the rows as they are)
    and their :func:`summarize`."""
    out.mkdir(parents=True, exist_ok=True)
    write_rows(out / "curves.csv", rows)
    summarize(rows, out, suite)


def parse_run(text: str) -> tuple[str, Path]:
    name, sep, path = text.partition("=")
    if not sep or not name or not path:
        raise ConfigError(f"--run takes NAME=CHECKPOINT, got {text!r}")
    return name, Path(path)


def main(argv: Optional[Sequence[str]] = None) -> int:
    from ..envs.spec import load_suite

    ap = command_parser("learning-curves", __doc__.split("\n\n")[0])
    ap.add_argument("--suite", required=True)
    ap.add_argument("--run", action="append", required=True, metavar="NAME=CHECKPOINT",
                    help="a training run by its final checkpoint (its snapshots are found beside it); repeatable")
    ap.add_argument("--tasks", nargs="*", default=None, help="task names (default: all)")
    ap.add_argument("--init-states", type=int, default=None, help="selection (calibration) init states per task (default: all 10)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2, help="worker processes")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--sampler", choices=("ddim", "ddpm", "euler"), default=None,
                    help="sample every checkpoint with this sampler (default: as a run samples it: DP DDPM-10, FP Euler-10)")
    ap.add_argument("--steps", type=int, default=None, help="its denoising steps (default: the sampler's)")
    ap.add_argument("--no-plot", action="store_true")
    a = ap.parse_args(argv)
    spec = load_suite(a.suite)
    runs = dict(parse_run(r) for r in a.run)
    tasks = [spec.task(t).name for t in a.tasks] if a.tasks else [t.name for t in spec.tasks]
    if a.jobs < 1:
        raise ConfigError(f"--jobs must be >= 1, got {a.jobs}")
    inits = selection_states(a.suite, a.init_states)
    rows = evaluate(runs, a.suite, tasks, inits, a.out, a.seed, a.jobs, (a.sampler, a.steps))
    summarize(rows, a.out, a.suite, with_plot=not a.no_plot)
    return 0
