"""The chains' per-subtask table: how often each subtask succeeded when a chain reached it.

CALVIN's evaluation reports, beside the chain lengths, each subtask's success rate over
the attempts at it; the chain-length table alone does not say which subtasks end the
chains. A chain's record holds its index and how many subtasks it completed in a row, so
the subtask at position ``i`` was attempted when ``completed >= i`` and succeeded when
``completed > i`` (``suites/chains.json`` names them). Written by ``tables`` beside the
core's tables (``tables/chain_subtasks.csv`` and a section of ``tables.md``) for every
run with chain records.

Example:
    >>> rows = subtask_rates([{"suite": "chains", "chain": 0, "completed": 1, "policy": "fp", "arm": "nopg",
    ...                        "taxonomy": "full"}], chains=(("open_drawer", "close_drawer", "lift_red_block"),))
    >>> [(r.subtask, r.ok, r.attempts) for r in rows]
    [('close_drawer', 0, 1), ('open_drawer', 1, 1)]
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

from ... import _core
from ...vocabulary import arm_label
from .env import load_chains

CSV = "chain_subtasks.csv"


@dataclass
class SubtaskRate:
    policy: str
    arm: str
    subtask: str
    ok: int
    attempts: int

    def cell(self) -> str:
        lo, hi = _core.wilson_interval(self.ok, self.attempts)
        return f"{100 * self.ok / self.attempts:.0f} [{100 * lo:.0f}, {100 * hi:.0f}] ({self.ok}/{self.attempts})"


def subtask_rates(records: Sequence[Dict[str, Any]], chains: Optional[Sequence[Sequence[str]]] = None) -> List[SubtaskRate]:
    """Per (policy, arm/taxonomy, subtask): successes and attempts over the chain records
    without an error, sorted by policy, arm and subtask."""
    chains = load_chains() if chains is None else chains
    counts: Dict[Tuple[str, str, str], List[int]] = {}
    for r in records:
        if r.get("chain") is None or r.get("error") or "completed" not in r:
            continue
        arm = arm_label(r["arm"], r.get("taxonomy", "full"))
        done = int(r["completed"])
        for i, subtask in enumerate(chains[int(r["chain"])][: done + 1]):
            c = counts.setdefault((r["policy"], arm, subtask), [0, 0])
            c[0] += int(i < done)
            c[1] += 1
    return [SubtaskRate(*k, *v) for k, v in sorted(counts.items())]


def write(records: Sequence[Dict[str, Any]], tables: Path) -> str:
    """Writes ``tables/chain_subtasks.csv`` and returns its Markdown section ('' without chains)."""
    rows = subtask_rates(records)
    if not rows:
        return ""
    with open(tables / CSV, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["policy", "arm", "subtask", "succeeded", "attempts", "success_pct"])
        for r in rows:
            w.writerow([r.policy, r.arm, r.subtask, r.ok, r.attempts, f"{100 * r.ok / r.attempts:.1f}"])
    columns = sorted({(r.policy, r.arm) for r in rows})
    by = {(r.policy, r.arm, r.subtask): r for r in rows}
    subtasks = sorted({r.subtask for r in rows})
    lines = ["## Chains: success per subtask", "",
             "Each subtask's success over the chains that reached it, % [95% Wilson interval] (succeeded/attempts).", "",
             "| subtask | " + " | ".join(f"{p} {a}" for p, a in columns) + " |", "|---|" + "---|" * len(columns)]
    for s in subtasks:
        lines.append(f"| {s} | " + " | ".join(by[(p, a, s)].cell() if (p, a, s) in by else "-" for p, a in columns) + " |")
    return "\n".join(lines) + "\n"
