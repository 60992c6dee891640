"""Per-task tables of a run on a Meta-World suite, for results/metaworld.md (the core's
run tables have the paper's LIBERO columns; these have one row per Meta-World task).

Usage:
    python -m prigo_harness metaworld-tables RUN_DIR [RUN_DIR ...] [--out results/metaworld.md]

For each policy: success per task and arm in %, with the 95% Wilson interval over all
tasks, and the exact paired McNemar p of each guided arm against ``nopg`` (pairs share
task, init state and seed). Replaces the "Policies" section of ``--out``.

Example:
    >>> rows = [{"suite": "metaworld_mt10", "task": 0, "init_state": 0, "seed": 0, "policy": "fp", "arm": a,
    ...          "taxonomy": "full", "success": s} for a, s in (("nopg", False), ("pg", True))]
    >>> section(rows, "metaworld_mt10", "RUN")[7]
    '| reach-v3 | 0/1 | 1/1 |'
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any, Dict, List, Optional

from .._core import mcnemar_exact, wilson_interval
from ..cli import command_parser
from ..vocabulary import ARMS, arm_label


def _pct(k: int, n: int) -> str:
    lo, hi = wilson_interval(k, n)
    return f"{100 * k / n:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]" if n else "-"


def section(records: List[Dict[str, Any]], suite: str, run: str) -> List[str]:
    """The Markdown "Policies" section of the records of ``suite``."""
    from ..envs.spec import load_suite

    spec = load_suite(suite)
    recs = [r for r in records if r.get("suite") == suite and "error" not in r]
    errors = sum(1 for r in records if r.get("suite") == suite and "error" in r)
    arms = sorted({arm_label(r["arm"], r["taxonomy"]) for r in recs}, key=lambda a: (ARMS.index(a.split("/")[0]), a))
    by: Dict[tuple, Dict[tuple, bool]] = defaultdict(dict)
    for r in recs:
        by[(r["policy"], arm_label(r["arm"], r["taxonomy"]))][(r["task"], r["init_state"], r["seed"])] = bool(r["success"])
    lines = [f"## Policies ({suite})", "",
             f"Runs `{run}`: success per task (successes / episodes), then over all tasks in % with the 95% Wilson",
             "interval; McNemar: exact paired p of the arm against nopg (same task, init state, seed, noise)."
             + (f" {errors} error records left out." if errors else ""), ""]
    for policy in sorted({r["policy"] for r in recs}):
        lines += [f"| {policy} task | " + " | ".join(arms) + " |", "|---|" + "---|" * len(arms)]
        for t in spec.tasks:
            cells = []
            for a in arms:
                v = [s for (task, _, _), s in by[(policy, a)].items() if task == t.index]
                cells.append(f"{sum(v)}/{len(v)}" if v else "-")
            if any(c != "-" for c in cells):
                lines.append(f"| {t.name} | " + " | ".join(cells) + " |")
        lines.append("| **all** | " + " | ".join(_pct(sum(by[(policy, a)].values()), len(by[(policy, a)])) for a in arms) + " |")
        base = by[(policy, "nopg")]
        tests = []
        for a in arms[1:]:
            pairs = [(base[k], s) for k, s in by[(policy, a)].items() if k in base]
            b = sum(1 for x, y in pairs if x and not y)
            c = sum(1 for x, y in pairs if y and not x)
            tests.append(f"{a}: n = {len(pairs)} pairs, nopg-only {b}, {a}-only {c}, p = {mcnemar_exact(b, c):.3g}")
        lines += ["", f"McNemar ({policy}): " + "; ".join(tests) if tests else "", ""]
    return lines


def main(argv: Optional[List[str]] = None) -> int:
    from ..run.records import read_run_records
    from ..vocabulary import METAWORLD_SUITES
    from .expert_report import write_section

    ap = command_parser("metaworld-tables", __doc__, raw=True)
    ap.add_argument("runs", type=Path, nargs="+", help="run folders (e.g. one per policy)")
    ap.add_argument("--suite", default=METAWORLD_SUITES[0], choices=METAWORLD_SUITES)
    ap.add_argument("--out", type=Path, default=Path("results") / "metaworld.md")
    ap.add_argument("--note", default="", help="a line put under the heading (e.g. the run commands)")
    a = ap.parse_args(argv)
    records = [r for run in a.runs for r in read_run_records(run)]
    lines = section(records, a.suite, ", ".join(str(r) for r in a.runs))
    if a.note:
        lines[2:2] = [a.note, ""]
    write_section(a.out, lines)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
