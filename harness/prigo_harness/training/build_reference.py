"""``build-reference``: rebuilds every shipped checkpoint from scratch, deterministically.

For each suite: scripted demos (``demos.py``, skipped when the file already holds enough
episodes) -> DP and FP policies -> PANet for each taxonomy, into
``checkpoints/<suite>/{dp,fp,panet_full,panet_no_push_pull,panet_no_hybrid}``; then the
held-out PANet confusion matrices (``results/panet/<suite>_confusion.{csv,md}``, rows
true, percentages, the paper's Fig. 3 layout), optionally the unguided success of both
policies on held-out nominal init states, and ``results/reference.md`` with times,
losses and accuracies. Same seeds, same demos -> same weights.

Example (the whole pipeline on one task's demos, one training step per model, ~20 s):
    >>> import contextlib, io, tempfile
    >>> from pathlib import Path
    >>> from prigo_harness.training import demos
    >>> from prigo_harness.training.build_reference import main
    >>> tmp = Path(tempfile.mkdtemp())
    >>> demos.main(["--suite", "libero_goal", "--tasks", "press_the_button", "--episodes", "5",
    ...             "--out", str(tmp / "demos"), "--no-progress"])
    0
    >>> with contextlib.redirect_stdout(io.StringIO()):  # the report, with this run's times
    ...     status = main(["--suites", "libero_goal", "--skip-demos", "--demos", str(tmp / "demos"),
    ...                    "--policy-steps", "1", "--panet-steps", "1", "--out", str(tmp / "ck"),
    ...                    "--results", str(tmp / "res"), "--no-progress"])
    >>> status
    0
    >>> sorted(p.stem for p in (tmp / "ck" / "libero_goal").glob("*.safetensors"))
    ['dp', 'fp', 'panet_full', 'panet_no_hybrid', 'panet_no_push_pull']
    >>> (tmp / "res" / "reference.md").read_text().splitlines()[0]
    '# Reference checkpoints'

PANets only, on more demos than the policies, the policies kept as they are:
    >>> with contextlib.redirect_stdout(io.StringIO()):
    ...     status = main(["--suites", "libero_goal", "--skip-demos", "--demos", str(tmp / "demos"),
    ...                    "--episodes", "2", "--panet-episodes", "5", "--keep-policies", "--event-window", "2",
    ...                    "--panet-steps", "1", "--out", str(tmp / "ck"), "--results", str(tmp / "res"), "--no-progress"])
    >>> meta(load_policy(tmp / "ck" / "libero_goal" / "fp.json"))["training"]["n_episodes"]
    5
    >>> meta(load_panet(tmp / "ck" / "libero_goal" / "panet_full.json"))["training"]["n_episodes"]
    5
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from .. import _core
from ..errors import PriGoError
from ..policies.checkpoints import CHECKPOINTS, load_panet, load_policy, meta
from ..vocabulary import CHAIN_SUITE, SUITES, TAXONOMIES
from .label_noise import noise_ceiling
from .train import (KINDS, PANET_EPISODES, PANET_EVENT_WINDOW, PANET_LR, PANET_STEPS, POLICY_STEPS, DemoArrays, read_demos, train_panet,
                    train_policy)

#: The paper's Fig. 3 labels of the full taxonomy.
FIG3 = ["Idle", "Grasp", "Rel.", "Push", "Pull", "Rot.", "Push+Rot.", "Pull+Rot."]
#: The paper's label distribution on LIBERO (supplement), % of steps per class of FIG3.
PAPER_HISTOGRAM = (16.0, 6.3, 5.2, 8.5, 13.6, 13.9, 19.0, 17.5)


def label_histogram(d: DemoArrays) -> list[float]:
    """% of the demos' steps per full-taxonomy class, labelled as the PANets learn them
    (Eq. 2 of ``d.label_actions``, episode by episode)."""
    from ..core import hard_labels

    trans, rot, grip = d.thresholds
    counts = np.zeros(len(FIG3))
    for start, end in zip([0, *d.episode_ends[:-1]], d.episode_ends):
        labels = hard_labels(d.label_actions[start:end], trans=trans, rot=rot, grip=grip)
        counts += np.bincount(labels, minlength=len(FIG3))
    return (100.0 * counts / max(counts.sum(), 1.0)).tolist()


def demo_count(path: Path, suite: str) -> int:
    """Demos per task in a demo file (its least covered task), or chains in a chain file."""
    import h5py

    with h5py.File(path, "r") as f:
        groups = [f["data"][k] for k in f["data"] if k.startswith("demo_")]
        if suite == CHAIN_SUITE:
            return len({int(g.attrs["chain"]) for g in groups})
        counts: dict[str, int] = {}
        for g in groups:
            counts[str(g.attrs["task"])] = counts.get(str(g.attrs["task"]), 0) + 1
    from ..envs.spec import load_suite

    return min(counts.values()) if len(counts) == len(load_suite(suite).tasks) else 0


def ensure_demos(suite: str, demos: Path, episodes: int, seed: int) -> Path:
    """``demos/<suite>.hdf5`` with at least ``episodes`` demos per task (for the chains:
    ``episodes`` chains, cut into subtask segments), written if not."""
    path = demos / f"{suite}.hdf5"
    if path.is_file():
        if demo_count(path, suite) >= episodes:
            return path
        path.unlink()
    from .demos import main as write_demos

    write_demos(["--suite", suite, "--episodes", str(episodes), "--out", str(demos), "--seed", str(seed)])
    return path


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


def task_env(suite: str, task: int) -> Any:
    """The env of one task; for the chains suite, one subtask alone on the chain scene
    (:func:`prigo_harness.envs.make` builds whole chains only)."""
    from .. import envs

    if suite == CHAIN_SUITE:
        from ..envs.gym_env import SuiteEnv

        return SuiteEnv(suite, task)
    return envs.make(suite, task)


def unguided_success(policy: Any, suite: str, inits: Sequence[int], seed: int = 0) -> dict[str, float]:
    """Success rate per task of ``policy`` (unguided, through the harness's wrapper with
    its default sampler: DDIM-10 / Euler-10) on the given nominal init states."""
    from ..envs.spec import load_suite
    from ..policies.native import NativeChunkPolicy
    from ..policies.wrapper import PrimitiveGuidanceWrapper
    from ..rollout import rollout

    out = {}
    for task in load_suite(suite).tasks:
        w = PrimitiveGuidanceWrapper(task_env(suite, task.index), NativeChunkPolicy(policy), n_action_steps=policy.n_action_steps)
        wins = sum(rollout(w, seed=seed + i, init_state=i).success for i in inits)
        w.close()
        out[task.name] = wins / max(len(inits), 1)
    return out


def reusable(path: Path, load: Any, data_hash: str, steps: int, lr: Optional[float], seed: int) -> Optional[Any]:
    """The checkpoint at ``path`` if it was trained on exactly these demos with these
    settings (``--reuse``: a build interrupted or run lane by lane resumes), else None."""
    try:
        model = load(path.with_suffix(".json"))
    except PriGoError:
        return None
    m = meta(model)
    t = m["training"]
    same = m["data_hash"] == data_hash and t["steps"] == steps and t["seed"] == seed and (lr is None or t["lr"] == lr)
    return model if same else None


def build_suite(suite: str, a: argparse.Namespace) -> dict[str, Any]:
    row: dict[str, Any] = {"suite": suite}
    chains = suite == CHAIN_SUITE
    panet_episodes = a.panet_episodes
    n = a.chain_demos if chains else max(a.episodes, panet_episodes)
    path = ensure_demos(suite, a.demos, n, a.seed) if not a.skip_demos else a.demos / f"{suite}.hdf5"
    d: DemoArrays = read_demos(path, None if chains else a.episodes)
    # PANets may learn from more demos than the policies (a classifier needs more states).
    dp = d if chains or panet_episodes == a.episodes else read_demos(path, panet_episodes)
    row["demos"] = {"episodes": len(d.episode_ends), "steps": int(len(d.actions)), "tasks": len(set(d.tasks)),
                    "panet_episodes": len(dp.episode_ends), "labels_from": dp.labels_from,
                    "label_histogram": label_histogram(dp), "event_window": a.event_window}
    out = a.out / suite
    data_hash = _core.demo_hash(d.obs, d.actions, d.episode_ends, d.instructions) if a.reuse else ""
    # PANets learn labels of other actions (the intended ones, by default): their own hash.
    label_hash = _core.demo_hash(dp.obs, dp.label_actions, dp.episode_ends, dp.instructions) if a.reuse else ""
    for kind, name in KINDS.items():
        if a.keep_policies:
            p = load_policy((out / name).with_suffix(".json"))
        else:
            p = reusable(out / name, load_policy, data_hash, a.policy_steps, None, a.seed) if a.reuse else None
        if p is None:
            p = train_policy(d, kind, out / name, steps=a.policy_steps, seed=a.seed, progress=not a.no_progress)
        row[name] = meta(p)["training"]
        if a.eval_inits > 0:
            from ..envs.spec import load_suite

            # The last init states: demos use 0, 1, ...
            n_inits = load_suite(suite).num_init_states
            inits = list(range(n_inits - a.eval_inits, n_inits))
            t0 = time.perf_counter()
            per_task = unguided_success(p, suite, inits, a.seed)
            row[name]["success"] = {"per_task": per_task, "mean": float(np.mean(list(per_task.values()))),
                                    "inits": inits, "seconds": time.perf_counter() - t0}
    for tax in TAXONOMIES:
        p = reusable(out / f"panet_{tax}", load_panet, label_hash, a.panet_steps, a.panet_lr, a.seed) if a.reuse else None
        if p is None:
            p = train_panet(dp, tax, out / f"panet_{tax}", steps=a.panet_steps, lr=a.panet_lr, seed=a.seed,
                            event_window=a.event_window, progress=not a.no_progress)
        row[f"panet_{tax}"] = meta(p)["training"]
        # Labels of the intended actions carry no noise: the ceiling is for executed ones.
        row[f"panet_{tax}"]["noise_ceiling"] = noise_ceiling(dp, tax) if dp.labels_from == "executed" else None
        if tax == "full":
            confusion_tables(suite, row["panet_full"]["eval"], a.results / "panet", row["panet_full"]["noise_ceiling"],
                             dp.labels_from)
    return row


def report(rows: list[dict[str, Any]], a: argparse.Namespace, total: float) -> str:
    trained = sum(r[n]["seconds"] for r in rows for n in [*KINDS.values(), *(f"panet_{t}" for t in TAXONOMIES)])
    lines = ["# Reference checkpoints", "",
             f"Built by `python -m prigo_harness build-reference` on this machine: {trained / 60:.0f} min of training "
             f"as recorded in the checkpoints (this invocation {total / 60:.1f} min{', reusing them' if a.reuse else ''}"
             f"{', the policies kept as they were' if a.keep_policies else ''}) "
             f"(policies {a.policy_steps} steps, PANets {a.panet_steps} steps at lr {a.panet_lr}, seed {a.seed}, "
             f"{a.episodes} demos per task). Losses are the mean of the first and last logging window.", "",
             "## Policies", "", "| suite | policy | params | time (s) | loss first -> last | unguided success |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        for name in KINDS.values():
            t = r[name]
            s = t.get("success")
            succ = f"{100 * s['mean']:.0f}% ({len(s['inits'])} inits x {len(s['per_task'])} tasks)" if s else "not evaluated"
            lines.append(f"| {r['suite']} | {name} | {t['n_params']:,} | {t['seconds']:.0f} | "
                         f"{t['losses'][0]['loss']:.4f} -> {t['losses'][-1]['loss']:.4f} | {succ} |")
    lines += ["", "## PANet (held-out episodes)", "",
              "| suite | taxonomy | params | time (s) | loss first -> last | held-out acc. | noise ceiling (est.) | ambiguity-forgiven acc. | train acc. |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        for tax in TAXONOMIES:
            t = r[f"panet_{tax}"]
            ev = t["eval"]
            ceiling = "n/a (noise-free labels)" if t["noise_ceiling"] is None else f"{100 * t['noise_ceiling']:.1f}%"
            lines.append(f"| {r['suite']} | {tax} | {t['n_params']:,} | {t['seconds']:.0f} | {t['losses'][0]['loss']:.4f} -> "
                         f"{t['losses'][-1]['loss']:.4f} | {100 * ev['accuracy']:.1f}% | {ceiling} | "
                         f"{100 * ev['accuracy_ambiguity_forgiven']:.1f}% | {100 * ev['train_accuracy']:.1f}% |")
    succ = [(r["suite"], n, r[n]["success"]["per_task"]) for r in rows for n in KINDS.values() if r[n].get("success")]
    if succ:
        lines += ["", "## Unguided success per task", ""]
        for suite, name, per_task in succ:
            lines.append(f"- {suite} {name}: " + ", ".join(f"{k} {100 * v:.0f}%" for k, v in per_task.items()))
    lines += ["", "## Labels of the demos (full taxonomy, % of steps)", "",
              "| suite | PANet demos | labels from | " + " | ".join(FIG3) + " |", "|---" * (len(FIG3) + 3) + "|",
              "| paper (LIBERO) | - | executed | " + " | ".join(f"{v:.1f}" for v in PAPER_HISTOGRAM) + " |"]
    for r in (r for r in rows if "label_histogram" in r["demos"]):  # rows of earlier builds may lack it
        dm = r["demos"]
        lines.append(f"| {r['suite']} | {dm['panet_episodes']} | {dm['labels_from']} | "
                     + " | ".join(f"{v:.1f}" for v in dm["label_histogram"]) + " |")
    lines += ["", f"Event window {a.event_window}: the steps around each grasp / release that the PANets label with it.",
              "", "Demos per suite: " + ", ".join(f"{r['suite']} {r['demos']['episodes']} episodes / {r['demos']['steps']} steps"
                                                for r in rows), ""]
    return "\n".join(lines)


def parse_args(argv: Optional[Sequence[str]]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="prigo_harness build-reference", description=__doc__.split("\n\n")[0])
    ap.add_argument("--suites", nargs="*", default=list(SUITES), choices=SUITES)
    ap.add_argument("--episodes", type=int, default=12, help="demos per task")
    ap.add_argument("--chain-demos", type=int, default=60, help="chains cut into subtask demos (chains suite)")
    ap.add_argument("--demos", type=Path, default=Path("demos"))
    ap.add_argument("--skip-demos", action="store_true", help="use the demo files as they are")
    ap.add_argument("--out", type=Path, default=CHECKPOINTS)
    ap.add_argument("--results", type=Path, default=Path("results"))
    ap.add_argument("--policy-steps", type=int, default=POLICY_STEPS)
    ap.add_argument("--panet-steps", type=int, default=PANET_STEPS)
    ap.add_argument("--panet-lr", type=float, default=PANET_LR)
    ap.add_argument("--panet-episodes", type=int, default=PANET_EPISODES, help="demos per task for the PANets")
    ap.add_argument("--event-window", type=int, default=PANET_EVENT_WINDOW,
                    help="steps around each grasp / release labelled with it for the PANets")
    ap.add_argument("--keep-policies", action="store_true",
                    help="keep the policies already in --out (their checkpoints record their own demos) and train PANets only")
    ap.add_argument("--eval-inits", type=int, default=0, help="held-out nominal init states per task for unguided success")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reuse", action="store_true",
                    help="keep checkpoints already trained on the same demos with the same settings")
    ap.add_argument("--no-progress", action="store_true")
    return ap.parse_args(argv)


def merged(rows: list[dict[str, Any]], path: Path) -> list[dict[str, Any]]:
    """``rows`` with the rows of ``path`` (an earlier reference.json) for the suites not
    rebuilt now, in the vocabulary's suite order: a build of some suites keeps the others."""
    try:
        old = json.loads(path.read_text()) if path.is_file() else []
    except json.JSONDecodeError as e:
        raise PriGoError(f"{path} is not JSON ({e}); move it away to rebuild the report from scratch") from e
    by_suite = {r["suite"]: r for r in old if isinstance(r, dict) and "suite" in r}
    by_suite.update({r["suite"]: r for r in rows})
    return sorted(by_suite.values(), key=lambda r: SUITES.index(r["suite"]) if r["suite"] in SUITES else len(SUITES))


def main(argv: Optional[Sequence[str]] = None) -> int:
    a = parse_args(argv)
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    for suite in a.suites:
        rows.append(build_suite(suite, a))
        a.results.mkdir(parents=True, exist_ok=True)
        rows = merged(rows, a.results / "reference.json")
        (a.results / "reference.json").write_text(json.dumps(rows, indent=1))
    text = report(rows, a, time.perf_counter() - t0)
    (a.results / "reference.md").write_text(text)
    print(text)
    return 0
