"""One table from several run folders: ``python -m prigo_harness tables RUN RUN ... --out DIR``.

A paired benchmark grows by adding init states (``--first-init-state 5 --init-states 5``
beside a run of 0-4) or seeds, not by rerunning what is done. Runs merge only when they
are the same experiment: every config field but the init-state range and the seeds is
equal, and so are the checkpoints, the protocol (but its seeds), the record schema and
the package versions. A key recorded by two runs is an error, not a silent choice, and so
is any other difference: the message names the field.

Records are read as the tables read them (the core's schema), from ``records.jsonl`` or
its gzipped copy ``records.jsonl.gz`` (how results/ ships them).

Example:
    >>> import json, tempfile, pathlib
    >>> root = pathlib.Path(tempfile.mkdtemp())
    >>> key = {"suite": "libero_goal", "task": 0, "seed": 0, "policy": "fp", "arm": "nopg", "taxonomy": "full", "chain": None}
    >>> rec = {**key, "success": True, "steps": 12, "chunks": 2, "sample_ms": 14.0, "wall_s": 0.5,
    ...        "label_hist": [0, 0, 0, 12, 0, 0, 0, 0], "timeline": {"labels": [3] * 12, "panet": []}}
    >>> for i, first in enumerate((0, 5)):
    ...     d = root / f"run{i}"; d.mkdir()
    ...     config = {"suites": ["libero_goal"], "n_init_states": 5, **({"first_init_state": first} if first else {})}
    ...     _ = (d / "manifest.json").write_text(json.dumps({"config": config, "config_hash": f"h{i}", "record_schema": 1}))
    ...     _ = (d / "records.jsonl").write_text(json.dumps({**rec, "init_state": first}) + "\\n")
    >>> merged = merge_runs([root / "run0", root / "run1"], root / "both")
    >>> [r["init_state"] for r in read_records(root / "both" / "records.jsonl")], merged["init_states"]
    ([0, 5], [0, 1, 2, 3, 4, 5, 6, 7, 8, 9])
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, List, Sequence

from ..errors import RecordsError
from .config import without_later_defaults
from .records import MANIFEST, RECORDS, parse_lines, read_records, records_digest, run_records_text, write_json_atomic

#: Config fields that may differ between merged runs: what a run covers, not how.
COVERAGE_FIELDS = ("n_init_states", "first_init_state", "seeds")
#: The record fields that make an episode's key (``rust/core/src/report/records.rs``).
KEY_FIELDS = ("suite", "task", "init_state", "seed", "policy", "arm", "taxonomy", "chain")


def read_manifest(run: Path) -> Dict[str, Any]:
    """A run folder's manifest; a folder without one, or a bad one, is a RecordsError."""
    path = run / MANIFEST
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise RecordsError(f"{run}: no {MANIFEST}; not a run folder") from None
    except json.JSONDecodeError as e:
        raise RecordsError(f"{path}: not JSON ({e})") from None


def _init_states(config: Dict[str, Any]) -> List[int]:
    first = int(config.get("first_init_state", 0))
    return list(range(first, first + int(config.get("n_init_states", 0))))


def _experiment(man: Dict[str, Any]) -> Dict[str, Any]:
    """What must agree between merged runs: the manifest less coverage, time and runtime."""
    # Manifests written before a field existed lack it; the config's own rule drops it at
    # its default from newer ones too, so such runs still merge.
    config = {k: v for k, v in without_later_defaults(man.get("config", {})).items() if k not in COVERAGE_FIELDS}
    protocol = {k: v for k, v in man.get("protocol", {}).items() if k != "seeds"}
    return {"config": config, "protocol": protocol,
            **{k: man.get(k) for k in ("checkpoints", "record_schema", "versions")}}


def _first_difference(a: Any, b: Any, path: str = "") -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if a.get(k) != b.get(k):
                return _first_difference(a.get(k), b.get(k), f"{path}.{k}" if path else k)
    return f"{path}: {json.dumps(a)} vs {json.dumps(b)}"


def merge_runs(runs: Sequence[Path], out: Path) -> Dict[str, Any]:
    """Writes ``out/records.jsonl`` (every run's records, in run order) and
    ``out/manifest.json`` (the shared experiment plus what each run covered); returns the
    manifest. Raises RecordsError when the runs are not one experiment or share a key."""
    if len(runs) < 2:
        raise RecordsError("merging needs at least two run folders")
    out = Path(out)
    if any(Path(r).resolve() == out.resolve() for r in runs):
        raise RecordsError(f"{out}: the merged folder must not be one of the runs")
    if (out / RECORDS).exists():
        raise RecordsError(f"{out} already holds records; refusing to overwrite a run")
    mans = [read_manifest(Path(r)) for r in runs]
    shared = _experiment(mans[0])
    for run, man in zip(runs[1:], mans[1:]):
        other = _experiment(man)
        if other != shared:
            raise RecordsError(f"{runs[0]} and {run} are not one experiment: {_first_difference(shared, other)}")
    lines: List[str] = []
    seen: Dict[tuple, Path] = {}
    for run in runs:
        for line in parse_lines(run_records_text(Path(run)), Path(run)):
            rec = json.loads(line)
            key = tuple(json.dumps(rec.get(k)) for k in KEY_FIELDS)
            if key in seen:
                raise RecordsError(f"{run} and {seen[key]} both recorded { {k: rec.get(k) for k in KEY_FIELDS} }")
            seen[key] = Path(run)
            lines.append(line)
    init_states = sorted({i for m in mans for i in _init_states(m.get("config", {}))})
    seeds = sorted({s for m in mans for s in m.get("config", {}).get("seeds", [])})
    manifest = {**shared, "init_states": init_states, "seeds": seeds,
                "merged_from": [{"run": str(r), "config_hash": m.get("config_hash"), "created": m.get("created"),
                                 "init_states": _init_states(m.get("config", {})), "seeds": m.get("config", {}).get("seeds"),
                                 **({"machine": m["machine"]} if "machine" in m else {})}
                                for r, m in zip(runs, mans)]}
    text = "".join(line + "\n" for line in lines)
    manifest["records_digest"] = records_digest(text)  # sealed: the merge writes all its records at once
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / MANIFEST, manifest)
    tmp = out / f".{RECORDS}.tmp"
    tmp.write_text(text)
    tmp.replace(out / RECORDS)
    return manifest

