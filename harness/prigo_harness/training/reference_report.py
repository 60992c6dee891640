"""``build-reference``'s report: ``results/reference.md`` from the suites' rows, the PANets'
held-out confusion tables, and the label histograms the rows carry."""

from __future__ import annotations

import argparse
import csv
from pathlib import Path
from typing import Any, Optional

import numpy as np

from ..suite_kinds import kind_of
from ..vocabulary import CHAIN_LENGTH, TAXONOMIES
from .curves import HELD_OUT_TRAINING
from .policy_build import Recipe
from .train import KINDS, DemoArrays


#: The paper's Fig. 3 labels of the full taxonomy.
FIG3 = ["Idle", "Grasp", "Rel.", "Push", "Pull", "Rot.", "Push+Rot.", "Pull+Rot."]
#: The paper's label distribution on LIBERO (supplement), % of steps per class of FIG3.
PAPER_HISTOGRAM = (16.0, 6.3, 5.2, 8.5, 13.6, 13.9, 19.0, 17.5)


def label_histogram(d: DemoArrays) -> list[float]:
    """% of the episodes' steps per full-taxonomy class, labelled as the PANets learn them
    (Eq. 2 of ``d.label_actions``, episode by episode, before the event window)."""
    from ..method import ActionLayout, hard_labels

    trans, rot, grip = d.thresholds
    layout = ActionLayout.preset(d.layout)  # Meta-World's 4-D actions, LIBERO's 7-D
    counts = np.zeros(len(FIG3))
    for start, end in zip([0, *d.episode_ends[:-1]], d.episode_ends):
        labels = hard_labels(d.label_actions[start:end], trans=trans, rot=rot, grip=grip, layout=layout)
        counts += np.bincount(labels, minlength=len(FIG3))
    return (100.0 * counts / max(counts.sum(), 1.0)).tolist()


def confusion_tables(suite: str, ev: dict[str, Any], out: Path, ceiling: Optional[float] = None,
                     labels_from: str = "intended") -> None:
    """Writes the held-out confusion matrix (rows true, % of the row) as CSV and Markdown."""
    out.mkdir(parents=True, exist_ok=True)
    m = np.asarray(ev["confusion"], dtype=float)
    pct = 100.0 * m / np.maximum(m.sum(1, keepdims=True), 1.0)
    names = FIG3 if len(ev["class_names"]) == 8 else ev["class_names"]
    with open(out / f"{suite}_confusion.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["true \\ predicted"] + names + ["n"])
        for name, row, n in zip(names, pct, m.sum(1)):
            w.writerow([name] + [f"{v:.1f}" for v in row] + [int(n)])
    lines = [f"# PANet ({suite}, full taxonomy): held-out confusion matrix", "",
             f"Held-out accuracy {100 * ev['accuracy']:.1f}% on {ev['n']} steps of held-out episodes "
             f"(train {100 * ev['train_accuracy']:.1f}%); labels from the expert's {labels_from} actions. "
             "Rows: true primitive; columns: predicted; % of the row.", "",
             "| true \\ pred | " + " | ".join(names) + " | n |", "|---" * (len(names) + 2) + "|"]
    for name, row, n in zip(names, pct, m.sum(1)):
        lines.append(f"| {name} | " + " | ".join(f"{v:.1f}" for v in row) + f" | {int(n)} |")
    lines += ["", f"Errors: {ev['errors']}; of them {ev['ambiguous_errors']} swap push and pull on a move whose forward "
              f"component is below 20% of its translation norm (Eq. 2 decides these by the sign of a near-zero x1). "
              f"Accuracy with those forgiven: {100 * ev['accuracy_ambiguity_forgiven']:.1f}%.", ""]
    if ceiling is not None:
        lines += [f"The demos' own action noise caps any predictor of these labels at about {100 * ceiling:.1f}% "
                  "(estimated by `prigo_harness.training.label_noise`; PANet reaches "
                  f"{100 * ev['accuracy'] / ceiling:.0f}% of it).", ""]
    (out / f"{suite}_confusion.md").write_text("\n".join(lines))


def suite_cpu(row: dict[str, Any]) -> str:
    """A suite's CPU time in the report; a row of a build before 2026-12-24 recorded its main
    process alone (``cpu_s``), without the trainings and rollouts it ran in workers.

    >>> suite_cpu({"suite": "chains", "cpu_s_with_workers": 9000.0}), suite_cpu({"suite": "chains", "cpu_s": 1800.0})
    ('chains 2.50 h', 'chains 0.50 h (main process only: built before workers were counted)')
    >>> suite_cpu({"suite": "chains"})
    'chains -'
    >>> suite_cpu({"suite": "libero_goal", "cpu_s_with_workers": 3600.0, "cpu_s_panets": 360.0})
    'libero_goal 1.00 h (+ 0.10 h in the invocation that rebuilt its PANets, the policies kept)'
    """
    panets = f" (+ {row['cpu_s_panets'] / 3600:.2f} h in the invocation that rebuilt its PANets, the policies kept)" if "cpu_s_panets" in row else ""
    if "cpu_s_with_workers" in row:
        return f"{row['suite']} {row['cpu_s_with_workers'] / 3600:.2f} h{panets}"
    if "cpu_s" in row:
        return f"{row['suite']} {row['cpu_s'] / 3600:.2f} h (main process only: built before workers were counted){panets}"
    return f"{row['suite']} -{panets}"


def recorded_work(row: dict[str, Any]) -> dict[str, float]:
    """What a suite's build from nothing costs, summed from its records over every round it
    ran, however many invocations the build took (the per-invocation CPU time above counts
    only the last): its policy trainings (one core each, their own seconds), the selection
    rollouts of their snapshots (each checkpoint's wall seconds times the recipe's workers)
    and the PANet trainings, in CPU-hours. A lower bound: the demos, DAgger and oracle-arm
    rollouts, the fresh-seed rescoring and the evaluation run record no time.

    >>> row = {"recipe": {"jobs": 2}, "dp": {"rounds": [{"training": {"seconds": 3600}, "curve": [{"seconds": "900.0"}]}]},
    ...        "fp": {"rounds": [{"training": {"seconds": 1800}, "curve": []}]}, "panet_full": {"seconds": 360}}
    >>> recorded_work(row)
    {'trainings': 2, 'training_h': 1.5, 'selection_h': 0.5, 'panet_h': 0.1}
    """
    jobs = (row.get("recipe") or {}).get("jobs", 1)
    rounds = [rd for name in KINDS.values() for rd in (row.get(name) or {}).get("rounds") or []]
    return {"trainings": len(rounds), "training_h": sum(rd["training"].get("seconds", 0) for rd in rounds) / 3600,
            "selection_h": jobs * sum(float(c.get("seconds") or 0) for rd in rounds for c in rd.get("curve", [])) / 3600,
            "panet_h": sum(float(row[f"panet_{t}"].get("seconds", 0)) for t in TAXONOMIES if f"panet_{t}" in row) / 3600}


def recorded_work_lines(rows: list[dict[str, Any]]) -> list[str]:
    """The table of :func:`recorded_work` per suite, with the sum: what the whole build costs."""
    lines = ["## What the whole build costs, from its records", "",
             "Summed over every round each suite's build ran, whichever invocation ran it (the CPU time above counts only "
             "the invocation that ran last). A lower bound: demo, DAgger and oracle-arm rollouts, fresh-seed rescoring and the "
             "evaluation run record no time.", "",
             "| suite | policy trainings | training (CPU-h) | selection rollouts (CPU-h) | PANets (CPU-h) | recorded (CPU-h) |",
             "|---|---|---|---|---|---|"]
    works = [(r["suite"], recorded_work(r)) for r in rows]
    for suite, w in works + [("all", {k: sum(x[k] for _, x in works) for k in ("trainings", "training_h", "selection_h", "panet_h")})]:
        lines.append(f"| {suite} | {w['trainings']} | {w['training_h']:.2f} | {w['selection_h']:.2f} | {w['panet_h']:.2f} | "
                     f"{w['training_h'] + w['selection_h'] + w['panet_h']:.2f} |")
    return lines


def _pct(x: Optional[float]) -> str:
    return "-" if x is None else f"{100 * x:.1f}%"


def _selected(sel: dict[str, Any], chains: bool) -> str:
    """A selection's success: the chains' average length over whole chains, or, for the
    first chains build, its success on subtasks alone from the initial scene; with the
    fresh seeds that compared the rounds (``--round-seeds``) beside it.

    >>> _selected({"success": 0.572, "inits": "chains 1000-1049", "fresh": {"seeds": [1, 2, 3], "success": 0.636}}, True)
    'avg. length 2.86 (3.18 at 3 fresh seeds)'
    >>> _selected({"success": 0.8}, False), _selected({"success": 0.8, "fresh": {"seeds": [1], "success": 0.75}}, False)
    ('80.0%', '80.0% (75.0% at 1 fresh seed)')
    """
    fresh = sel.get("fresh")
    if not chains or sel.get("success") is None:
        text, again = _pct(sel.get("success")), fresh and _pct(fresh["success"])
    elif str(sel.get("inits", "")).startswith("chains"):
        text, again = f"avg. length {CHAIN_LENGTH * sel['success']:.2f}", fresh and f"{CHAIN_LENGTH * fresh['success']:.2f}"
    else:
        return f"{_pct(sel['success'])} of subtasks alone"
    return text + (f" ({again} at {len(fresh['seeds'])} fresh seed{'s' if len(fresh['seeds']) != 1 else ''})" if fresh else "")


def _expert(value: Optional[float], chains: bool) -> str:
    return f"avg. length {value:.2f}" if chains and value is not None else _pct(value)


def policy_lines(rows: list[dict[str, Any]]) -> list[str]:
    lines = ["## Policies", "",
             "| suite | policy | params | demos / task | actions | DAgger rounds run (of) | steps (selected) | training time (s) | "
             "calibration success | evaluation success (n) | expert (same states) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        for kind, name in KINDS.items():
            t = r[name]
            # The installed checkpoint: the best round's (builds before that was recorded: the last).
            shipped = t.get("shipped") or {"round": len(t.get("rounds") or [None]) - 1,
                                           "selection": ((t.get("rounds") or [{}])[-1]).get("selection")}
            sel = shipped.get("selection") or {}
            ev = r.get("evaluation", {}).get(name)
            chains = kind_of(r["suite"]).chained
            ev_text = "not evaluated" if ev is None else (f"avg. length {ev['value']:.2f} ({ev['n']} chains)" if chains
                                                          else f"{100 * ev['value']:.1f}% ({ev['n']})")
            recipe = r.get("recipe") or {}
            # round 0 is the demos alone; a wider last training (``down_dims``) is no DAgger round
            rounds = len([rd for rd in t.get("rounds") or [None] if not (rd and "down_dims" in rd)]) - 1
            # the recipe's steps for this kind (a selected snapshot records its own step as its steps)
            steps = Recipe.from_record(recipe).steps_for(kind) if recipe else t["steps"]
            allowed = Recipe.from_record(recipe).rounds_for(kind) if recipe else 0
            widths = f" at widths {tuple(shipped['down_dims'])}" if shipped.get("down_dims") else ""
            of_round = f", round {shipped['round']}{widths}" if rounds or widths else ""
            lines.append(f"| {r['suite']} | {name} | {t['n_params']:,} | {recipe.get('episodes', '-')} | {recipe.get('actions_from', 'executed')} | "
                         f"{rounds} ({allowed}) | {steps:,} ({sel.get('step', '-')}{of_round}) | {t['seconds']:.0f} | "
                         f"{_selected(sel, chains)} | {ev_text} | {_expert(r.get('expert_success'), chains)} |")
    return lines


def panet_data_text(dm: dict[str, Any]) -> str:
    """What a suite's PANets learned, from its row's ``demos`` record (rows of earlier builds
    lack the oracle-arm fields: demos and DAgger rounds)."""
    n = dm.get("panet_dagger_episodes")
    oracle = f"{n} oracle-arm episode{'s' if n != 1 else ''} / task / policy" if dm.get("panet_dagger_files") else ""
    if oracle and dm.get("panet_data") == "oracle":
        return oracle
    k = dm.get("dagger_files")
    demos = "demos" + (f" + {k} DAgger file{'s' if k != 1 else ''}" if k else "")
    return f"{demos} + {oracle}" if oracle else demos


def report(rows: list[dict[str, Any]], a: argparse.Namespace, total: float, cpu: float) -> str:
    lines = ["# Reference checkpoints", "",
             f"Built by `python -m prigo_harness build-reference` on this machine (this invocation {total / 60:.1f} min wall, "
             f"{cpu / 3600:.2f} CPU-hours{', reusing finished checkpoints' if a.reuse else ''}"
             f"{', the policies kept as they were' if a.keep_policies else ''}). Demos and DAgger episodes start from training "
             "init states (1000 on); checkpoints are selected by unguided rollouts on the calibration states (50-59; "
             f"Meta-World, whose 50 variations are all evaluation states: held-out training states {HELD_OUT_TRAINING}-"
             f"{HELD_OUT_TRAINING + 9}); the evaluation column is `run --arms nopg` on "
             + (f"init states 0-{a.eval_states - 1} (chains: chains 0-{a.eval_chains - 1}; " if a.eval_states and a.eval_chains else
                "the evaluation states (this invocation measured none of some suites: their figures are those of the build that "
                "measured them; ")
             + "report only: nothing is selected on it). "
             f"PANets {a.panet_steps} steps at lr {a.panet_lr}, seed {a.seed}; what each suite's learned in the PANet table "
             "(oracle-arm episodes: `panet-dagger`, the installed policies guided by the oracle, each step labelled with "
             "the oracle's look-ahead).",
             "", *policy_lines(rows)]
    lines += ["", "## PANet (held-out episodes)", "",
              "Event window: the steps around each grasp / release that the PANets label with it (0: Eq. 2 as it is, "
              "as the oracle labels).", "",
              "| suite | taxonomy | learned from | event window | params | time (s) | loss first -> last | held-out acc. | "
              "noise ceiling (est.) | ambiguity-forgiven acc. | train acc. |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        dm = r.get("demos", {})
        for tax in TAXONOMIES:
            t = r[f"panet_{tax}"]
            ev = t["eval"]
            ceiling = "n/a (noise-free labels)" if t["noise_ceiling"] is None else f"{100 * t['noise_ceiling']:.1f}%"
            lines.append(f"| {r['suite']} | {tax} | {panet_data_text(dm)} | {dm.get('event_window', '-')} | "
                         f"{t['n_params']:,} | {t['seconds']:.0f} | {t['losses'][0]['loss']:.4f} -> "
                         f"{t['losses'][-1]['loss']:.4f} | {100 * ev['accuracy']:.1f}% | {ceiling} | "
                         f"{100 * ev['accuracy_ambiguity_forgiven']:.1f}% | {100 * ev['train_accuracy']:.1f}% |")
    lines += ["", "## The labels the PANets learn (full taxonomy, % of steps, before the event window)", "",
              "| suite | PANet episodes | labels from | " + " | ".join(FIG3) + " |", "|---" * (len(FIG3) + 3) + "|",
              "| paper (LIBERO) | - | executed | " + " | ".join(f"{v:.1f}" for v in PAPER_HISTOGRAM) + " |"]
    for r in (r for r in rows if "label_histogram" in r["demos"]):  # rows of earlier builds may lack it
        dm = r["demos"]
        lines.append(f"| {r['suite']} | {dm['panet_episodes']} | {dm['labels_from']} | "
                     + " | ".join(f"{v:.1f}" for v in dm["label_histogram"]) + " |")
    lines += ["", "Per suite CPU time of the build, its worker processes included: " + ", ".join(suite_cpu(r) for r in rows), "",
              *recorded_work_lines(rows), ""]
    return "\n".join(lines)
