"""``python -m prigo_harness plan RUN --effect 3``: how many episodes a wanted effect needs.

A pilot run's records give each comparison's pairs and its discordance (the share of
pairs whose twins differ); under the paired model of the core's ``report/power.rs`` that
discordance fixes the power of the exact McNemar test at any n. The plan says, per
comparison (the run's primary ones unless ``--comparison`` names others): what the run
can detect now at the wanted power, and how many pairs, and so init states per task (or
chains per arm), the wanted effect needs. A pilot's discordance is itself an estimate:
a plan from a few dozen pairs is a rough one, and the plan says how many it read.

Example:
    >>> from prigo_harness.report.plan import Plan
    >>> p = Plan("fp pg vs nopg on average", pairs=400, won=22, lost=12, per_state=40, effect=0.03)
    >>> p.needed is not None and p.needed > 400, round(100 * p.discordance, 1)
    (True, 8.5)
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional, Sequence

from .. import _core
from ..cli import command_parser
from ..errors import ConfigError, PriGoError, RecordsError
from ..suite_kinds import kind_of
from ..vocabulary import DEFAULT_PRIMARY
from ..run.records import MANIFEST, RECORDS, run_records_text

#: No plan asks for more pairs than this (a run of 100,000 episode pairs per arm).
MAX_PAIRS = 100_000


@dataclass
class Plan:
    """One comparison's plan from its pilot counts (``per_state``: pairs one init state
    per task adds, or 1 per chain on the chains)."""

    comparison: str
    pairs: int
    won: int
    lost: int
    per_state: float
    effect: float
    alpha: float = 0.05
    power: float = 0.8

    @property
    def discordance(self) -> float:
        return (self.won + self.lost) / self.pairs if self.pairs else 0.0

    @property
    def detectable(self) -> Optional[float]:
        """The effect the pilot's own pairs detect at the wanted power (None: none)."""
        if not self.pairs or not self.discordance:
            return None
        return _core.minimum_detectable_effect(self.pairs, self.discordance, self.alpha, self.power)

    @property
    def needed(self) -> Optional[int]:
        """Pairs the wanted effect needs; None where the discordance is below the effect
        (no paired run of that discordance can show it) or beyond :data:`MAX_PAIRS`."""
        if not self.pairs or self.effect > self.discordance:
            return None
        return _core.pairs_needed(self.effect, self.discordance, self.alpha, self.power, MAX_PAIRS)

    @property
    def chained(self) -> bool:
        """Whether the comparison's scope is a suite of chains (a pair per chain)."""
        scope = self.comparison.rsplit(" on ", 1)[-1]
        return scope != "average" and kind_of(scope).chained

    def line(self) -> str:
        unit = "chains per arm" if self.chained else "init states per task"
        if not self.pairs:
            return f"- {self.comparison}: no pairs in this run"
        now = self.detectable
        head = (f"- {self.comparison}: {self.pairs} pairs, {self.won} won / {self.lost} lost (discordance "
                f"{100 * self.discordance:.1f}%); detectable now at {100 * self.power:.0f}% power: "
                + ("none" if now is None else f"{100 * now:.1f} points"))
        n = self.needed
        if n is None:
            why = (f"the discordance is below the effect: no number of pairs shows {100 * self.effect:g} points"
                   if self.effect > self.discordance else f"more than {MAX_PAIRS} pairs")
            return f"{head}; {100 * self.effect:g} points: {why}"
        states = math.ceil(n / self.per_state)
        each = "" if self.per_state == 1 else f" ({self.per_state:g} pairs each)"
        return f"{head}; {100 * self.effect:g} points needs {n} pairs: {states} {unit}{each}"


def init_states(manifest: dict) -> List[int]:
    """The init states a run (or a merged run) covered."""
    if manifest.get("init_states"):
        return list(manifest["init_states"])
    config = manifest.get("config", {})
    first = int(config.get("first_init_state", 0))
    return list(range(first, first + int(config.get("n_init_states", 1))))


def plan(runs: Sequence[Path], comparisons: Sequence[str], effect: float, alpha: float, power: float) -> List[Plan]:
    """The plans of ``comparisons`` from the records of ``runs`` pooled (e.g. a table's
    two halves: each its own init states)."""
    texts, states = [], set()
    for run in runs:
        if not (run / RECORDS).exists() and not (run / (RECORDS + ".gz")).exists():
            raise RecordsError(f"{run}: no {RECORDS} (a run folder of the pilot)")
        texts.append(run_records_text(run))
        try:
            manifest = json.loads((run / MANIFEST).read_text())
        except (OSError, json.JSONDecodeError):
            manifest = {}
        states |= {(str(run), i) for i in init_states(manifest)}
    out = []
    with tempfile.TemporaryDirectory() as tmp:  # the core reads a file
        records = Path(tmp) / RECORDS
        records.write_text("".join(t if t.endswith("\n") or not t else t + "\n" for t in texts))
        for c in comparisons:
            t = _core.paired_test(str(records), c)
            pl = Plan(t["comparison"], t["pairs"], t["won"], t["lost"], 1.0, effect, alpha, power)
            # Pairs one init state per task adds (one chain adds one pair on the chains).
            pl.per_state = 1.0 if pl.chained else max(t["pairs"] / max(len(states), 1), 1.0)
            out.append(pl)
    return out


def main(argv: Optional[List[str]] = None) -> int:
    p = command_parser("plan", __doc__.split("\n\n")[0])
    p.add_argument("runs", nargs="+", metavar="RUN", help="pilot run folders (records.jsonl or .gz, manifest.json), pooled")
    p.add_argument("--effect", type=float, required=True, help="the wanted difference, percentage points (e.g. 3)")
    p.add_argument("--comparison", action="append", metavar="COMPARISON",
                   help="POLICY ARM vs BASE on SCOPE (repeatable; default: the run's primary comparisons)")
    p.add_argument("--power", type=float, default=0.8, help="wanted power")
    p.add_argument("--alpha", type=float, default=0.05, help="two-sided level")
    a = p.parse_args(argv)
    try:
        if not 0 < a.effect < 100 or not 0 < a.power < 1 or not 0 < a.alpha < 1:
            raise ConfigError(f"need 0 < --effect < 100 points, 0 < --power < 1 and 0 < --alpha < 1; got {a.effect}, {a.power}, {a.alpha}")
        runs = [Path(r) for r in a.runs]
        named = a.comparison
        if not named:
            try:
                named = json.loads((runs[0] / MANIFEST).read_text()).get("primary")
            except (OSError, json.JSONDecodeError):
                named = None
        plans = plan(runs, named or list(DEFAULT_PRIMARY), a.effect / 100, a.alpha, a.power)
    except PriGoError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"Plan from {', '.join(map(str, runs))} (exact McNemar / sign test, two-sided alpha {a.alpha:g}, power {a.power:g}; "
          "the discordance is the pilot's estimate):")
    for pl in plans:
        print(pl.line())
    return 0


if __name__ == "__main__":
    sys.exit(main())
