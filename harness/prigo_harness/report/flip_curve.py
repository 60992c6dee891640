"""``python -m prigo_harness flip-curve RUN ...``: guidance's gain against its target's accuracy.

Each run is one point of the curve: its oracle arm guided toward the oracle's primitive
with a share ``oracle_flip`` of the chunk positions replaced by another class
(``run --oracle-flip F``; flip 0 is the plain oracle), paired with the run's unguided twins.
A run with a ``pg`` arm adds PANet's target (its online accuracy from the oracle arm of the
same run, when that arm is unflipped), one with a ``placebo`` arm the placebo's (a class
drawn uniformly per chunk from those the taxonomy and layout allow). Every row is tested
against the unguided arm and against the placebo on the same pairs (exact McNemar, the
core's ``paired_test``), per suite. The rows also say how often the executed primitive
(Eq. 2's label of the action the env received) equalled the target's class: how far the
guidance pulled the policy toward what it was told.

The curve is the check of issue 28: if guidance toward a wrong class gains as much as
guidance toward the right one, the gain is the nudge, not the primitive.

Example:
    >>> from prigo_harness.report.flip_curve import online_accuracy
    >>> online_accuracy([{"arm": "oracle", "timeline": {"labels": [1, 1], "panet": [1, 0], "oracle": [1, 1]}}])
    (1, 2)
"""

from __future__ import annotations

import json
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

from .. import _core
from ..cli import command_parser
from ..errors import ConfigError, PriGoError
from ..run.records import MANIFEST, RECORDS, parse_lines, run_records_text
from .paired import on_target

Record = Dict[str, Any]
def online_accuracy(records: Sequence[Record]) -> Tuple[int, int]:
    """PANet's argmax against the (unflipped) oracle's class on the oracle arm's steps."""
    hit = total = 0
    for r in records:
        t = r.get("timeline") or {}
        if r.get("arm") == "oracle" and t.get("oracle"):
            hit += sum(int(p == o) for p, o in zip(t["panet"], t["oracle"]))
            total += len(t["oracle"])
    return hit, total


@dataclass
class Row:
    """One target of the curve on one suite."""

    target: str
    #: Where the row stands in the curve: the oracle's by its flip, then PANet, then the placebo.
    rank: float
    accuracy: str
    suite: str
    success: Tuple[int, int]
    vs_nopg: Dict[str, Any]
    vs_placebo: Optional[Dict[str, Any]]
    followed: Tuple[int, int]

    def cells(self) -> List[str]:
        k, n = self.success
        lo, hi = _core.wilson_interval(k, n)
        test = lambda t: "-" if t is None else f"{t['won']} / {t['lost']}, {t['p']:.3g}"  # noqa: E731
        h, m = self.followed
        return [self.target, self.accuracy, self.suite, f"{100 * k / n:.1f} [{100 * lo:.1f}, {100 * hi:.1f}] (n={n})",
                test(self.vs_nopg), test(self.vs_placebo), f"{100 * h / m:.1f}" if m else "-"]


HEADER = ["target", "target accuracy", "suite", "guided success % [95% Wilson]", "vs unguided: won / lost, p",
          "vs placebo: won / lost, p", "executed = target (% of steps)"]


def curve(runs: Sequence[Path], policy: str, suites: Optional[Sequence[str]] = None) -> Tuple[List[Row], Dict[str, float]]:
    """The curve's rows (by target, then suite) and each suite's unguided success (%), on
    ``suites`` (default: every suite the runs hold)."""
    rows: List[Row] = []
    nopg: Dict[str, float] = {}
    twins: Dict[Tuple[Any, ...], bool] = {}
    seen: set = set()
    for run in runs:
        manifest = json.loads((run / MANIFEST).read_text())
        flip = float(manifest["config"].get("oracle_flip", 0.0))
        text = run_records_text(run)
        records = [json.loads(line) for line in parse_lines(text, run)]
        # Per-episode success: the chains (lengths, not successes) have their own tables.
        records = [r for r in records if r["policy"] == policy and r.get("taxonomy", "full") == "full"
                   and not r.get("error") and r.get("chain") is None and (not suites or r["suite"] in suites)]
        if not records:
            where = f" on {', '.join(suites)}" if suites else ""
            raise ConfigError(f"{run} holds no records of policy {policy!r}{where} (the chains are left out)")
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / RECORDS
            path.write_text("".join(json.dumps(r) + "\n" for r in records))
            for suite in sorted({r["suite"] for r in records}):
                mine = [r for r in records if r["suite"] == suite]
                base = [r for r in mine if r["arm"] == "nopg"]
                if not base:
                    raise ConfigError(f"{run}: no unguided arm on {suite} to pair with")
                for r in base:
                    # Points of one curve share their unguided episodes; a run of other
                    # checkpoints or settings would pair its rows with other twins.
                    twin = (suite, r["task"], r["init_state"], r["seed"])
                    if twins.setdefault(twin, bool(r["success"])) != bool(r["success"]):
                        raise ConfigError(f"{run}: its unguided episode {twin} differs from another run's; "
                                          "the runs of one curve must share their unguided arm (run them with --reuse)")
                nopg.setdefault(suite, 100 * sum(bool(r["success"]) for r in base) / len(base))
                arms = {r["arm"] for r in mine}
                acc = online_accuracy(mine) if flip == 0 else (0, 0)
                targets = [("oracle", f"oracle, flip {flip:g}", flip, f"{100 * (1 - flip):g}% (by construction)"),
                           ("pg", "PANet", 2.0, f"{100 * acc[0] / acc[1]:.1f}% online" if acc[1] else "-"),
                           ("placebo", "placebo", 3.0, "uniform over the allowed classes")]
                for arm, name, rank, accuracy in targets:
                    if arm not in arms or (name, suite) in seen:
                        continue
                    seen.add((name, suite))
                    guided = [r for r in mine if r["arm"] == arm]
                    test = lambda b: _core.paired_test(str(path), f"{policy} {arm} vs {b} on {suite}")  # noqa: E731
                    rows.append(Row(name, rank, accuracy, suite, (sum(bool(r["success"]) for r in guided), len(guided)),
                                    test("nopg"), test("placebo") if "placebo" in arms and arm != "placebo" else None,
                                    on_target(guided, arm)))
    rows.sort(key=lambda r: (r.rank, r.suite))
    return rows, nopg


def markdown(rows: List[Row], nopg: Dict[str, float], policy: str) -> str:
    lines = [f"Policy {policy}; unguided success: " + ", ".join(f"{s} {v:.1f}%" for s, v in sorted(nopg.items())), "",
             "| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    lines += ["| " + " | ".join(r.cells()) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def main(argv: Optional[List[str]] = None) -> int:
    p = command_parser("flip-curve", __doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", metavar="RUN", help="run folders: one per flip (their oracle arms), and any with pg / placebo arms")
    p.add_argument("--policy", default="fp", help="which policy's episodes")
    p.add_argument("--suites", help="comma-separated suites to show (default: every suite of the runs)")
    p.add_argument("--out", type=Path, help="write the markdown table here as well")
    a = p.parse_args(argv)
    try:
        rows, nopg = curve([Path(r) for r in a.runs], a.policy, a.suites.split(",") if a.suites else None)
    except (PriGoError, OSError, KeyError, json.JSONDecodeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    text = markdown(rows, nopg, a.policy)
    print(text, end="")
    if a.out:
        a.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
