"""Runs every scripted expert on every init state and writes the table to results/experts.md.

Usage:
    python -m prigo_harness expert-report [--suites S ...] [--states 50] [--workers 2]
        [--chains 100] [--out results/experts.md]
    python -m prigo_harness expert-report --takeover 40,80,120 [--states 5] [--chains 20] ...
    python -m prigo_harness expert-report --histograms DEMO_DIR

Each (suite, task) runs the noise-free expert from all ``--states`` init states within the
suite's step budget; chains run the first ``--chains`` chains of ``suites/chains.json``
with the subtask experts and report CALVIN's success rate for 1..5 completed subtasks.

``--takeover K,...`` measures instead how well a fresh expert takes over from the states a
policy reaches (:mod:`prigo_harness.envs.experts.takeover`): the shipped ``--policy``
(unguided, 8 actions per chunk, reset with the benchmark's episode seed and init state)
runs ``k`` env steps, then the expert goes on in the same env to the end of its budget
(chains: the subtask current at step ``k``). It writes the "Takeover" section of ``--out``
and keeps the rest of the file.

Example (one task's expert on two init states):
    >>> from prigo_harness.tools.expert_report import run_task
    >>> run_task(("libero_goal", 4, 2, "nominal"))
    ('libero_goal', 4, 'press_the_button', 2, 54.0, 300)
"""

from __future__ import annotations

import argparse
import time
from multiprocessing import Pool
from pathlib import Path
from typing import List, Optional

from ..cli import command_parser
from ..suite_kinds import kind_of
from ..vocabulary import CHAIN_LENGTH, CHAIN_SUITE, CLASS_NAMES, LIBERO_SUITES, POLICIES

N_CLASSES = len(CLASS_NAMES)


def run_task(job: tuple[str, int, int, str]) -> tuple[str, int, str, int, float, int]:
    """Runs one task's noise-free expert (its kind's) on ``states`` init states; returns (suite, index, name, successes, mean steps, budget)."""
    suite, task, states, variant = job
    from .. import envs
    from ..rollout import rollout

    kind = kind_of(suite)
    expert = kind.load(kind.expert)
    env = envs.make(suite, task, variant=variant)
    raw = env.unwrapped
    ok, steps = 0, []
    for i in range(states):
        out = rollout(env, expert(raw), seed=None, init_state=i, max_steps=raw.step_budget)
        ok += int(out.success)
        steps.append(out.steps)
    env.close()
    return suite, task, raw.task_spec.name, ok, sum(steps) / len(steps), raw.step_budget


def chain_length(index: int, variant: str = "nominal", init_state: Optional[int] = None) -> int:
    """The subtasks the noise-free subtask experts complete in a row on chain ``index`` from
    ``init_state`` (None: ``index`` modulo the init states, this report's protocol; `run`
    starts every chain from 0, which build-reference's expert row follows)."""
    from .. import envs
    from ..envs.experts import Expert
    from ..rollout import rollout

    env = envs.make(CHAIN_SUITE, chain=index, variant=variant)
    try:
        raw = env.unwrapped
        start = index % raw.suite.num_init_states if init_state is None else init_state
        return int(rollout(env, Expert(raw), seed=None, init_state=start, chain=index).info["subtasks_done"])
    finally:
        env.close()


def run_chain(job: tuple[int, str]) -> tuple[int, int]:
    """Runs chain ``index`` with the subtask experts; returns (index, completed subtasks)."""
    index, variant = job
    return index, chain_length(index, variant)


_POLICIES: dict[str, object] = {}


def _policy(suite: str, name: str) -> object:
    """The shipped policy of a suite, loaded once per worker process."""
    if (suite, name) not in _POLICIES:
        from ..policies.factory import make_policy

        _POLICIES[(suite, name)] = make_policy(suite, name)
    return _POLICIES[(suite, name)]


def _seed(suite: str, task: int, init: int, chain: Optional[int], policy: str) -> int:
    """The benchmark's env seed of the episode (run seed 0, the unguided arm)."""
    from ..run.episodes import EpisodeKey

    return EpisodeKey(suite, task, init, 0, policy, "nopg", "full", chain).env_seed


def run_takeover(job: tuple[str, int, int, tuple[int, ...], str, str]) -> list[tuple]:
    """Takeovers of one task (or, for chains, of chain ``task``) at each k: rows of (suite,
    task name (chains: the subtask taken over), k, init state or chain, outcome, reason,
    subtasks before)."""
    suite, task, states, ks, variant, policy = job
    from .. import envs
    from ..envs.experts.takeover import takeover

    chain = kind_of(suite).chained
    env = envs.make(suite, chain=task, variant=variant) if chain else envs.make(suite, task, variant=variant)
    rows = []
    # The benchmark runs chains from init state 0 (EpisodeKey).
    for init in [0] if chain else range(states):
        for k in ks:
            r = takeover(env, _policy(suite, policy), k, _seed(suite, 0 if chain else task, init, task if chain else None, policy), init)
            rows.append((suite, r.task, k, task if chain else init, r.outcome, r.reason, r.subtasks_before))
    env.close()
    return rows


def takeover_section(rows: list[tuple], args: argparse.Namespace, wall: float) -> list[str]:
    """The Markdown section of the takeover measurement."""
    from collections import Counter

    ks = ",".join(map(str, args.takeover))
    lines = [
        "## Takeover: a fresh expert finishes what a policy began", "",
        f"The shipped `{args.policy}` policy (unguided, 8 actions per chunk, the benchmark's episode seed and init state)",
        "runs k env steps, then a noise-free expert made on the state it reached goes on in the same env until",
        "the step budget (which counts both) runs out; chains: the subtask current at step k, within its budget.",
        "*Done by policy*: the policy had succeeded before k (the env terminates on success; chains: not counted,",
        "the subtask current at k is taken over). *Impossible*: an object the plan moves or places onto or into",
        "is off the table (below the table top or beyond its edges), or a plate, basket or bowl it names is tipped",
        "over (> 45 degrees). Rate = expert successes / taken over (the episodes still possible).",
        f"Generated by `python -m prigo_harness expert-report --takeover {ks} --states {args.states}"
        f" --chains {args.chains} --suites {' '.join(args.suites)} --workers {args.workers}` ({wall:.0f} s).", "",
        "| suite | k | episodes | done by policy | impossible | taken over | expert success | rate |",
        "|---|---|---|---|---|---|---|---|",
    ]
    notes = []
    for suite in dict.fromkeys(r[0] for r in rows):
        for k in args.takeover:
            sel = [r for r in rows if r[0] == suite and r[2] == k]
            c = Counter(r[4] for r in sel)
            over = c["success"] + c["failure"]
            rate = f"{c['success'] / over:.0%}" if over else "-"
            lines.append(f"| {suite} | {k} | {len(sel)} | {c['policy']} | {c['impossible']} | {over} | {c['success']} | {rate} |")
            if kind_of(suite).chained:
                notes.append(f"chains, k={k}: the policy had completed {sum(r[6] for r in sel) / max(len(sel), 1):.2f} subtasks on average")
        why = Counter(r[5] for r in rows if r[0] == suite and r[4] == "impossible")
        if why:
            notes.append(f"{suite} impossible: " + ", ".join(f"{w} ({n})" for w, n in why.most_common()))
        fails = Counter((r[1], r[5]) for r in rows if r[0] == suite and r[4] == "failure")
        if fails:
            notes.append(f"{suite} failures: " + ", ".join(f"{t}{' [' + w + ']' if w else ''} ({n})" for (t, w), n in fails.most_common()))
    return lines + [""] + [f"- {n}" for n in notes]


def write_section(path: Path, section: list[str]) -> None:
    """Replaces the section whose heading is ``section[0]`` in ``path`` (appends it if absent)."""
    text = path.read_text().splitlines() if path.exists() else []
    head = section[0]
    if head in text:
        a = text.index(head)
        b = next((i for i in range(a + 1, len(text)) if text[i].startswith("## ")), len(text))
        text = text[:a] + section + ([""] if b < len(text) else []) + text[b:]
    else:
        text = text + ([""] if text else []) + section
    path.write_text("\n".join(text).rstrip("\n") + "\n")


def takeover_main(args: argparse.Namespace) -> int:
    from ..envs.spec import load_suite

    jobs = [(s, t, args.states, tuple(args.takeover), args.variant, args.policy)
            for s in args.suites for t in range(len(load_suite(s).tasks))]
    jobs += [(CHAIN_SUITE, c, 1, tuple(args.takeover), args.variant, args.policy) for c in range(args.chains)]
    t0 = time.time()
    rows: list[tuple] = []
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with Pool(args.workers) as pool:
        for r in pool.imap_unordered(run_takeover, jobs):
            rows += r
            # Partial results survive an interrupted sweep.
            args.out.with_suffix(".takeover.partial").write_text("\n".join(map(str, sorted(rows))) + "\n")
    order = {s: i for i, s in enumerate(args.suites + [CHAIN_SUITE])}
    rows.sort(key=lambda r: (order[r[0]], r[1], r[2], r[3]))
    section = takeover_section(rows, args, time.time() - t0)
    write_section(args.out, section)
    print("\n".join(section))
    return 0


def histograms(demo_dir: Path, out: Path) -> None:
    """Writes the per-suite histogram of hard labels over the demos in ``demo_dir``."""
    import json

    import h5py
    import numpy as np

    lines = ["# Hard primitive labels of the expert demonstrations", ""]
    total = np.zeros(N_CLASSES, dtype=int)
    trans, rot = [], []
    rows = []
    for path in sorted(demo_dir.glob("*.hdf5")):
        with h5py.File(path, "r") as f:
            data = f["data"]
            thr = json.loads(data.attrs["label_thresholds"])
            demos = [k for k in data if k.startswith("demo_")]
            labels = np.concatenate([data[k]["labels"][:] for k in demos])
            acts = np.concatenate([data[k]["actions"][:] for k in demos])
        trans.append(np.linalg.norm(acts[:, :3], axis=1))
        rot.append(np.linalg.norm(acts[:, 3:6], axis=1))
        counts = np.bincount(labels, minlength=N_CLASSES)
        total += counts
        rows.append((path.stem, len(demos), counts))
    lines += [
        f"Thresholds (normalized action units): {thr}; expert noise 0.05 on the arm dimensions.",
        "Generated by `python -m prigo_harness expert-report --histograms` from `python -m prigo_harness demos` output.",
        "",
        "| suite | demos | steps | " + " | ".join(CLASS_NAMES) + " |",
        "|---|---|---|" + "---|" * N_CLASSES,
    ]
    for name, n, c in rows + [("all", sum(r[1] for r in rows), total)]:
        pct = " | ".join(f"{v} ({v / c.sum():.1%})" for v in c)
        lines.append(f"| {name} | {n} | {c.sum()} | {pct} |")
    t, r = np.concatenate(trans), np.concatenate(rot)
    q = [5, 25, 50, 75, 95]
    lines += [
        "",
        "Distribution of the expert actions behind the thresholds (percentiles 5/25/50/75/95):",
        "",
        f"- translation norm ||a[0:3]||: {', '.join(f'{v:.3f}' for v in np.percentile(t, q))}",
        f"- rotation norm ||a[3:6]||: {', '.join(f'{v:.3f}' for v in np.percentile(r, q))}",
        "",
        "Missing labels: " + (", ".join(n for n, c in zip(CLASS_NAMES, total) if c == 0) or "none")
        + "; rare (< 2% of steps): " + ", ".join(n for n, c in zip(CLASS_NAMES, total) if 0 < c < 0.02 * total.sum()) + ".",
    ]
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main(argv: Optional[List[str]] = None) -> int:
    ap = command_parser("expert-report", __doc__.split("\n\nExample")[0], raw=True)
    ap.add_argument("--suites", nargs="*", default=list(LIBERO_SUITES))
    ap.add_argument("--states", type=int, default=50)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--chains", type=int, default=100, help="chains to run (0 skips chains)")
    ap.add_argument("--variant", default="nominal")
    ap.add_argument("--out", type=Path, default=Path("results") / "experts.md")
    ap.add_argument("--histograms", type=Path, default=None,
                    help="only write label histograms of the demos in DIR (to primitive_histograms.md beside --out)")
    ap.add_argument("--takeover", type=lambda v: [int(k) for k in v.split(",")], default=None, metavar="K,...",
                    help="only measure takeovers after k policy steps (multiples of 8); --chains: chains to take over in")
    ap.add_argument("--policy", default="fp", choices=POLICIES, help="the policy before a takeover")
    args = ap.parse_args(argv)
    if args.histograms is not None:
        histograms(args.histograms, args.out.with_name("primitive_histograms.md"))
        return 0
    if args.takeover is not None:
        if any(k <= 0 or k % 8 for k in args.takeover):
            ap.error(f"--takeover steps must be positive multiples of 8 (the chunk's actions), got {args.takeover}")
        return takeover_main(args)

    from ..envs.spec import load_suite

    jobs = [(s, t, args.states, args.variant) for s in args.suites for t in range(len(load_suite(s).tasks))]
    t0 = time.time()
    lines = [
        "# Scripted experts",
        "",
        f"Noise-free privileged-state experts, variant `{args.variant}`, {args.states} init states per task,",
        "each episode within the suite's step budget (LIBERO's protocol). Generated by",
        "`python -m prigo_harness expert-report`.",
        "",
        "| suite | task | success | rate | mean steps | budget |",
        "|---|---|---|---|---|---|",
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with Pool(args.workers) as pool:
        results = []
        for r in pool.imap_unordered(run_task, jobs):
            results.append(r)
            # Partial results survive an interrupted sweep.
            args.out.with_suffix(".partial").write_text("\n".join(map(str, sorted(results))) + "\n")
        results.sort()
        per_suite: dict[str, list[int]] = {}
        for suite, _, name, ok, steps, budget in results:
            lines.append(f"| {suite} | {name} | {ok}/{args.states} | {ok / args.states:.0%} | {steps:.0f} | {budget} |")
            per_suite.setdefault(suite, []).append(ok)
        lines += ["", "| suite | tasks | mean rate | worst task |", "|---|---|---|---|"]
        for suite, oks in per_suite.items():
            lines.append(
                f"| {suite} | {len(oks)} | {sum(oks) / (len(oks) * args.states):.1%} | {min(oks) / args.states:.0%} |"
            )
        if args.chains > 0:
            done = sorted(pool.map(run_chain, [(i, args.variant) for i in range(args.chains)], chunksize=1))
            n = len(done)
            lengths = range(1, CHAIN_LENGTH + 1)
            lines += ["", f"## Chains ({n} of the fixed chains, subtask experts, no reset between subtasks)", ""]
            lines += ["| completed subtasks >= | " + " | ".join(map(str, lengths)) + " | avg. length |",
                      "|---|" + "---|" * CHAIN_LENGTH + "---|"]
            rates = [sum(d >= k for _, d in done) / n for k in lengths]
            avg = sum(d for _, d in done) / n
            lines.append("| rate | " + " | ".join(f"{r:.0%}" for r in rates) + f" | {avg:.2f} |")
    lines += ["", f"Wall time: {time.time() - t0:.0f} s with {args.workers} workers."]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0

