"""How far the guided arms of a run moved from their unguided twins, pair by pair.

``python -m prigo_harness pair-divergence RUN [RUN ...]`` prints, per run, policy and guided
arm: the pairs won and lost against ``nopg`` (the discordant pairs of the McNemar test), the
median step at which the executed primitive first differs from the twin's, the share of
steps whose executed primitive differs, and, for the oracle arm, how often the executed
primitive is the oracle's target. It answers "does guidance change the executed part of
the chunk at all, and toward the target?" from the records alone (``timeline.labels``,
``timeline.oracle``).

Example (the committed first-evidence run at the profiles' defaults):
    >>> rows = divergence("results/oracle_first/default")
    >>> r = next(r for r in rows if r.policy == "fp" and r.arm == "oracle")
    >>> (r.pairs, r.won, r.lost), r.first_median
    ((50, 1, 0), 21.5)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from ..cli import command_parser
from ..report.paired import on_target, paired_cells
from ..run.records import RECORDS, read_records
from ..suite_kinds import kind_of
from ..vocabulary import FIXED_TARGET_ARMS, GUIDED_ARMS


@dataclass(frozen=True)
class Divergence:
    """One (policy, guided arm) of a run against its nopg twins."""

    policy: str
    arm: str
    pairs: int
    won: int
    lost: int
    #: Median over pairs of the first step whose executed primitive differs (the
    #: shorter episode's length when none does).
    first_median: float
    #: Mean over pairs of the share of steps (of the shorter episode) with another primitive.
    differ_share: float
    #: Oracle arm: share of its executed steps whose primitive is the oracle's target.
    on_target: Optional[float]


def divergence(run: str | Path) -> list[Divergence]:
    """The rows of one run folder, pooled over its LIBERO-style suites (full taxonomy; pairs
    with an error record on either side are left out, as in the tables)."""
    cells = paired_cells(read_records(Path(run) / RECORDS))
    rows = []
    for policy in sorted({c.policy for c in cells}):
        for arm in GUIDED_ARMS:
            pairs = [p for c in cells if (c.policy, c.arm, c.taxonomy) == (policy, arm, "full") and not kind_of(c.suite).chained
                     for p in c.pairs if p.verdict != "error"]
            if not pairs:
                continue
            first, share = [], []
            for p in pairs:
                la, lb = p.nopg["timeline"]["labels"], p.guided["timeline"]["labels"]
                n = min(len(la), len(lb))
                differ = [i for i in range(n) if la[i] != lb[i]]
                first.append(differ[0] if differ else n)
                share.append(len(differ) / max(n, 1))
            target_share = None
            if arm in FIXED_TARGET_ARMS:  # how often the executed primitive is the target's
                hits, steps = on_target([p.guided for p in pairs], arm)
                target_share = hits / max(steps, 1)
            rows.append(Divergence(policy, arm, len(pairs), sum(p.verdict == "won" for p in pairs),
                                   sum(p.verdict == "lost" for p in pairs), float(np.median(first)),
                                   float(np.mean(share)), target_share))
    return rows


def markdown(runs: Sequence[str | Path]) -> str:
    lines = ["| run | policy | arm | pairs | won | lost | first differing step (median) | steps with another primitive | executed = target's class (oracle, placebo) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for run in runs:
        for r in divergence(run):
            target = "-" if r.on_target is None else f"{100 * r.on_target:.1f}%"
            lines.append(f"| {Path(run).name} | {r.policy} | {r.arm} | {r.pairs} | {r.won} | {r.lost} | {r.first_median:.0f} | "
                         f"{100 * r.differ_share:.1f}% | {target} |")
    return "\n".join(lines)


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = command_parser("pair-divergence", __doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders")
    a = ap.parse_args(argv)
    print(markdown(a.runs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
