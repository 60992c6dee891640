"""Per cell (suite x policy x guided arm and taxonomy), the pairs of a run: each guided
episode beside its unguided twin (same suite, task, init state, chain, seed and policy),
and which of them guidance won, lost or tied.

A pair is *won* when the guided episode succeeded and its twin did not (chains: it
completed more subtasks), *lost* the other way round, *tied* otherwise; a pair with an
error record on either side is counted apart. These are the discordant counts the
tables' exact McNemar test is computed from (``rust/core/src/report/tables.rs``); this
module only lists the pairs (and counts how often a guided arm executed its target's
class, :func:`on_target`), it computes no statistic.

Example:
    >>> key = {"suite": "libero_goal", "task": 0, "init_state": 0, "seed": 0, "policy": "fp", "chain": None,
    ...        "taxonomy": "full"}
    >>> cells = paired_cells([{**key, "arm": "nopg", "success": False}, {**key, "arm": "pg", "success": True}])
    >>> [(c.label, c.won, c.lost, c.tied) for c in cells]
    [('libero_goal fp pg/full', 1, 0, 0)]
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Tuple

from ..run.episodes import EpisodeKey
from ..vocabulary import FIXED_TARGET_ARMS, arm_label

Record = Dict[str, Any]
#: An episode's identity apart from its arm: what twins share.
Twin = Tuple[str, int, int, int, str, int]


def _twin(r: Record) -> Twin:
    chain = -1 if r.get("chain") is None else int(r["chain"])
    return (r["suite"], int(r["task"]), int(r["init_state"]), chain, r["policy"], int(r["seed"]))


def outcome(r: Record) -> Optional[float]:
    """1/0 for a suite episode, subtasks completed for a chain; None for an error."""
    if r.get("error"):
        return None
    if "completed" in r:
        return float(r["completed"])
    return float(bool(r.get("success")))


@dataclass
class Pair:
    nopg: Record
    guided: Record

    @property
    def verdict(self) -> str:
        """``won``, ``lost``, ``tied`` or ``error``."""
        a, b = outcome(self.nopg), outcome(self.guided)
        if a is None or b is None:
            return "error"
        return "won" if b > a else "lost" if b < a else "tied"

    @property
    def keys(self) -> Tuple[EpisodeKey, EpisodeKey]:
        return EpisodeKey.of(self.nopg), EpisodeKey.of(self.guided)


@dataclass
class Cell:
    suite: str
    policy: str
    arm: str
    taxonomy: str
    pairs: List[Pair] = field(default_factory=list)

    @property
    def label(self) -> str:
        return f"{self.suite} {self.policy} {arm_label(self.arm, self.taxonomy)}"

    def count(self, verdict: str) -> int:
        return sum(1 for p in self.pairs if p.verdict == verdict)

    @property
    def won(self) -> int:
        return self.count("won")

    @property
    def lost(self) -> int:
        return self.count("lost")

    @property
    def tied(self) -> int:
        return self.count("tied")


def paired_cells(records: List[Record]) -> List[Cell]:
    """Every cell with at least one pair, its pairs in episode order (task, init state,
    chain, seed); cells ordered by suite, policy, arm, taxonomy."""
    nopg: Dict[Twin, Record] = {_twin(r): r for r in records if r["arm"] == "nopg"}
    cells: Dict[Tuple[str, str, str, str], Cell] = {}
    for r in sorted((r for r in records if r["arm"] != "nopg"), key=_twin):
        twin = nopg.get(_twin(r))
        if twin is None:
            continue
        k = (r["suite"], r["policy"], r["arm"], r["taxonomy"])
        cells.setdefault(k, Cell(*k)).pairs.append(Pair(twin, r))
    return [cells[k] for k in sorted(cells)]


def target_key(arm: str) -> str:
    """The timeline key holding a guided arm's target class per executed step: the oracle's
    and the placebo's under their own name, PANet's argmax (``pg``) under ``panet``."""
    return arm if arm in FIXED_TARGET_ARMS else "panet"


def on_target(records: List[Record], arm: str) -> Tuple[int, int]:
    """Over ``records`` of ``arm``: the executed steps whose Eq. 2 label (``timeline.labels``)
    equals the arm's target class, and all their steps (records without a timeline skipped).

    >>> on_target([{"arm": "oracle", "timeline": {"labels": [1, 2, 3], "oracle": [1, 2, 0]}}], "oracle")
    (2, 3)
    """
    hits = steps = 0
    for r in records:
        t = r.get("timeline") or {}
        target = t.get(target_key(arm))
        if r.get("arm") != arm or not target:
            continue
        for label, cls in zip(t["labels"], target):
            hits += int(label == cls)
            steps += 1
    return hits, steps


def first_pairs(cells: List[Cell], n: int) -> List[Pair]:
    """The first ``n`` pairs of each cell without an error record (the ones to film)."""
    out: List[Pair] = []
    for c in cells:
        out += [p for p in c.pairs if p.verdict != "error"][:n]
    return out
