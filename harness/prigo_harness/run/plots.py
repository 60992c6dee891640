"""Plots of a run folder (matplotlib, PNG into ``<run>/tables``): success rate with 95%
Wilson intervals per suite, policy and arm; and per-episode primitive timelines
(executed hard labels against PANet's prediction).
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any, Dict, List, Optional

from .._core import wilson_interval
from ..vocabulary import arm_label
from .records import RECORDS, read_records

CLASSES = ["idle", "grasp", "release", "push", "pull", "rotation", "push+rot", "pull+rot"]
def plot_success(records: List[Dict[str, Any]], path: Path) -> bool:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: Dict[tuple, List[bool]] = defaultdict(list)
    for r in records:
        if "success" in r and not r.get("error"):
            groups[(r["suite"], r["policy"], arm_label(r["arm"], r["taxonomy"]))].append(bool(r["success"]))
    if not groups:
        return False
    suites = sorted({g[0] for g in groups})
    series = sorted({(g[1], g[2]) for g in groups})
    fig, ax = plt.subplots(figsize=(max(4.8, 1.6 + 1.4 * len(suites)), 3.6))
    width = 0.8 / len(series)
    for j, (policy, arm) in enumerate(series):
        xs, ys, lo, hi = [], [], [], []
        for i, s in enumerate(suites):
            v = groups.get((s, policy, arm))
            if not v:
                continue
            k, n = sum(v), len(v)
            a, b = wilson_interval(k, n)
            xs.append(i + (j - (len(series) - 1) / 2) * width)
            ys.append(100 * k / n)
            # Clamped: at k = 0 or k = n the interval's end equals the rate up to rounding.
            lo.append(max(0.0, 100 * (k / n - a)))
            hi.append(max(0.0, 100 * (b - k / n)))
        ax.bar(xs, ys, width, yerr=[lo, hi], capsize=3, label=f"{policy} {arm}")
    ax.set_xticks(range(len(suites)), [s.replace("libero_", "") for s in suites])
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 100)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title("Success rate, 95% Wilson intervals", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def plot_timelines(records: List[Dict[str, Any]], path: Path, n: int = 4) -> bool:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    chosen = [r for r in records if r.get("timeline", {}).get("panet")][:n]
    if not chosen:
        return False
    fig, axes = plt.subplots(len(chosen), 1, figsize=(9, 1.7 * len(chosen)), squeeze=False)
    for ax, r in zip(axes[:, 0], chosen):
        t = r["timeline"]
        ax.step(range(len(t["labels"])), t["labels"], where="post", label="executed (Eq. 2)")
        ax.step(range(len(t["panet"])), t["panet"], where="post", ls="--", label="PANet argmax")
        ax.set_yticks(range(8), CLASSES, fontsize=6)
        outcome = r.get("success", r.get("completed"))
        ax.set_title(f"{r['suite']} task {r['task']} init {r['init_state']} {r['policy']} pg: {outcome}", fontsize=8)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("step")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def plot_all(run: Path, records_file: Optional[Path] = None) -> None:
    """``run/tables/success.png`` and ``timeline.png`` from the run's records (or those
    of ``records_file``)."""
    records = read_records(records_file or run / RECORDS)
    out = run / "tables"
    out.mkdir(parents=True, exist_ok=True)
    plot_success(records, out / "success.png")
    plot_timelines(records, out / "timeline.png")
