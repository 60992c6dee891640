"""The reference policies of one suite: DP and FP trained side by side (one core each),
each checkpoint selected by rollouts on the selection states, then DAgger rounds.

For round ``r = 0 .. R``: both policies train (in parallel worker processes, one thread
each: two trainings use both cores better than one training on two threads) on the
scripted demos plus that policy's DAgger episodes of rounds ``1 .. r``, keeping EMA
snapshots; every snapshot from half its steps on (``select_from``) is rolled out unguided on the selection states
(:func:`~prigo_harness.training.curves.selection_states`: calibration states 50-59, never
an evaluation state) and the best one is the round's policy; it then runs round ``r + 1``
of DAgger (:mod:`.dagger`) from its own fresh training states, as long as its success is
below ``dagger_below`` (a policy already good enough keeps its round). The best checkpoint
of all its rounds on the selection states (ties: the earlier round, as within a round the
earlier step) is installed as ``<out>/<suite>/{dp,fp}``, with the selection in their
``info.selection``: a DAgger round that did not help (libero_spatial's DP: 77% before it,
74% after) is not shipped. With ``last_down_dims`` a policy trains once more after its last
round, on the same data at wider UNet widths (``<name>_r<R>_wide``), and that training
competes with its rounds too. With ``round_seeds`` the rounds are compared on fresh seeds of
the selection states, not where each round's best snapshot was picked (rolled out again on
``<work>/curves/fresh.csv``, reused by a build started again). Work files (states, snapshots, DAgger episodes, curves) live under
``<work>/<suite>/``: a killed build started again resumes each training from its last
saved step and keeps every finished checkpoint, curve row and DAgger episode.

Policies learn the expert's intended actions at the visited states by default
(``actions_from``, DART), which is what DAgger's labels are too.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Optional

from ..errors import PriGoError
from ..run.worker import spawned_pool
from ..suite_kinds import kind_of
from .train import KINDS, policy_demos, read_demos, train_policy


@dataclass(frozen=True)
class Recipe:
    """What decides a suite's reference policies (recorded in results/reference.json)."""

    episodes: int
    """Scripted demos per task (chains: chains cut into subtask demos)."""
    steps: int
    """Optimizer steps of each training (batch 64, cosine decay over all of them)."""
    snapshot_every: int
    """Steps between the EMA snapshots that selection rolls out."""
    actions_from: str = "intended"
    dagger_rounds: int = 0
    dagger_episodes: int = 10
    """Policy episodes per task of each DAgger round."""
    dagger_below: float = 0.9
    """A policy goes on to the next DAgger round only while its selected checkpoint's
    unguided success on the selection states is below this (1.0: every round, always);
    the others keep the round they reached (DAgger costs a retraining per round)."""
    seed: int = 0
    jobs: int = 2
    """Worker processes (trainings, rollouts) at once."""
    select_states: Optional[int] = None
    """Selection init states per task (default: all 10)."""
    kinds: tuple = field(default_factory=lambda: tuple(KINDS))
    wide_gemms: bool = True
    """Training GEMMs on the AVX-512 kernel where the CPU has it (False: gemm's kernels, as
    every checkpoint before 2026-12-22 was trained; ``--gemm-kernels``)."""
    dp_steps: Optional[int] = None
    """The DP's optimizer steps where they differ from ``steps`` (``--dp-steps``): DP needs
    about twice FP's (libero_goal 69% at the end of a 12k schedule, 96% of a 24k one;
    libero_long 45% at 24k, docs/reference_policies.md)."""
    dp_dagger_rounds: Optional[int] = None
    """The DP's DAgger rounds where they differ from ``dagger_rounds``
    (``--dp-dagger-rounds``): on libero_long two rounds moved DP's selection by -2 to +1
    points while each cost a retraining, and FP's rose with each (71 -> 75 -> 81%)."""

    last_down_dims: dict = field(default_factory=dict)
    """Per policy name (``dp``, ``fp``), the UNet widths of one more training of it after its
    last round (``--last-down-dims NAME=W1,W2,W3``), on that round's data (the demos and the
    same DAgger files) with the same schedule; its best snapshot competes with the rounds'
    on the selection states (:func:`best_round`). On the chains, whose rounds level off (DP
    99 / 104 / 105 of 250 selection subtasks in rounds 1-3), (40, 80, 160) took DP from 105
    to 122 (evaluation chains: 1.83 -> 2.13). FP at the same widths scored 143 against 151
    on the selection seed but 2.91 against 2.53 on three fresh seeds of the same chains: the
    one seed that selects is noisy, which :attr:`round_seeds` answers
    (``docs/reference_policies.md``)."""

    round_seeds: int = 0
    """Fresh seeds on which each round's selected snapshot is rolled out again before the
    rounds are compared (``--round-seeds``; 0: compared at ``seed``, where they were
    selected). A round's snapshot is the best of its snapshots at ``seed``, so that score is
    biased upward; with fresh seeds the rounds (and a wide last training) are compared by
    their success over those seeds alone (:func:`fresh_seeds`). On the chains one
    checkpoint's score moved by up to 36 of 250 subtasks between seeds, and the installed FP
    scored 151 at the build's seed and 127 on average at three others."""

    select_from: float = 0.5
    """Selection rolls out only the snapshots at this fraction of a training's steps or
    later (``--select-from``; 0: every snapshot, the whole learning curve). Each of the 26
    trainings of the builds up to 2026-12-25 selected a snapshot at 15k of 24k steps or
    later (42k of 48k), and the snapshots before half the steps, failing more, hence
    running to the step budget more often, took 40% of all selection rollouts' time (3.1 of
    7.7 CPU-hours)."""

    @classmethod
    def from_record(cls, d: dict[str, Any]) -> "Recipe":
        """A recipe as recorded in reference.json or a checkpoint's ``info.selection``; a
        record from before 2026-12-25 names the DP's widening ``dp_last_down_dims``, and one
        without ``select_from`` rolled out every snapshot.

        >>> r = Recipe.from_record({"episodes": 1, "steps": 2, "snapshot_every": 1, "dp_last_down_dims": [40, 80, 160]})
        >>> r.last_down_dims, r.select_from
        ({'dp': (40, 80, 160)}, 0.0)
        """
        d = {"select_from": 0.0, **d}
        legacy = d.pop("dp_last_down_dims", None)
        widths = {**({"dp": legacy} if legacy else {}), **(d.pop("last_down_dims", None) or {})}
        return cls(**d, last_down_dims={n: tuple(w) for n, w in widths.items()})

    def steps_for(self, kind: str) -> int:
        """The optimizer steps of one policy kind's trainings.

        >>> r = Recipe(episodes=50, steps=24000, snapshot_every=3000, dp_steps=48000)
        >>> r.steps_for("diffusion"), r.steps_for("flow"), Recipe(episodes=50, steps=10, snapshot_every=5).steps_for("diffusion")
        (48000, 24000, 10)
        """
        return self.dp_steps if kind == "diffusion" and self.dp_steps is not None else self.steps

    def rounds_for(self, kind: str) -> int:
        """The DAgger rounds one policy kind may run (``--dp-dagger-rounds`` for the DP).

        >>> r = Recipe(episodes=50, steps=24000, snapshot_every=3000, dagger_rounds=2, dp_dagger_rounds=0)
        >>> r.rounds_for("diffusion"), r.rounds_for("flow")
        (0, 2)
        """
        return self.dp_dagger_rounds if kind == "diffusion" and self.dp_dagger_rounds is not None else self.dagger_rounds


#: Distance between the seeds that compare the rounds (:func:`fresh_seeds`).
FRESH_SEED_STRIDE = 100_000


def needs_dagger(success: float, below: float) -> bool:
    """Whether a policy whose selected checkpoint reached ``success`` on the selection
    states goes on to another DAgger round (``below`` >= 1: always).

    >>> needs_dagger(0.85, 0.9), needs_dagger(0.9, 0.9), needs_dagger(1.0, 1.0)
    (True, False, True)
    """
    return below >= 1.0 or success < below


def _per_task(suite: str, r: Recipe) -> Optional[int]:
    """Demos per task read for the policies (chains: every segment of the recipe's chains)."""
    return None if kind_of(suite).chained else r.episodes


def unet_override(down_dims: Optional[tuple]) -> Optional[dict[str, Any]]:
    """The policy config override of a training at ``down_dims`` (None: the core's widths).

    >>> unet_override((40, 80, 160)), unet_override(None)
    ({'unet': {'down_dims': [40, 80, 160]}}, None)
    """
    return None if down_dims is None else {"unet": {"down_dims": [int(d) for d in down_dims]}}


def _train(suite: str, kind: str, demos: str, extra: list[str], out: str, r: Recipe, progress: bool,
           down_dims: Optional[tuple] = None) -> dict[str, Any]:
    """One training in a worker process (at ``down_dims``, else the core's widths); an
    existing checkpoint of the same run, data, schedule and widths is kept."""
    from ..policies.checkpoints import load_policy, meta

    out_p = Path(out)
    d = policy_demos(Path(demos), _per_task(suite, r), r.actions_from, [Path(p) for p in extra])
    if out_p.with_suffix(".json").is_file():
        from .. import _core

        m = meta(load_policy(out_p.with_suffix(".json")))
        same_data = m["data_hash"] == _core.demo_hash(d.obs, d.actions, d.episode_ends, d.instructions)
        # the GEMM route too: the two round differently (the core reads older checkpoints as gemm's)
        same_route = m["training"]["gemm"] == _core.training_route(r.wide_gemms)
        same_widths = down_dims is None or m["config"]["unet"]["down_dims"] == list(down_dims)
        if same_data and same_route and same_widths and m["training"]["steps"] == r.steps_for(kind):
            return m["training"]
    p = train_policy(d, kind, out_p, steps=r.steps_for(kind), seed=r.seed, progress=progress, snapshot_every=r.snapshot_every,
                     wide_gemms=r.wide_gemms, config=unet_override(down_dims))
    return meta(p)["training"]


def _dagger(suite: str, policy: str, rnd: int, episodes: int, tasks: list[str], out: str, seed: int) -> None:
    from ..envs.spec import load_suite
    from .dagger import main as dagger
    from .demos import drop_if_other_policy

    # A work file of this round written by another policy (the round before a retraining for
    # another schedule, or unnamed: before files named their policy) starts afresh.
    drop_if_other_policy(Path(out), Path(policy))

    # A round runs every task of the suite unless the demos learned only some (the chains'
    # rounds run whole chains, kinds/chains/dagger.py, and always learn every subtask).
    only = [] if set(tasks) == {t.name for t in load_suite(suite).tasks} else ["--tasks", *tasks]
    dagger(["--suite", suite, "--policy", policy, "--round", str(rnd), "--episodes", str(episodes), "--seed", str(seed),
            *only, "--out", out, "--no-progress"])


def _demo_count(path: Path) -> int:
    import h5py

    if not path.is_file():
        return 0
    with h5py.File(path, "r") as f:
        return sum(1 for k in f.get("data", {}) if k.startswith("demo_"))


def install(selected: Path, dest: Path, selection: dict[str, Any]) -> None:
    """Copies a selected checkpoint to ``dest`` with the selection in its ``info``."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(selected.with_suffix(".safetensors"), dest.with_suffix(".safetensors"))
    m = json.loads(selected.with_suffix(".json").read_text())
    m["info"] = {**(m.get("info") or {}), "selection": selection}
    dest.with_suffix(".json").write_text(json.dumps(m, indent=2) + "\n")


def best_round(selections: list[dict[str, Any]]) -> int:
    """The round whose selected checkpoint did best on the selection states, at the fresh
    seeds where it was rolled out again (``fresh``), else where it was selected (ties: the
    earlier round, as within a round the earlier step).

    Example:
        >>> best_round([{"success": 0.77}, {"success": 0.74}]), best_round([{"success": 0.5}, {"success": 0.5}, {"success": 0.6}])
        (0, 2)
        >>> best_round([{"success": 0.6, "fresh": {"success": 0.5}}, {"success": 0.58, "fresh": {"success": 0.55}}])
        1
    """
    return max(range(len(selections)), key=lambda k: (selections[k].get("fresh", selections[k])["success"], -k))


def fresh_seeds(r: Recipe) -> list[int]:
    """The seeds that compare the rounds (:attr:`Recipe.round_seeds`): apart from the
    selection's ``seed``, and far enough from it that no chain's or episode's seed (the run's
    seed plus its index) repeats one of the selection's.

    >>> fresh_seeds(Recipe(episodes=1, steps=1, snapshot_every=1, seed=0, round_seeds=2))
    [100000, 200000]
    """
    return [r.seed + FRESH_SEED_STRIDE * j for j in range(1, r.round_seeds + 1)]


#: The fresh-seed rollouts of :func:`rescore`, one row per checkpoint digest, states,
#: sampler and seed, kept under the work folder's ``curves/`` so a build started again
#: rolls out only the checkpoints it has not scored yet.
FRESH_COLUMNS = ("checkpoint", "inits", "sampler", "seed", "wins", "n")


def rescore(rows: dict[str, Any], best: dict[str, list[Path]], suite: str, tasks: list[str], inits: list[int], r: Recipe,
            work: Path) -> None:
    """Each round's selected snapshot rolled out again at :func:`fresh_seeds`; its
    ``selection`` gains ``fresh`` (seeds, wins, n, success), which :func:`best_round`
    compares by. Rollouts already in ``<work>/curves/fresh.csv`` (the same checkpoint
    digest, states, sampler and seed) are reused."""
    import csv

    from ..policies.checkpoints import digest, load_policy, meta
    from ..policies.factory import sampler_for
    from .curves import read_rows, rolled_out_on, rollout_wins, sampler_name

    seeds, where = fresh_seeds(r), rolled_out_on(suite, inits)
    path = work / "curves" / "fresh.csv"
    path.parent.mkdir(parents=True, exist_ok=True)
    done = {(x["checkpoint"], x["inits"], x["sampler"], int(x["seed"])): (int(x["wins"]), int(x["n"])) for x in read_rows(path)}
    new = not path.is_file()
    with open(path, "a", newline="") as f, spawned_pool(r.jobs) as pool:
        w = csv.DictWriter(f, FRESH_COLUMNS)
        if new:
            w.writeheader()
        for n, row in rows.items():
            for rd, ck in zip(row["rounds"], best[n]):
                name = sampler_name(sampler_for(meta(load_policy(ck))["config"]["kind"], None, None))
                identity = (digest(ck), where, name)  # the file is hashed once, not once per seed
                scores = []
                for s in seeds:
                    key = (*identity, s)
                    if key not in done:
                        done[key] = rollout_wins(pool, str(ck), suite, tasks, inits, s, (None, None), r.jobs)
                        w.writerow(dict(zip(FRESH_COLUMNS, (*key, *done[key]))))
                        f.flush()
                    scores.append(done[key])
                wins, total = sum(x for x, _ in scores), sum(k for _, k in scores)
                rd["selection"]["fresh"] = {"seeds": seeds, "wins": wins, "n": total, "success": wins / total}


def train_and_select(suite: str, demos: Path, kinds: dict[str, str], extras: dict[str, list[str]], runs: dict[str, Path],
                     r: Recipe, progress: bool, tasks: list[str], inits: list[int], work: Path,
                     widths: Optional[dict[str, tuple]] = None) -> dict[str, tuple[dict[str, Any], Path]]:
    """One training per policy (``kinds``: name -> kind) into ``runs[name]`` on the demos and
    ``extras[name]`` (at ``widths[name]`` where given, else the core's UNet), side by side, every snapshot from
    :attr:`Recipe.select_from` on rolled out on the selection states; per
    policy, its record in ``rounds`` (the training report with the first and last loss only,
    the selection, its curve rows, the DAgger files it learned; the caller adds the round)
    and its selected checkpoint."""
    from .curves import checkpoints_of, evaluate, late_rows, selection

    with spawned_pool(r.jobs) as pool:
        futures = {n: pool.submit(_train, suite, k, str(demos), extras[n], str(runs[n]), r, progress, (widths or {}).get(n)) for n, k in kinds.items()}
        reports = {n: f.result() for n, f in futures.items()}
    curve = evaluate({p.name: p for p in runs.values()}, suite, tasks, inits, work / "curves", r.seed, r.jobs,
                     select_from=r.select_from)
    # rows of earlier snapshots (a build with another select_from) stay in the curve, unchosen
    chosen = selection(late_rows(curve, r.select_from))
    out = {}
    for n, report in reports.items():
        sel = chosen[runs[n].name]
        row = {"training": {k: v for k, v in report.items() if k != "losses"}, "losses": [report["losses"][0], report["losses"][-1]],
               "selection": sel, "curve": [c for c in curve if c["run"] == runs[n].name], "dagger_files": extras[n]}
        out[n] = (row, dict(checkpoints_of(runs[n]))[sel["step"]])
    return out


def build_policies(suite: str, demos: Path, work: Path, out: Path, r: Recipe, progress: bool = True) -> dict[str, Any]:
    """Trains, selects and installs the suite's policies (see the module docstring);
    returns, per policy name, each round's training report, curve and selection."""
    from .curves import selection_chains, selection_states

    if r.dagger_rounds and not kind_of(suite).dagger:
        raise PriGoError(f"DAgger runs on the LIBERO-style suites and the chains, not {suite}: pass --dagger-rounds 0")
    from ..envs.spec import load_suite

    learned = set(read_demos(demos, _per_task(suite, r)).tasks)  # a demo file of some tasks: select on those
    tasks = [t.name for t in load_suite(suite).tasks if t.name in learned]
    inits = selection_states(suite, r.select_states)
    work.mkdir(parents=True, exist_ok=True)
    names = {KINDS[k]: k for k in r.kinds}
    rows: dict[str, Any] = {n: {"rounds": []} for n in names}
    extras: dict[str, list[str]] = {n: [] for n in names}
    best: dict[str, list[Path]] = {n: [] for n in names}  # each policy's best checkpoint per round
    active = dict(names)  # the policies still training: each leaves once it is good enough
    for rnd in range(max(r.rounds_for(k) for k in names.values()) + 1):
        if not active:
            break
        runs = {n: work / f"{n}_r{rnd}" for n in active}
        trained = train_and_select(suite, demos, active, {n: list(extras[n]) for n in active}, runs, r, progress, tasks, inits, work)
        for n, (row, ck) in trained.items():
            best[n].append(ck)
            rows[n]["rounds"].append({"round": rnd, **row})
        active = {n: k for n, k in active.items() if rnd < r.rounds_for(k) and needs_dagger(trained[n][0]["selection"]["success"], r.dagger_below)}
        if active:
            files = {n: work / f"dagger_{n}_r{rnd + 1}.hdf5" for n in active}
            with spawned_pool(r.jobs) as pool:
                for f in [pool.submit(_dagger, suite, str(best[n][-1]), rnd + 1, r.dagger_episodes, tasks, str(files[n]), r.seed) for n in active]:
                    f.result()
            for n in active:  # a round whose episodes all added nothing leaves no demos to learn
                if _demo_count(files[n]):
                    extras[n].append(str(files[n]))
    wide = {n: k for n, k in names.items() if n in r.last_down_dims}
    if wide:  # one more training of each at its widths, on its last round's data
        last = {n: rows[n]["rounds"][-1] for n in wide}
        runs = {n: work / f"{n}_r{last[n]['round']}_wide" for n in wide}
        trained = train_and_select(suite, demos, wide, {n: list(last[n]["dagger_files"]) for n in wide}, runs, r, progress,
                                   tasks, inits, work, r.last_down_dims)
        for n, (row, ck) in trained.items():
            best[n].append(ck)
            rows[n]["rounds"].append({"round": last[n]["round"], **row, "down_dims": list(r.last_down_dims[n])})
    if r.round_seeds:
        rescore(rows, best, suite, tasks, inits, r, work)
    # The chains select on whole chains (training/curves.py): the checkpoint names them.
    selected_chains = {"chains": selection_chains(len(inits))} if kind_of(suite).chained else {}
    for n in names:
        k = best_round([rd["selection"] for rd in rows[n]["rounds"]])
        sel, chosen_round = rows[n]["rounds"][k]["selection"], rows[n]["rounds"][k]
        widths = {"down_dims": chosen_round["down_dims"]} if "down_dims" in chosen_round else {}
        install(best[n][k], out / suite / n, {"round": chosen_round["round"], **widths, "step": sel["step"],
                                        "success": sel["success"], "n": sel["n"], **({"fresh": sel["fresh"]} if "fresh" in sel else {}),
                                        "init_states": f"{inits[0]}-{inits[-1]}", "recipe": asdict(r), **selected_chains})
        rows[n]["installed"] = str(out / suite / n)
        rows[n]["shipped"] = {"round": chosen_round["round"], **widths, "selection": sel}
        rows[n]["dagger_files"] = extras[n]
    return rows
