"""Nightly trend tables: `python -m prigo_harness tables --trend results/nightly`.

Each subfolder of the folder is one night (a run folder: ``manifest.json`` and
``records.jsonl``), labelled and ordered by its name (the date, for ``--profile
nightly``). Per suite, policy and arm (``nopg`` or ``pg/<taxonomy>``) and night: the
success rate with its 95% Wilson interval (chains: the average number of completed
subtasks, with a normal-approximation interval), the PG - noPG difference, and a flag
where a night differs significantly from the previous one:

- the same episode keys both nights (task, init state, chain, seed; the config hash is
  ignored): paired, the exact McNemar test on the episodes whose outcome changed (for
  chains, the exact sign test on the chains that got longer or shorter);
- otherwise unpaired: Fisher's exact test (chains: Welch's z-test), marked "unpaired".

Writes ``trend.md``, ``trend.csv``, ``trend.png`` and ``index.html`` (the HTML page,
:func:`prigo_harness.report.html.write_trend_page`) into the folder.

The tests and intervals are the Rust core's (``rust/core/src/report/stats.rs``), the
same the run tables use.

Example:
    >>> from prigo_harness.envs.spec import suites_dir
    >>> rows = build(load_nights(suites_dir().parent / "results" / "nightly"))
    >>> sorted({(r.suite, r.arm) for r in rows})[:2]
    [('libero_goal', 'nopg'), ('libero_goal', 'pg/full')]
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Tuple

from .._core import fisher_exact, mcnemar_exact, welch_z_p, wilson_interval
from ..suite_kinds import kind_of
from ..vocabulary import CHAIN_LENGTH, arm_label
from ..errors import RecordsError
from .records import MANIFEST, RECORDS, read_records

#: (suite, policy, arm)
Group = Tuple[str, str, str]
#: An episode's identity within its group, the same every night of one config.
PairKey = Tuple[int, int, Optional[int], int]
Z95 = 1.959963984540054


# ------------------------------------------------------------------ cells
@dataclass
class Cell:
    """One suite, policy and arm on one night."""

    outcomes: Dict[PairKey, float] = field(default_factory=dict)
    errors: int = 0

    @property
    def n(self) -> int:
        return len(self.outcomes)

    def estimate(self, chains: bool) -> Tuple[float, float, float]:
        """(value, lo, hi): success in %, Wilson; chains: average length, normal approx."""
        v = list(self.outcomes.values())
        if chains:
            m = sum(v) / len(v)
            sd = math.sqrt(sum((x - m) ** 2 for x in v) / (len(v) - 1)) if len(v) > 1 else 0.0
            half = Z95 * sd / math.sqrt(len(v))
            return m, max(0.0, m - half), min(float(CHAIN_LENGTH), m + half)
        k = int(sum(v))
        lo, hi = wilson_interval(k, len(v))
        return 100 * k / len(v), 100 * lo, 100 * hi


def compare(prev: Cell, cur: Cell, chains: bool) -> Tuple[float, str]:
    """p of cur vs prev, and the test's name."""
    if prev.outcomes.keys() == cur.outcomes.keys():
        up = sum(1 for k, v in cur.outcomes.items() if v > prev.outcomes[k])
        down = sum(1 for k, v in cur.outcomes.items() if v < prev.outcomes[k])
        return mcnemar_exact(up, down), ("sign test" if chains else "McNemar")
    if chains:
        return welch_z_p(list(prev.outcomes.values()), list(cur.outcomes.values())), "Welch, unpaired"
    k1, k2 = int(sum(prev.outcomes.values())), int(sum(cur.outcomes.values()))
    return fisher_exact(k1, prev.n, k2, cur.n), "Fisher, unpaired"


@dataclass
class Night:
    label: str
    config_hash: str
    cells: Dict[Group, Cell]


def load_night(run: Path) -> Night:
    cells: Dict[Group, Cell] = {}
    for r in read_records(run / RECORDS):
        cell = cells.setdefault((r["suite"], r["policy"], arm_label(r["arm"], r["taxonomy"])), Cell())
        if r.get("error"):
            cell.errors += 1
            continue
        outcome = r.get("completed", r.get("success"))
        if outcome is None:
            continue
        cell.outcomes[(r["task"], r["init_state"], r.get("chain"), r["seed"])] = float(outcome)
    man = run / MANIFEST
    h = json.loads(man.read_text()).get("config_hash", "?") if man.exists() else "?"
    return Night(run.name, h, cells)


def load_nights(root: Path) -> List[Night]:
    """Every subfolder of `root` holding records, ordered by name."""
    if not root.is_dir():
        raise RecordsError(f"{root} is not a folder of nightly runs")
    nights = [load_night(d) for d in sorted(root.iterdir()) if d.is_dir() and (d / RECORDS).exists()]
    if not nights:
        raise RecordsError(f"{root} has no run folders (subfolders with {RECORDS})")
    return nights


# ------------------------------------------------------------------ the trend
@dataclass
class Row:
    """One CSV row: a group on a night."""

    night: str
    suite: str
    policy: str
    arm: str
    n: int
    errors: int
    value: Optional[float]
    lo: Optional[float]
    hi: Optional[float]
    pg_minus_nopg: Optional[float] = None
    prev_p: Optional[float] = None
    prev_test: str = ""
    flag: str = ""  # "up" / "down" where significant

    @property
    def metric(self) -> str:
        return "avg_len" if kind_of(self.suite).chained else "success_pct"


def build(nights: List[Night], alpha: float = 0.05) -> List[Row]:
    groups = sorted({g for n in nights for g in n.cells})
    rows: List[Row] = []
    for g in groups:
        suite, policy, arm = g
        chains = kind_of(suite).chained
        prev: Optional[Cell] = None
        for night in nights:
            cell = night.cells.get(g)
            if cell is None or cell.n == 0:
                rows.append(Row(night.label, suite, policy, arm, 0, cell.errors if cell else 0, None, None, None))
                prev = None  # a gap: the next night is not compared across it
                continue
            v, lo, hi = cell.estimate(chains)
            row = Row(night.label, suite, policy, arm, cell.n, cell.errors, v, lo, hi)
            base = night.cells.get((suite, policy, "nopg"))
            if arm != "nopg" and base is not None and base.n:
                row.pg_minus_nopg = v - base.estimate(chains)[0]
            if prev is not None:
                row.prev_p, row.prev_test = compare(prev, cell, chains)
                if row.prev_p < alpha:
                    row.flag = "up" if v > prev.estimate(chains)[0] else "down"
            rows.append(row)
            prev = cell
    return rows


def _fmt(x: Optional[float], chains: bool) -> str:
    return "-" if x is None else (f"{x:.2f}" if chains else f"{x:.1f}")


def _p(p: float) -> str:
    return f"{p:.3f}" if p >= 0.001 else f"{p:.1e}"


def markdown(nights: List[Night], rows: List[Row], alpha: float) -> str:
    labels = [n.label for n in nights]
    by = {(r.suite, r.policy, r.arm, r.night): r for r in rows}
    out = ["# Nightly trend", "", f"{len(nights)} nights, {labels[0]} .. {labels[-1]}.", ""]
    out += ["| night | config hash | episodes | errors |", "|---|---|---|---|"]
    for i, n in enumerate(nights):
        changed = " (changed)" if i and n.config_hash != nights[i - 1].config_hash else ""
        eps = sum(c.n for c in n.cells.values())
        errs = sum(c.errors for c in n.cells.values())
        out.append(f"| {n.label} | `{n.config_hash}`{changed} | {eps} | {errs} |")
    for suite in sorted({r.suite for r in rows}):
        chains = kind_of(suite).chained
        what = "average chain length (completed subtasks), 95% normal interval" if chains else "success rate, % [95% Wilson interval]"
        out += ["", f"## {suite}: {what}", "", "| policy | arm | " + " | ".join(labels) + " |", "|---|---|" + "---|" * len(labels)]
        series = sorted({(r.policy, r.arm) for r in rows if r.suite == suite})
        for policy, arm in series:
            cells = []
            for lab in labels:
                r = by[(suite, policy, arm, lab)]
                if r.value is None:
                    cells.append("-" + (f" ({r.errors} err)" if r.errors else ""))
                    continue
                c = f"{_fmt(r.value, chains)} [{_fmt(r.lo, chains)}, {_fmt(r.hi, chains)}] n={r.n}"
                if r.errors:
                    c += f" ({r.errors} err)"
                if r.flag:
                    c += f" **{'▲' if r.flag == 'up' else '▼'} p={_p(r.prev_p)}** ({r.prev_test})"
                elif r.prev_test.endswith("unpaired"):
                    c += " (unpaired)"
                cells.append(c)
            out.append(f"| {policy} | {arm} | " + " | ".join(cells) + " |")
        unit = "subtasks" if chains else "pp"
        for policy, arm in series:
            if arm == "nopg":
                continue
            diffs = [by[(suite, policy, arm, lab)].pg_minus_nopg for lab in labels]
            out.append(f"| {policy} | {arm} − nopg ({unit}) | " + " | ".join("-" if d is None else f"{d:+.1f}" if not chains else f"{d:+.2f}" for d in diffs) + " |")
    out += [
        "",
        f"▲/▼: differs from the previous night at p < {alpha:g}. Paired (the same episode keys both nights): "
        "exact McNemar test on the episodes whose outcome changed (chains: exact sign test on the chains "
        "that got longer or shorter); otherwise unpaired: Fisher's exact test (chains: Welch's z-test). "
        "Error records are left out of the rates and counted apart.",
        "",
    ]
    return "\n".join(out)


def write_csv(rows: List[Row], path: Path) -> None:
    cols = ["night", "suite", "policy", "arm", "metric", "n", "errors", "value", "lo", "hi", "pg_minus_nopg", "prev_p", "prev_test", "flag"]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            vals = [r.night, r.suite, r.policy, r.arm, r.metric, r.n, r.errors, r.value, r.lo, r.hi, r.pg_minus_nopg, r.prev_p, r.prev_test, r.flag]
            w.writerow(["" if v is None else (f"{v:.6g}" if isinstance(v, float) else v) for v in vals])


def plot(nights: List[Night], rows: List[Row], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [n.label for n in nights]
    suites = sorted({r.suite for r in rows})
    fig, axes = plt.subplots(1, len(suites), figsize=(max(4.5, 1.0 + 0.6 * len(labels)) * len(suites), 3.8), squeeze=False)
    for ax, suite in zip(axes[0], suites):
        chains = kind_of(suite).chained
        series = sorted({(r.policy, r.arm) for r in rows if r.suite == suite})
        width = 0.6 / max(1, len(series))
        for j, (policy, arm) in enumerate(series):
            pts = [(i, r) for i, lab in enumerate(labels) for r in rows
                   if (r.suite, r.policy, r.arm, r.night) == (suite, policy, arm, lab) and r.value is not None]
            if not pts:
                continue
            xs = [i + (j - (len(series) - 1) / 2) * width for i, _ in pts]
            ys = [r.value for _, r in pts]
            err = [[r.value - r.lo for _, r in pts], [r.hi - r.value for _, r in pts]]
            line = ax.errorbar(xs, ys, yerr=err, marker="o", ms=4, capsize=3, label=f"{policy} {arm}")
            flagged = [(x, r.value) for x, (_, r) in zip(xs, pts) if r.flag]
            if flagged:  # significant change from the previous night
                ax.scatter(*zip(*flagged), s=90, facecolors="none", edgecolors=line[0].get_color())
        ax.set_xticks(range(len(labels)), labels, rotation=45, ha="right", fontsize=7)
        ax.set_ylim(*((-0.1, CHAIN_LENGTH + 0.1) if chains else (-3, 103)))  # a margin, so 0 and 100 % show
        ax.set_ylabel("avg. length (subtasks)" if chains else "success (%)")
        ax.set_title(suite, fontsize=10)
        ax.legend(fontsize=6, ncol=2)
    fig.suptitle("Nightly trend, 95% intervals\ncircled: significant change from the previous night", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_trend(root: Path, alpha: float = 0.05) -> str:
    """Writes trend.md, trend.csv, trend.png and index.html into `root`; returns the Markdown."""
    nights = load_nights(root)
    rows = build(nights, alpha)
    text = markdown(nights, rows, alpha)
    (root / "trend.md").write_text(text)
    write_csv(rows, root / "trend.csv")
    try:
        plot(nights, rows, root / "trend.png")
    except ImportError:  # matplotlib is optional for the tables themselves
        pass
    from ..report.trend_page import write_trend_page

    write_trend_page(root)  # index.html: trend.md's tables, trend.png, each night's report
    return text
