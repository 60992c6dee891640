"""Episodes that other runs have recorded, taken instead of run again: ``run --reuse RUN``.

A paired episode's record is a function of its key (suite, task, init state, seed, policy,
arm, taxonomy, chain) and of the part of the config that reaches that arm: the unguided arm
never reads the guidance settings or the oracle's, PANet's arm never reads the oracle's,
the placebo reads the oracle's smoothing but not its flips,
and no arm reads which other arms, policies, suites or init states the run also covers
(arms are stepped apart; their twins share the env seed and noise through the key alone).
So a run that adds arms to an experiment (the taxonomy ablation beside Table 1, an oracle
with a flipped target beside its unguided twins) need not rerun what is recorded: a
record of another run is reused when

- its run has the same record schema, package versions and checkpoint folder, and the
  same shapes, thresholds and digests (the checkpoint files' SHA-256) for the checkpoints
  the record reads (:func:`reads`; a cell whose checkpoint was rebuilt runs again, the
  others are reused), and
- its config agrees with this one on every field that reaches the record's arm
  (:func:`arm_fingerprint`: everything but :data:`UNREAD_BY_EPISODES` and the arm's
  :data:`UNREAD_BY_ARM`; a field added to the config later counts as reaching every arm
  until it is listed here), and
- it holds no error (an error is rerun) and its policy is not a served one (a server's
  identity is the manifest's, not the config's).

Reused records keep their timings (``wall_s``, ``sample_ms``: they were measured in their
own run), and the manifest lists where they came from (``reused_from``). Like
``--resume``, reuse trusts that the package version names the code: records of a run made
by code that episodes differ under, at the same version, are not detected. A run made on
another CPU is reused, with a warning and ``machine_differs`` in ``reused_from``: its
floats may differ in the last bits (:mod:`.machine`).

Example:
    >>> from prigo_harness.run.config import load
    >>> a = load("quick", suites=("libero_goal",), arms=("nopg", "pg")).to_dict()
    >>> b = load("quick", suites=("libero_goal",), arms=("nopg", "oracle"), oracle_flip=0.5).to_dict()
    >>> arm_fingerprint(a, "fp", "nopg") == arm_fingerprint(b, "fp", "nopg")
    True
    >>> arm_fingerprint(a, "fp", "oracle") == arm_fingerprint(b, "fp", "oracle")
    False
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, List, Sequence, Tuple

from ..errors import RecordsError
from .config import RunConfig, without_later_defaults
from .episodes import EpisodeKey
from .merge import read_manifest
from .machine import differences
from .records import parse_lines, run_records_text

#: What a run covers, which no episode reads.
UNREAD_BY_EPISODES = ("profile", "suites", "tasks", "n_init_states", "first_init_state", "n_chains", "policies", "arms",
                   "ablation", "seeds", "servers", "primary")
#: Config fields an arm never reads (beside the coverage); the guided arms read their
#: policy's guidance only (:func:`arm_fingerprint`).
UNREAD_BY_ARM = {
    "nopg": ("guidance", "policy_guidance", "oracle_smoothing", "oracle_flip"),
    "pg": ("oracle_smoothing", "oracle_flip"),
    "oracle": (),
    "placebo": ("oracle_flip",),
}


def arm_fingerprint(config: Dict[str, Any], policy: str, arm: str) -> str:
    """The part of a manifest's ``config`` that reaches ``policy``'s ``arm``, as canonical JSON."""
    c = without_later_defaults(config)
    if arm not in UNREAD_BY_ARM:
        raise RecordsError(f"a record of an unknown arm {arm!r}")
    if arm != "nopg":  # the guided arm reads its policy's own settings, whichever way they were given
        own = [e["guidance"] for e in c.get("policy_guidance", []) if e.get("policy") == policy]
        c["guidance"] = own[0] if own else c.get("guidance", {})
        c.pop("policy_guidance", None)
    for k in (*UNREAD_BY_EPISODES, *UNREAD_BY_ARM[arm]):
        c.pop(k, None)
    return json.dumps(c, sort_keys=True)


def _compatible(mine: Dict[str, Any], theirs: Dict[str, Any]) -> str:
    """Why records of the run of manifest ``theirs`` cannot stand in this run's, or ''."""
    for k in ("record_schema", "versions"):
        if mine.get(k) != theirs.get(k):
            return f"{k} differs: {json.dumps(theirs.get(k))} vs this run's {json.dumps(mine.get(k))}"
    folder = lambda m: (m.get("runtime") or {}).get("checkpoints")  # noqa: E731
    if folder(mine) != folder(theirs):
        return f"checkpoint folder differs: {folder(theirs)} vs this run's {folder(mine)}"
    if mine.get("protocol", {}).get("env_seed") != theirs.get("protocol", {}).get("env_seed"):
        return "the env-seed rule differs"
    return ""


def changed_checkpoints(mine: Dict[str, Any], theirs: Dict[str, Any]) -> Dict[str, str]:
    """The checkpoints both runs load that are not the same in both (shape, thresholds or
    digest; one whose other manifest names no digest, made before digests, counts as
    changed), each with why: the records that read one of them are not reused."""
    a, b = mine.get("checkpoints", {}), theirs.get("checkpoints", {})
    out = {}
    for name in sorted(set(a) & set(b)):
        if "digest" in a[name] and "digest" not in b[name]:
            out[name] = "its manifest names no digest (it predates them)"
        elif a[name] != b[name]:
            # Only the fields that differ, there -> here: a digest or a shape, not the whole entry.
            out[name] = ", ".join(f"{f} {json.dumps(b[name].get(f))} -> {json.dumps(a[name].get(f))}"
                                  for f in sorted(set(a[name]) | set(b[name])) if a[name].get(f) != b[name].get(f))
    return out


def reads(key: EpisodeKey) -> Tuple[str, ...]:
    """The checkpoints (manifest names) an episode's record depends on: its policy's, and
    for a guided arm its taxonomy's PANet (pg's target; the oracle and the placebo take
    its thresholds)."""
    own = f"{key.suite}/{key.policy}"
    return (own,) if key.arm == "nopg" else (own, f"{key.suite}/panet_{key.taxonomy}")


def _checked(manifest: Dict[str, Any], runs: Sequence[Path]) -> List[Tuple[Dict[str, Any], str]]:
    """(manifest, records text) of each of ``runs``, checked as :func:`check_reusable` says."""
    out = []
    for run in runs:
        theirs = read_manifest(Path(run))
        why = _compatible(manifest, theirs)
        if why:
            raise RecordsError(f"--reuse {run}: its records cannot stand in this run's: {why}")
        try:
            text = run_records_text(Path(run))
        except RecordsError as e:
            raise RecordsError(f"--reuse {run}: {e}") from None
        out.append((theirs, text))
    return out


def check_reusable(manifest: Dict[str, Any], runs: Sequence[Path]) -> List[Dict[str, Any]]:
    """The manifests of ``runs``, each checked to hold records that can stand in the run
    of ``manifest``; a folder that is not a run, or a run made under another schema,
    versions or checkpoints, or records that are not the ones its manifest sealed
    (:func:`~prigo_harness.run.records.check_sealed`), is a RecordsError naming the reason."""
    return [theirs for theirs, _ in _checked(manifest, runs)]


def reusable(cfg: RunConfig, manifest: Dict[str, Any], runs: Sequence[Path], todo: Sequence[EpisodeKey]
             ) -> Tuple[List[Dict[str, Any]], List[Dict[str, Any]]]:
    """(records of other runs for keys of ``todo``, in ``todo``'s order; what each run
    gave). The first run holding a key gives it; the runs are checked first
    (:func:`check_reusable`)."""
    want = {k: arm_fingerprint(manifest["config"], k.policy, k.arm) for k in todo if k.policy not in cfg.server_map}
    found: Dict[EpisodeKey, Dict[str, Any]] = {}
    summary = []
    for run, (theirs, text) in zip(runs, _checked(manifest, runs)):
        run = Path(run)
        served = {e.partition("=")[0] for e in theirs.get("config", {}).get("servers", [])}
        changed = changed_checkpoints(manifest, theirs)
        fingerprints: Dict[Tuple[str, str], str] = {}
        n = stale = 0
        for line in parse_lines(text, run):
            rec = json.loads(line)
            key = EpisodeKey.of(rec)
            if key not in want or key in found or rec.get("error") or key.policy in served:
                continue
            if any(c in changed for c in reads(key)):  # made with another checkpoint: run again
                stale += 1
                continue
            pa = (key.policy, key.arm)
            if pa not in fingerprints:
                fingerprints[pa] = arm_fingerprint(theirs.get("config", {}), *pa)
            if fingerprints[pa] == want[key]:
                found[key] = rec
                n += 1
        moved = differences(manifest.get("machine", {}), theirs.get("machine", {}))
        summary.append({"run": str(run), "config_hash": theirs.get("config_hash"), "episodes": n,
                        **({"changed_checkpoints": changed, "not_reused": stale} if changed else {}),
                        **({"machine_differs": moved} if moved else {})})
    return [found[k] for k in todo if k in found], summary


__all__ = ["UNREAD_BY_EPISODES", "UNREAD_BY_ARM", "arm_fingerprint", "changed_checkpoints", "check_reusable", "reads", "reusable"]
