"""What ``calibrate`` reports per guidance setting, from the records of its runs: each
guided arm's pairs against the shared unguided twins (:func:`prigo_harness.report.paired.paired_cells`),
success with its 95% Wilson interval, the paired difference with the exact McNemar p,
the guidance loss before -> after an update, the share of updates that raised it (and
that the step rule shrank or rejected, where the records count them), the mean entropy
of the soft distribution of the executed chunks, and the mean change guidance made to
the first executed chunk (its nopg twin starts from the same state and noise); the
Markdown table and the gain-vs-eta plots.

Example:
    >>> key = {"suite": "libero_goal", "task": 0, "seed": 0, "policy": "fp", "chain": None, "taxonomy": "full"}
    >>> nopg = [{**key, "init_state": i, "arm": "nopg", "success": i == 0, "first_chunk": [[0.0, 0.0]]} for i in (0, 1)]
    >>> pg = [{**key, "init_state": i, "arm": "pg", "success": True, "first_chunk": [[0.3, 0.4]]} for i in (0, 1)]
    >>> s = summarize(nopg + pg, "pg")
    >>> (s.pairs, s.success, s.nopg_success, s.won, s.lost, s.gain, s.first_chunk_delta)
    (2, 2, 1, 1, 0, 0.5, 0.5)
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from .._core import mcnemar_exact, wilson_interval
from ..report.paired import paired_cells
from ..run.guidance_profile import update_guidance_profile, write_guidance_profile
from ..vocabulary import guidance_kind
from ..run.records import write_json_atomic

Record = Dict[str, Any]


@dataclass
class ArmSummary:
    """One guided arm of one setting over its calibration pairs (error pairs left out)."""

    arm: str
    pairs: int
    success: int
    nopg_success: int
    won: int
    lost: int
    errors: int
    loss_before: Optional[float] = None
    loss_after: Optional[float] = None
    guided_steps: int = 0
    loss_rises: int = 0
    steps_shrunk: Optional[int] = None
    steps_rejected: Optional[int] = None
    step_len: Optional[float] = None
    """Mean length of a guided update: the largest move of one action (physical units)."""
    soft_entropy: Optional[float] = None
    first_chunk_delta: Optional[float] = None
    """Mean over pairs of the mean Euclidean distance, per executed step of the first
    chunk, between the guided and the unguided action (action units)."""

    @property
    def gain(self) -> float:
        """Mean paired difference of success (guided - nopg); 0 without pairs."""
        return (self.won - self.lost) / self.pairs if self.pairs else 0.0

    @property
    def p(self) -> float:
        return float(mcnemar_exact(self.won, self.lost))

    @property
    def wilson(self) -> Tuple[float, float]:
        return tuple(wilson_interval(self.success, self.pairs)) if self.pairs else (float("nan"), float("nan"))

    def as_dict(self) -> Dict[str, Any]:
        out = asdict(self)
        out.update(gain=self.gain, p=self.p, wilson=list(self.wilson))
        return out


def _mean(values: Sequence[float]) -> Optional[float]:
    return float(np.mean(values)) if values else None


def _total(records: Sequence[Record], name: str) -> Optional[int]:
    have = [int(r[name]) for r in records if name in r]
    return sum(have) if have else None


def _chunk_delta(a: Record, b: Record) -> Optional[float]:
    if "first_chunk" not in a or "first_chunk" not in b:
        return None
    x, y = np.asarray(a["first_chunk"], dtype=float), np.asarray(b["first_chunk"], dtype=float)
    n = min(len(x), len(y))
    return float(np.mean(np.linalg.norm(x[:n] - y[:n], axis=-1))) if n else None


def summarize(records: Sequence[Record], arm: str) -> ArmSummary:
    """``arm``'s pairs in ``records`` (its episodes and their nopg twins), every suite and
    policy in them together."""
    pairs = [p for c in paired_cells(list(records)) if c.arm == arm for p in c.pairs]
    good = [p for p in pairs if p.verdict != "error"]
    guided = [p.guided for p in good]
    deltas = [d for d in (_chunk_delta(p.guided, p.nopg) for p in good) if d is not None]
    return ArmSummary(
        arm=arm, pairs=len(good),
        success=sum(int(bool(p.guided.get("success"))) for p in good),
        nopg_success=sum(int(bool(p.nopg.get("success"))) for p in good),
        won=sum(p.verdict == "won" for p in good), lost=sum(p.verdict == "lost" for p in good),
        errors=len(pairs) - len(good),
        loss_before=_mean([r["loss_before"] for r in guided if "loss_before" in r]),
        loss_after=_mean([r["loss_after"] for r in guided if "loss_after" in r]),
        guided_steps=_total(guided, "guided_steps") or 0, loss_rises=_total(guided, "loss_rises") or 0,
        steps_shrunk=_total(guided, "steps_shrunk"), steps_rejected=_total(guided, "steps_rejected"),
        step_len=_mean([r["step_len"] for r in guided if "step_len" in r]),
        soft_entropy=_mean([r["soft_entropy"] for r in guided if "soft_entropy" in r]),
        first_chunk_delta=_mean(deltas),
    )


# ------------------------------------------------------------------ Markdown
def _share(k: Optional[int], n: int) -> str:
    return "-" if k is None or not n else f"{100 * k / n:.1f}%"


def _num(v: Optional[float], fmt: str = "{:.3g}") -> str:
    return "-" if v is None else fmt.format(v)


HEADER = ("| rung | setting | arm | n | success % [95% Wilson] | nopg % | gain (pp) | won / lost | McNemar p "
          "| loss before -> after | rises | shrunk | rejected | step | soft entropy (nats) | first-chunk Δa |")


def table_row(rung: int, label: str, s: ArmSummary) -> str:
    lo, hi = s.wilson
    succ = f"{100 * s.success / s.pairs:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]" if s.pairs else "-"
    nopg = f"{100 * s.nopg_success / s.pairs:.1f}" if s.pairs else "-"
    loss = f"{_num(s.loss_before)} -> {_num(s.loss_after)}" if s.loss_before is not None else "-"
    return (f"| {rung} | {label} | {s.arm} | {s.pairs} | {succ} | {nopg} | {100 * s.gain:+.1f} | {s.won} / {s.lost} "
            f"| {s.p:.3g} | {loss} | {_share(s.loss_rises, s.guided_steps)} | {_share(s.steps_shrunk, s.guided_steps)} "
            f"| {_share(s.steps_rejected, s.guided_steps)} | {_num(s.step_len)} | {_num(s.soft_entropy)} | {_num(s.first_chunk_delta, '{:.4f}')} |")


# ------------------------------------------------------------------ plots
def plot_gain_vs_eta(rows: List[Dict[str, Any]], policy: str, path: Path) -> bool:
    """Per policy: paired gain (pp) vs eta on a log axis, one panel per (scores,
    temperature), one line per combination of the other swept keys; pg solid, oracle
    dashed. Each point is the setting's gain on the first rung's init states, which every
    setting ran (so the points compare like with like). False when eta was not swept."""
    mine = [r for r in rows if r["policy"] == policy and "eta" in r["values"] and r.get("rung0")]
    if len({r["values"]["eta"] for r in mine}) < 2:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def panel_key(r: Dict[str, Any]) -> Tuple[str, str]:
        v = r["values"]
        return (str(v.get("scores", r["guidance"]["scores"])), f"{v.get('temperature', r['guidance']['temperature']):g}")

    panels = sorted({panel_key(r) for r in mine})
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4), squeeze=False, sharey=True)
    for ax, pk in zip(axes[0], panels):
        lines: Dict[str, List[Dict[str, Any]]] = {}
        for r in mine:
            if panel_key(r) == pk:
                rest = " ".join(f"{k}={v}" for k, v in r["values"].items() if k not in ("scores", "temperature", "eta"))
                lines.setdefault(rest, []).append(r)
        for j, (rest, pts) in enumerate(sorted(lines.items())):
            pts.sort(key=lambda r: r["values"]["eta"])
            color = f"C{j % 10}"
            for arm, style in (("pg", "-o"), ("oracle", "--s")):
                ys = [100 * r["rung0"][arm]["gain"] for r in pts if arm in r["rung0"]]
                if ys:
                    xs = [r["values"]["eta"] for r in pts if arm in r["rung0"]]
                    ax.plot(xs, ys, style, color=color, ms=3, lw=1, label=f"{arm} {rest}".strip())
        ax.axhline(0, color="k", lw=0.6)
        ax.set_xscale("log")
        etas = sorted({r["values"]["eta"] for r in mine})
        ax.set_xticks(etas, [f"{e:g}" for e in etas])
        ax.minorticks_off()
        ax.set_xlabel("eta")
        ax.set_title(f"{policy}: {pk[0]} scores, T {pk[1]}", fontsize=9)
    axes[0][0].set_ylabel("paired gain vs nopg (pp)")
    axes[0][-1].legend(fontsize=5, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


# ------------------------------------------------------------------ the whole report
def write_calibration(cal: Any, command: str, wall_s: float) -> Path:
    """Writes a finished :class:`~prigo_harness.calibration.calibrate.Calibration`'s
    ``calibration.md`` / ``.json``, gain-vs-eta plots and ``profile.toml`` (its path)."""
    rows, lines = [], []
    for p in cal.base.policies:
        lines += ["", f"## {guidance_kind(p, cal.base.dp_sampler)}", "", HEADER, "|" + "---|" * (HEADER.count("|") - 1)]
        ran = sorted((s for s in cal.settings if (p, s.slug) in cal.reached), key=lambda s: (-cal.reached[(p, s.slug)], cal.rank_key(p, s)))
        for s in ran:
            row = {"policy": p, "setting": s.slug, "values": s.values, "guidance": dataclasses.asdict(s.guidance),
                   "rung": cal.reached[(p, s.slug)], "arms": {}, "rung0": cal.rung0.get((p, s.slug))}
            for a in cal.arms:
                summary = summarize(cal.records_of(p, s), a)
                row["arms"][a] = summary.as_dict()
                lines.append(table_row(row["rung"], f"`{s.slug}` {s.label}", summary))
            rows.append(row)
    # The profile's tables are the policy kinds' (dp sampled by DDPM: dp_ddpm).
    chosen = {guidance_kind(p, cal.base.dp_sampler): cal.chosen(p) for p in cal.base.policies}
    profile = cal.out / "profile.toml"
    tables = {k: dataclasses.asdict(s.guidance) for k, s in chosen.items() if s is not None}
    comments = [f"Guidance profile written by: {command}", f"Rule: {cal.rule()}",
                *(f"{k}: {s.slug} {s.label}" for k, s in chosen.items() if s is not None)]
    write_guidance_profile(profile, tables, comments)
    if cal.update_profile is not None:
        update_guidance_profile(cal.update_profile, tables, comments)
    every = cal.nopg + [r for recs in cal.guided.values() for r in recs]
    episodes, episode_s = len(every), sum(float(r.get("wall_s", 0.0)) for r in every)
    plots = [p for p in cal.base.policies if plot_gain_vs_eta(rows, p, cal.out / f"gain_vs_eta_{p}.png")]
    head = [
        "# Guidance calibration", "", "```bash", command, "```", "",
        f"Suites {', '.join(cal.base.suites)}, tasks {cal.base.tasks}, calibration init states "
        f"{cal.first}..{cal.first + cal.n_states - 1}, seeds {list(cal.base.seeds)}, arms nopg + {', '.join(cal.arms)}, "
        f"{len(cal.settings)} settings in the grid, {len(cal.entered)} entered; {len(cal.parts)} runs of "
        f"{episodes} episodes ({episode_s / 60:.1f} episode-minutes: the sum of the records' wall_s), this sitting "
        f"{wall_s / 60:.1f} min wall with {cal.rt.workers} worker(s).", "",
        f"Rule: {cal.rule()}.", "" if cal.stopped is None else f"\nStopped early: {cal.stopped}.\n",
        "Chosen (written to `profile.toml`, for `run --guidance-profile`" + (
            "" if cal.update_profile is None else f", and into `{cal.update_profile}`") + "):", "",
        *(f"- **{p}**: " + (f"`{s.slug}` {s.label}" if s else "none (no setting ran)") for p, s in chosen.items()), "",
        "Columns: gain = mean paired difference of success to the nopg twins (McNemar p from the won / lost "
        "pairs); loss = the guidance loss at the clean estimate, mean per guided update, before -> after; rises / "
        "shrunk / rejected = share of guided updates that raised the loss / that the step rule shrank / rejected; "
        "step = mean largest move of one action per update (physical units); soft entropy of the executed chunks; first-chunk Δa = mean Euclidean distance per executed step between the first "
        "chunk and its nopg twin's (same state and noise), action units. '-': the records do not carry the field.",
        *(f"\n![gain vs eta, {p}](gain_vs_eta_{p}.png)" for p in plots),
    ]
    (cal.out / "calibration.md").write_text("\n".join(head + lines) + "\n")
    write_json_atomic(cal.out / "calibration.json", {
        "command": command, "rule": cal.rule(), "rungs": cal.rungs, "first_init_state": cal.first,
        "budget_min": cal.budget_min, "stopped": cal.stopped, "wall_s": round(wall_s, 1), "episodes": episodes,
        "episode_s": round(episode_s, 1), "parts": cal.parts,
        "grid_size": len(cal.settings), "entered": [s.slug for s in cal.entered],
        "chosen": {p: (s.slug if s else None) for p, s in chosen.items()}, "rows": rows,
    })
    return profile


__all__ = ["ArmSummary", "summarize", "HEADER", "table_row", "plot_gain_vs_eta", "write_calibration"]
