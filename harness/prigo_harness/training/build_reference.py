"""``build-reference``: rebuilds every shipped checkpoint from scratch, deterministically.

For each suite (the paper's five and Meta-World MT10, ``--suites``): scripted demos from
training init states (``demos.py``, skipped when the file already holds enough episodes)
-> DP and FP trained side by side, each checkpoint selected by unguided rollouts of its
snapshots from half its steps on (``--select-from``) on the calibration states, then ``--dagger-rounds`` DAgger rounds (:mod:`.policy_build`) ->
PANet for each taxonomy (LIBERO-style suites: on the installed policies' oracle-arm episodes,
``panet-dagger``; the others: on the demos and every DAgger round's states), into
``checkpoints/<suite>/{dp,fp,panet_full,panet_no_push_pull,panet_no_hybrid}``; then the
held-out PANet confusion matrices (``results/panet/<suite>_confusion.{csv,md}``, rows
true, percentages, the paper's Fig. 3 layout), the unguided success of both policies on
the evaluation states by ``run --arms nopg`` beside the expert's on the same states
(report only), and ``results/reference.md`` (:mod:`.reference_report`) with the recipe,
times, CPU-hours, curves' selections and accuracies. Same seeds, same demos -> same weights; a killed build run
again resumes every training from its last saved step (``--work``).

Example (the whole pipeline on one task's demos, two training steps per policy, one
selection state, one DAgger round of one episode, no evaluation run; ~40 s):
    >>> import contextlib, io, tempfile
    >>> from pathlib import Path
    >>> from prigo_harness.training import demos
    >>> from prigo_harness.training.build_reference import main
    >>> tmp = Path(tempfile.mkdtemp())
    >>> demos.main(["--suite", "libero_goal", "--tasks", "press_the_button", "--episodes", "5",
    ...             "--out", str(tmp / "demos"), "--no-progress"])
    0
    >>> with contextlib.redirect_stdout(io.StringIO()):  # the report, with this run's times
    ...     status = main(["--suites", "libero_goal", "--skip-demos", "--demos", str(tmp / "demos"), "--episodes", "5",
    ...                    "--policy-steps", "2", "--snapshot-every", "1", "--select-states", "1", "--eval-states", "0",
    ...                    "--dagger-rounds", "1", "--dagger-episodes", "1", "--dagger-below", "1",
    ...                    "--panet-steps", "1", "--panet-dagger-episodes", "0", "--out", str(tmp / "ck"),
    ...                    "--work", str(tmp / "work"), "--results", str(tmp / "res"), "--no-progress"])
    >>> status
    0
    >>> sorted(p.stem for p in (tmp / "ck" / "libero_goal").glob("*.safetensors"))
    ['dp', 'fp', 'panet_full', 'panet_no_hybrid', 'panet_no_push_pull']
    >>> sel = meta(load_policy(tmp / "ck" / "libero_goal" / "fp.json"))["info"]["selection"]
    >>> sel["step"] in (1, 2), sel["init_states"], sel["recipe"]["actions_from"]
    (True, '50-50', 'intended')
    >>> # Both rounds ran; the installed one is the better on the selection states (ties: round 0).
    >>> import json
    >>> curve = json.loads((tmp / "res" / "training" / "reference" / "libero_goal" / "selection.json").read_text())
    >>> sorted(curve), sel["round"] == (curve["fp_r1"]["success"] > curve["fp_r0"]["success"])
    (['dp_r0', 'dp_r1', 'fp_r0', 'fp_r1'], True)
    >>> (tmp / "res" / "reference.md").read_text().splitlines()[0]
    '# Reference checkpoints'

PANets only, on more demos than the policies, the policies kept as they are:
    >>> with contextlib.redirect_stdout(io.StringIO()):
    ...     status = main(["--suites", "libero_goal", "--skip-demos", "--demos", str(tmp / "demos"), "--eval-states", "0",
    ...                    "--episodes", "2", "--panet-episodes", "5", "--keep-policies", "--event-window", "2",
    ...                    "--panet-steps", "1", "--panet-dagger-episodes", "0", "--out", str(tmp / "ck"),
    ...                    "--results", str(tmp / "res"), "--no-progress"])
    >>> meta(load_policy(tmp / "ck" / "libero_goal" / "fp.json"))["training"]["n_episodes"]
    5
    >>> # the five demos and the DAgger episode of the installed FP, whose file is still there
    >>> meta(load_panet(tmp / "ck" / "libero_goal" / "panet_full.json"))["training"]["n_episodes"]
    6
    >>> # The kept policies' rows keep the selection of the build that made them.
    >>> row = json.loads((tmp / "res" / "reference.json").read_text())[0]
    >>> row["fp"]["kept"], row["fp"]["shipped"]["selection"]["step"] == sel["step"]
    (True, True)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import resource
import shutil
import sys
import time
from pathlib import Path
from typing import Any, Optional, Sequence


from .. import _core
from ..cli import command_parser
from ..errors import ConfigError, PriGoError
from ..kinds.chains.demos import demo_chains
from ..kinds.chains.env import load_chains
from ..policies.checkpoints import CHECKPOINTS, load_panet, load_policy, meta
from ..suite_kinds import LIBERO, kind_of
from ..vocabulary import LABEL_SOURCES, METAWORLD_SUITES, PANET_DATA, POLICIES, SUITES, TAXONOMIES
from .curves import publish, read_rows
from .label_noise import noise_ceiling
from .panet_dagger import PANET_DAGGER_EPISODES, build_files
from .policy_build import Recipe, build_policies
from .reference_report import confusion_tables, label_histogram, report
from .train import (GEMM_KERNELS_HELP, KINDS, PANET_EPISODES, PANET_EVENT_WINDOW, PANET_LR, PANET_STEPS, DemoArrays, concat_demos,
                    read_demos, train_panet)

#: The suites build-reference rebuilds: the five of the paper's tables and Meta-World MT10.
REFERENCE_SUITES = (*SUITES, METAWORLD_SUITES[0])
#: Chains cut into subtask demos for the chains' policies: 60 gave 1-22 demos per subtask
#: (the rare ones, e.g. close_drawer, one) and an average length of 0.66 / 1.14 (DP / FP);
#: 200 from the end 1-10 of the rare ones and 1.09 / 1.72 (Table 3); chosen by
#: ``demo_chains`` (the chains of rare subtasks first) they hold 22-34 of each.
CHAIN_DEMOS = 200
#: Scripted demos per task of the reference policies (LIBERO ships 50).
EPISODES = 50
#: Steps between the EMA snapshots that select a checkpoint.
SNAPSHOT_EVERY = 3000
#: Optimizer steps of each reference policy: DP on libero_goal still gained from 12k to 24k
#: (69% -> 96% on the calibration states), FP reached 98% at 12k (results/training/).
BUILD_POLICY_STEPS = 24_000
#: DAgger rounds after the demos: one round took libero_long's FP from 46% to 56%.
DAGGER_ROUNDS = 1

def demo_count(path: Path, suite: str) -> int:
    """Demos per task in a demo file (its least covered task), or chains in a chain file."""
    import h5py

    with h5py.File(path, "r") as f:
        groups = [f["data"][k] for k in f["data"] if k.startswith("demo_")]
        if kind_of(suite).chained:
            # The chains of the demos' order the file holds from its start: a file of
            # another order (an older layout, the chains from the end) counts what it shares.
            have = {int(g.attrs["chain"]) for g in groups}
            chains = load_chains()
            order = demo_chains(chains, len(chains))
            return next((i for i, c in enumerate(order) if c not in have), len(order))
        counts: dict[str, int] = {}
        for g in groups:
            counts[str(g.attrs["task"])] = counts.get(str(g.attrs["task"]), 0) + 1
    from ..envs.spec import load_suite

    return min(counts.values()) if len(counts) == len(load_suite(suite).tasks) else 0


def ensure_demos(suite: str, demos: Path, episodes: int, seed: int, progress: bool = True) -> Path:
    """``demos/<suite>.hdf5`` with at least ``episodes`` demos per task (for the chains:
    ``episodes`` chains, cut into subtask segments), written if not."""
    path = demos / f"{suite}.hdf5"
    if path.is_file():
        if demo_count(path, suite) >= episodes:
            return path
        path.unlink()
    from .demos import main as write_demos

    write_demos(["--suite", suite, "--episodes", str(episodes), "--out", str(demos), "--seed", str(seed),
                 *([] if progress else ["--no-progress"])])
    return path


def reusable(path: Path, load: Any, data_hash: str, steps: int, lr: Optional[float], seed: int, wide_gemms: bool = True,
             event_window: Optional[int] = None) -> Optional[Any]:
    """The checkpoint at ``path`` if it was trained on exactly these demos with these
    settings, on the GEMM route ``wide_gemms`` takes here (``--reuse``: a build interrupted
    or run lane by lane resumes), else None. A PANet's ``event_window`` must match too (the
    demos' hash does not see it); PANets from before it was recorded are trained again."""
    try:
        model = load(path.with_suffix(".json"))
    except PriGoError:
        return None
    m = meta(model)
    t = m["training"]
    same = m["data_hash"] == data_hash and t["steps"] == steps and t["seed"] == seed and (lr is None or t["lr"] == lr)
    same = same and t["gemm"] == _core.training_route(wide_gemms)
    same = same and (event_window is None or (m.get("info") or {}).get("event_window") == event_window)
    return model if same else None


def evaluation_run(suites: Sequence[str], a: argparse.Namespace) -> dict[str, Any]:
    """Unguided success of the installed policies on the evaluation states (report only:
    nothing is selected on them) by the benchmark itself: ``run --arms nopg`` on
    ``--eval-states`` init states per task and ``--eval-chains`` chains; per suite and policy,
    the success rate (chains: the average chain length) and n."""
    from ..run.records import read_records
    from ..run.runner import main as run

    folder = a.work / "evaluation" / "+".join(suites)  # builds of other suites at once keep theirs
    shutil.rmtree(folder, ignore_errors=True)  # always the checkpoints as installed now
    argv = ["--suites", ",".join(suites), "--policies", ",".join(POLICIES), "--arms", "nopg", "--init-states", str(max(a.eval_states, 1)),
            "--chains", str(a.eval_chains), "--checkpoints", str(a.out), "--workers", str(a.jobs), "--out", str(folder), "--no-progress"]
    if run(argv) != 0:
        raise PriGoError(f"the evaluation run failed: python -m prigo_harness run {' '.join(argv)}")
    out: dict[str, Any] = {}
    for r in read_records(folder / "records.jsonl"):
        cell = out.setdefault(r["suite"], {}).setdefault(r["policy"], {"sum": 0.0, "n": 0})
        cell["sum"] += float(r.get(kind_of(r["suite"]).outcome) or 0)  # success (bool) or subtasks completed
        cell["n"] += 1
    return {s: {p: {"value": c["sum"] / max(c["n"], 1), "n": c["n"]} for p, c in ps.items()} for s, ps in out.items()}


def evaluated_count(suite: str, a: argparse.Namespace) -> int:
    """Evaluation episodes per task reported for ``suite`` (chains: chains in all)."""
    return a.eval_chains if kind_of(suite).chained else a.eval_states


def expert_success(suite: str, states: int, chains: int) -> Optional[float]:
    """The noise-free expert's success on the same evaluation states (the suite kind's
    expert: robosuite's scripted ones, Meta-World's own policies); for the chains, the
    subtask experts' average length on the same chains (each from init state 0, as `run`)."""
    from ..tools.expert_report import chain_length, run_task

    if kind_of(suite).chained:
        return sum(chain_length(c, init_state=0) for c in range(chains)) / chains if chains else None
    from ..envs.spec import load_suite

    rows = [run_task((suite, t.index, states, "nominal")) for t in load_suite(suite).tasks]
    return sum(r[3] for r in rows) / (states * len(rows))


def last_down_dims(items: list[str]) -> dict[str, tuple]:
    """``--last-down-dims NAME=W1,W2,W3`` (repeatable): per policy name, comma-separated UNet
    widths, each a positive multiple of the UNet's 8 norm groups; anything else (an unknown
    name, a name given twice, widths that are not such integers) is a ConfigError naming the
    flag.

    >>> last_down_dims(["dp=40,80,160", "fp=48,96,192"])
    {'dp': (40, 80, 160), 'fp': (48, 96, 192)}
    """
    out: dict[str, tuple] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or name not in KINDS.values():
            raise ConfigError(f"--last-down-dims takes NAME=W1,W2,W3 with NAME one of {sorted(KINDS.values())}, got {item!r}")
        if name in out:
            raise ConfigError(f"--last-down-dims: {name} given twice")
        try:
            widths = tuple(int(w) for w in text.split(","))
        except ValueError:
            raise ConfigError(f"--last-down-dims {name}: widths must be comma-separated integers, got {text!r}") from None
        if not widths or any(w < 8 or w % 8 for w in widths):
            raise ConfigError(f"--last-down-dims {name}: each width must be a positive multiple of 8, got {text!r}")
        out[name] = widths
    return out


def build_suite(suite: str, a: argparse.Namespace) -> dict[str, Any]:
    row: dict[str, Any] = {"suite": suite}
    t_suite = cpu_seconds()
    chains = kind_of(suite).chained
    n = a.chain_demos if chains else max(a.episodes, a.panet_episodes)
    path = ensure_demos(suite, a.demos, n, a.seed, progress=not a.no_progress) if not a.skip_demos else a.demos / f"{suite}.hdf5"
    recipe = Recipe(episodes=a.chain_demos if chains else a.episodes, steps=a.policy_steps, snapshot_every=a.snapshot_every,
                    actions_from=a.actions_from, dagger_rounds=a.dagger_rounds if kind_of(suite).dagger else 0,
                    dagger_episodes=a.dagger_episodes, dagger_below=a.dagger_below, seed=a.seed, jobs=a.jobs, select_states=a.select_states,
                    wide_gemms=not a.gemm_kernels, dp_steps=a.dp_steps,
                    dp_dagger_rounds=a.dp_dagger_rounds if kind_of(suite).dagger else None,
                    last_down_dims=a.last_down_dims, round_seeds=a.round_seeds, select_from=a.select_from)
    def installed_training() -> dict[str, dict[str, Any]]:  # the training records of the installed policies
        return {name: meta(load_policy(a.out / suite / f"{name}.json"))["training"] for name in KINDS.values()}

    # The suite's row of the previous reference.json: what kept policies were built by.
    before = {r["suite"]: r for r in _rows(a.results / "reference.json")}.get(suite, {}) if a.keep_policies else {}
    if a.keep_policies:
        installed = installed_training()
        pol = kept_policies(before, installed)
        # Kept policies keep their figures where this build does not measure them again.
        row.update({k: before[k] for k in ("evaluation", "expert_success") if k in before and not evaluated_count(suite, a)})
        recorded = [f for name in KINDS.values() for f in pol[name].get("dagger_files", [])]
        dagger_files = [f for f in recorded if Path(f).is_file()]
        if len(dagger_files) < len(recorded):
            print(f"{suite}: the PANets learn {len(dagger_files)} of the {len(recorded)} DAgger files the kept policies "
                  f"learned; gone: {', '.join(sorted(set(recorded) - set(dagger_files)))}", file=sys.stderr)
    else:
        pol = build_policies(suite, path, a.work / suite, a.out, recipe, progress=not a.no_progress)
        # The selection curves of every round, committed with the checkpoints.
        publish(read_rows(a.work / suite / "curves" / "curves.csv"), a.results / "training" / "reference" / suite, suite)
        dagger_files = [f for name in KINDS.values() for f in pol[name]["dagger_files"]]
        installed = installed_training()
    # Kept policies: the recipe they were built by (this invocation's says nothing of them).
    row.update(recipe=before.get("recipe", dataclasses.asdict(recipe)), **{name: {**pol[name], **installed[name]} for name in KINDS.values()})
    # PANets learn the demos and every DAgger round's states: the guided policies' own.
    dp = read_demos(path, None if chains else a.panet_episodes)
    if dagger_files:
        dp = concat_demos([dp, *(read_demos(Path(f), None, dp.labels_from) for f in dagger_files)])
    row["demos"] = {"episodes": recipe.episodes, "steps": int(len(read_demos(path, None if chains else a.episodes).actions)),
                    "tasks": len(set(dp.tasks)), "panet_episodes": len(dp.episode_ends), "labels_from": dp.labels_from,
                    "label_histogram": label_histogram(dp), "event_window": event_window(suite, a), "dagger_files": len(dagger_files)}
    if oracle_episodes(suite, a):
        # PANet's own DAgger: the oracle arm's episodes of the installed policies, each step
        # labelled with the oracle's look-ahead (the target online accuracy scores). The oracle
        # arm runs a PANet beside the oracle, whose predictions change nothing recorded: a
        # fresh --out gets a first one from the demos.
        if not (a.out / suite / "panet_full.json").is_file():
            train_panets(suite, dp, a, row, taxonomies=("full",))
        files = build_files(suite, a.out, a.work / suite, a.panet_dagger_episodes, a.seed, dp.tasks, a.jobs)
        oracle = [read_demos(f, None, dp.labels_from) for f in files]
        # --panet-data oracle (the default): those episodes alone (libero_goal: 72.6% online
        # against 67.6% with the demos beside them, results/panet/online_accuracy.md)
        dp = concat_demos(oracle if a.panet_data == "oracle" else [dp, *oracle])
        row["demos"].update(panet_episodes=len(dp.episode_ends), panet_dagger_files=len(files), label_histogram=label_histogram(dp),
                            panet_dagger_episodes=a.panet_dagger_episodes, panet_data=a.panet_data)
    trained = train_panets(suite, dp, a, row)
    if evaluated_count(suite, a):
        row["expert_success"] = expert_success(suite, a.eval_states, a.eval_chains)
    # With the trainings' and rollouts' worker processes (they have exited by now): rows of
    # builds before 2026-12-24 kept "cpu_s", this process's own time alone.
    spent = cpu_seconds() - t_suite
    if a.keep_policies:
        # The build that made the kept policies keeps its time; this one's is the PANets'
        # (one that trained none, --reuse, keeps theirs).
        row.update({k: before[k] for k in ("cpu_s_with_workers", "cpu_s") if k in before})
        row["cpu_s_panets"] = spent if trained or "cpu_s_panets" not in before else before["cpu_s_panets"]
    else:
        row["cpu_s_with_workers"] = spent
    return row


def oracle_episodes(suite: str, a: argparse.Namespace) -> bool:
    """Whether ``suite``'s PANets learn ``panet-dagger``'s oracle-arm episodes (LIBERO-style
    suites: their episodes are tasks, their oracle the expert's look-ahead)."""
    return bool(a.panet_dagger_episodes) and kind_of(suite) is LIBERO


def event_window(suite: str, a: argparse.Namespace) -> int:
    """``--event-window``, or its default for ``suite``'s PANet data. On libero_goal's calibration
    states, online against the oracle: 72.6% at 0 against 70.7% at 2 on the oracle-arm episodes
    alone; on the demos 0 loses the grasps and releases (7.5% / 12.5% recall held out)."""
    if a.event_window is not None:
        return a.event_window
    return 0 if oracle_episodes(suite, a) and a.panet_data == "oracle" else PANET_EVENT_WINDOW


def kept_policies(before: dict[str, Any], installed: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """``--keep-policies``: each installed policy's build record (its rounds, selections and
    DAgger files) from ``before``, the suite's row of the previous ``reference.json``, where
    that record describes the very checkpoint installed (the same training record), else only
    that it was kept. The PANets then learn those DAgger files that still exist, as the build
    that made the policies did."""
    out: dict[str, Any] = {}
    for name, training in installed.items():
        prev = before.get(name, {})
        same = bool(prev) and all(prev.get(k) == training.get(k) for k in ("steps", "seconds", "n_samples"))
        out[name] = {**({k: prev[k] for k in ("rounds", "installed", "shipped", "dagger_files") if k in prev} if same else {}), "kept": True}
    return out


def train_panets(suite: str, dp: DemoArrays, a: argparse.Namespace, row: dict[str, Any], taxonomies: Sequence[str] = TAXONOMIES) -> bool:
    """Each taxonomy's PANet on ``dp`` into ``a.out / suite``; their training reports and
    the full taxonomy's confusion tables go to ``row`` and ``a.results``. Whether any was
    trained (``--reuse`` keeps those already trained so)."""
    out = a.out / suite
    window = row["demos"]["event_window"]
    label_hash = _core.demo_hash(dp.obs, dp.label_actions, dp.episode_ends, dp.instructions) if a.reuse else ""
    trained = False
    for tax in taxonomies:
        p = reusable(out / f"panet_{tax}", load_panet, label_hash, a.panet_steps, a.panet_lr, a.seed, not a.gemm_kernels,
                     event_window=window) if a.reuse else None
        if p is None:
            trained = True
            p = train_panet(dp, tax, out / f"panet_{tax}", steps=a.panet_steps, lr=a.panet_lr, seed=a.seed,
                            event_window=window, progress=not a.no_progress, wide_gemms=not a.gemm_kernels)
        row[f"panet_{tax}"] = meta(p)["training"]
        # Labels of the intended actions carry no noise: the ceiling is for executed ones.
        row[f"panet_{tax}"]["noise_ceiling"] = noise_ceiling(dp, tax) if dp.labels_from == "executed" else None
        if tax == "full":
            confusion_tables(suite, row["panet_full"]["eval"], a.results / "panet", row["panet_full"]["noise_ceiling"],
                             dp.labels_from)
    return trained


def cpu_seconds() -> float:
    """CPU time of this process and of its finished workers (trainings, rollouts)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def parse_args(argv: Optional[Sequence[str]]) -> argparse.Namespace:
    ap = command_parser("build-reference", __doc__.split("\n\n")[0])
    ap.add_argument("--suites", nargs="*", default=list(REFERENCE_SUITES), choices=REFERENCE_SUITES)
    ap.add_argument("--episodes", type=int, default=EPISODES, help="demos per task for the policies")
    ap.add_argument("--chain-demos", type=int, default=CHAIN_DEMOS, help="chains cut into subtask demos (chains suite)")
    ap.add_argument("--demos", type=Path, default=Path("demos"))
    ap.add_argument("--skip-demos", action="store_true", help="use the demo files as they are")
    ap.add_argument("--out", type=Path, default=CHECKPOINTS)
    ap.add_argument("--work", type=Path, default=Path("build/reference"),
                    help="training states, snapshots, DAgger episodes and curves (resumable; not committed)")
    ap.add_argument("--results", type=Path, default=Path("results"))
    ap.add_argument("--policy-steps", type=int, default=BUILD_POLICY_STEPS, help="training steps of each policy")
    ap.add_argument("--dp-steps", type=int, default=None,
                    help="training steps of the DP where they differ from --policy-steps (DP needs about twice FP's)")
    ap.add_argument("--snapshot-every", type=int, default=SNAPSHOT_EVERY, help="steps between the snapshots selection rolls out")
    ap.add_argument("--actions-from", choices=LABEL_SOURCES, default="intended",
                    help="policies learn the expert's intended actions at the visited states (DART) or the executed ones")
    ap.add_argument("--dagger-rounds", type=int, default=DAGGER_ROUNDS,
                    help="DAgger rounds after the demos (LIBERO-style suites)")
    ap.add_argument("--dp-dagger-rounds", type=int, default=None,
                    help="the DP's DAgger rounds where they differ from --dagger-rounds (libero_long's DP gained from none)")
    ap.add_argument("--last-down-dims", action="append", default=[], metavar="NAME=W1,W2,W3",
                    help="one more training of policy NAME (dp, fp; repeatable) after its last round, on that round's "
                         "data, at these UNet widths (multiples of 8, e.g. dp=40,80,160); it competes with the rounds "
                         "on the selection states")
    ap.add_argument("--round-seeds", type=int, default=0,
                    help="fresh seeds on which each round's selected snapshot is rolled out again on the selection states "
                         "before the rounds are compared (0: compare them where they were selected)")
    ap.add_argument("--dagger-episodes", type=int, default=10, help="policy episodes per task and DAgger round")
    ap.add_argument("--dagger-below", type=float, default=Recipe.dagger_below,
                    help="a policy goes on to another DAgger round only while its selected success on the selection "
                         "states is below this fraction (1: every round, always)")
    ap.add_argument("--select-from", type=float, default=Recipe.select_from,
                    help="selection rolls out the snapshots from this fraction of a training's steps on (0: all of "
                         "them, the whole learning curve; every build so far selected one at 5/8 of the steps or later)")
    ap.add_argument("--select-states", type=int, default=None, help="calibration states per task that select checkpoints (default: all of the suite's)")
    ap.add_argument("--eval-states", type=int, default=10, help="evaluation init states per task reported (0: none)")
    ap.add_argument("--eval-chains", type=int, default=100, help="evaluation chains reported (0: none)")
    ap.add_argument("--jobs", type=int, default=2, help="trainings and rollout workers at once (one thread each)")
    ap.add_argument("--panet-steps", type=int, default=PANET_STEPS)
    ap.add_argument("--panet-lr", type=float, default=PANET_LR)
    ap.add_argument("--panet-episodes", type=int, default=PANET_EPISODES, help="demos per task for the PANets")
    ap.add_argument("--panet-dagger-episodes", type=int, default=PANET_DAGGER_EPISODES,
                    help="LIBERO-style suites: oracle-arm episodes per task and policy that the PANets also learn, each step "
                         "labelled with the oracle's look-ahead (panet-dagger; 0: none)")
    ap.add_argument("--panet-data", choices=PANET_DATA, default=None,
                    help="with --panet-dagger-episodes: the PANets learn the oracle-arm episodes alone (oracle, the default), "
                         "or the demos and the DAgger rounds beside them (all); without: the demos and the DAgger rounds")
    ap.add_argument("--event-window", type=int, default=None,
                    help="steps around each grasp / release labelled with it for the PANets (default: 0 where they learn "
                         f"the oracle-arm episodes alone, whose labels are the oracle's single-step ones; else {PANET_EVENT_WINDOW}, "
                         "which the demos' single-step events need to be learned at all)")
    ap.add_argument("--keep-policies", action="store_true",
                    help="keep the policies already in --out (their checkpoints record their own demos) and train PANets only")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--gemm-kernels", action="store_true", help=GEMM_KERNELS_HELP)
    ap.add_argument("--reuse", action="store_true", help="keep PANets already trained on the same demos with the same settings")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    if not 0.0 <= a.dagger_below <= 1.0:
        raise ConfigError(f"--dagger-below must be a fraction in [0, 1], not {a.dagger_below}")
    if a.panet_dagger_episodes < 0:
        raise ConfigError(f"--panet-dagger-episodes must be >= 0, got {a.panet_dagger_episodes}")
    if a.panet_data == "oracle" and not a.panet_dagger_episodes:
        raise ConfigError("--panet-data oracle needs --panet-dagger-episodes > 0: the PANets would learn nothing")
    if a.panet_data is None:
        a.panet_data = PANET_DATA[0] if a.panet_dagger_episodes else "all"
    if a.event_window is not None and a.event_window < 0:
        raise ConfigError(f"--event-window must be >= 0, got {a.event_window}")
    if a.dp_dagger_rounds is not None and a.dp_dagger_rounds < 0:
        raise ConfigError(f"--dp-dagger-rounds must be >= 0, got {a.dp_dagger_rounds}")
    if not 0.0 <= a.select_from < 1.0:
        raise ConfigError(f"--select-from must be a fraction in [0, 1), not {a.select_from}")
    if a.round_seeds < 0:
        raise ConfigError(f"--round-seeds must be >= 0, got {a.round_seeds}")
    a.last_down_dims = last_down_dims(a.last_down_dims)
    if a.dp_steps is not None and a.dp_steps < 1:
        raise ConfigError(f"--dp-steps must be >= 1, got {a.dp_steps}")
    if min(a.episodes, a.policy_steps, a.snapshot_every, a.jobs) < 1 or a.dagger_rounds < 0 or min(a.eval_states, a.eval_chains) < 0:
        raise ConfigError("--episodes, --policy-steps, --snapshot-every and --jobs must be >= 1, --dagger-rounds, --eval-states and --eval-chains >= 0")
    return a


def _rows(path: Path) -> list[dict[str, Any]]:
    """The suite rows of an earlier ``reference.json`` (none where there is no file)."""
    try:
        old = json.loads(path.read_text()) if path.is_file() else []
    except json.JSONDecodeError as e:
        raise PriGoError(f"{path} is not JSON ({e}); move it away to rebuild the report from scratch") from e
    return [r for r in old if isinstance(r, dict) and "suite" in r] if isinstance(old, list) else []


def merged(rows: list[dict[str, Any]], path: Path) -> list[dict[str, Any]]:
    """``rows`` with the rows of ``path`` (an earlier reference.json) for the suites not
    rebuilt now, in the vocabulary's suite order: a build of some suites keeps the others."""
    by_suite = {r["suite"]: r for r in _rows(path)}
    by_suite.update({r["suite"]: r for r in rows})
    return sorted(by_suite.values(), key=lambda r: SUITES.index(r["suite"]) if r["suite"] in SUITES else len(SUITES))


def main(argv: Optional[Sequence[str]] = None) -> int:
    a = parse_args(argv)
    t0, cpu0 = time.perf_counter(), cpu_seconds()
    rows: list[dict[str, Any]] = []
    for suite in a.suites:
        rows.append(build_suite(suite, a))
    evaluated = [s for s in a.suites if evaluated_count(s, a)]
    if evaluated:
        ev = evaluation_run(evaluated, a)
        for r in rows:
            r["evaluation"] = ev.get(r["suite"], {})
    a.results.mkdir(parents=True, exist_ok=True)
    rows = merged(rows, a.results / "reference.json")
    (a.results / "reference.json").write_text(json.dumps(rows, indent=1))
    text = report(rows, a, time.perf_counter() - t0, cpu_seconds() - cpu0)
    (a.results / "reference.md").write_text(text)
    print(text)
    return 0
