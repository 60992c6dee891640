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

import argparse
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Optional, Sequence

import numpy as np

from ..run.episodes import EpisodeKey
from ..run.records import RECORDS, read_records
from ..vocabulary import GUIDED_ARMS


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
    """The rows of one run folder (records with errors are left out, as in the tables)."""
    recs = [r for r in read_records(Path(run) / RECORDS) if not r.get("error") and r.get("success") is not None]
    twins = {EpisodeKey.of(r): r for r in recs if r["arm"] == "nopg"}
    rows = []
    for policy in sorted({r["policy"] for r in recs}):
        for arm in GUIDED_ARMS:
            guided = [r for r in recs if r["policy"] == policy and r["arm"] == arm and r.get("taxonomy", "full") == "full"]
            # The twin: the same episode key in the unguided arm.
            pairs = [(twins[k], r) for r in guided if (k := replace(EpisodeKey.of(r), arm="nopg", taxonomy="full")) in twins]
            if not pairs:
                continue
            first, share = [], []
            for a, b in pairs:
                la, lb = a["timeline"]["labels"], b["timeline"]["labels"]
                n = min(len(la), len(lb))
                differ = [i for i in range(n) if la[i] != lb[i]]
                first.append(differ[0] if differ else n)
                share.append(len(differ) / max(n, 1))
            on_target = None
            if arm == "oracle":
                hits = sum(sum(x == y for x, y in zip(r["timeline"]["labels"], r["timeline"]["oracle"])) for _, r in pairs)
                steps = sum(len(r["timeline"]["oracle"]) for _, r in pairs)
                on_target = hits / max(steps, 1)
            rows.append(Divergence(policy, arm, len(pairs), sum((not a["success"]) and b["success"] for a, b in pairs),
                                   sum(a["success"] and not b["success"] for a, b in pairs), float(np.median(first)),
                                   float(np.mean(share)), on_target))
    return rows


def markdown(runs: Sequence[str | Path]) -> str:
    lines = ["| run | policy | arm | pairs | won | lost | first differing step (median) | steps with another primitive | executed = oracle's target |",
             "|---|---|---|---|---|---|---|---|---|"]
    for run in runs:
        for r in divergence(run):
            target = "-" if r.on_target is None else f"{100 * r.on_target:.1f}%"
            lines.append(f"| {Path(run).name} | {r.policy} | {r.arm} | {r.pairs} | {r.won} | {r.lost} | {r.first_median:.0f} | "
                         f"{100 * r.differ_share:.1f}% | {target} |")
    return "\n".join(lines)


def main(argv: Optional[Sequence[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m prigo_harness pair-divergence", description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="run folders")
    a = ap.parse_args(argv)
    print(markdown(a.runs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
