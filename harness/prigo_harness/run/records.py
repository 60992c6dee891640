"""The run folder: ``manifest.json`` (written first) and ``records.jsonl`` (one JSON
object per episode, flushed and fsynced as it lands).

A killed writer can leave a torn last line; :func:`open_records` cuts it off before
appending, so a resumed run never glues a record onto half of another.

Every line follows the core's record schema (version ``_core.RECORD_SCHEMA_VERSION``,
written into the manifest), checked when it is written and when it is read.

Example:
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> key = {"suite": "libero_goal", "task": 0, "init_state": 0, "seed": 0, "policy": "fp",
    ...        "arm": "nopg", "taxonomy": "full", "chain": None}
    >>> w = RecordsWriter(d / "records.jsonl")
    >>> w.write({**key, "success": True, "steps": 12, "chunks": 2, "sample_ms": 14.0,
    ...          "label_hist": [0, 0, 0, 12, 0, 0, 0, 0], "timeline": {"labels": [3] * 12, "panet": []},
    ...          "wall_s": 0.5})
    >>> w.write({**key, "init_state": 1, "success": True, "stepz": 12}); w.close()
    >>> [(r["init_state"], r.get("success"), r.get("error", {}).get("type")) for r in read_records(d / "records.jsonl")]
    [(0, True, None), (1, None, 'RecordSchemaError')]
"""

from __future__ import annotations

import gzip
import hashlib
import json
import os
from pathlib import Path
from typing import Any, Dict, List

from .. import _core
from ..errors import RecordsError

MANIFEST = "manifest.json"
RECORDS = "records.jsonl"


def write_json_atomic(path: Path, data: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "w") as f:
        json.dump(data, f, indent=2, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())
    tmp.replace(path)


def parse_lines(text: str, where: Path) -> List[str]:
    """The kept lines of a records text (the core's :func:`parse_records`), its errors
    naming ``where`` as well as the line."""
    try:
        return _core.parse_records(text)
    except RecordsError as e:
        raise RecordsError(f"{where}: {e}") from None


def read_records(path: Path) -> List[Dict[str, Any]]:
    """The records of a file as the tables see them (the core's schema,
    ``rust/core/src/report/records.rs``): a torn last line is ignored, a later record of
    the same key replaces an earlier one, and a bad line in the middle is a RecordsError
    naming the line and the field."""
    if not path.exists():
        return []
    return [json.loads(line) for line in parse_lines(path.read_text(), path)]


def _records_text(run: Path) -> str:
    plain, packed = run / RECORDS, run / (RECORDS + ".gz")
    if plain.exists():
        return plain.read_text()
    if packed.exists():
        return gzip.decompress(packed.read_bytes()).decode()
    raise RecordsError(f"{run}: neither {RECORDS} nor {RECORDS}.gz")


def records_digest(text: str) -> Dict[str, Any]:
    """The manifest's ``records_digest`` of a records text: its lines and their SHA-256
    (the same for ``records.jsonl`` and its gzipped copy)."""
    return {"lines": text.count("\n"), "sha256": hashlib.sha256(text.encode()).hexdigest()}


def seal_records(run: Path) -> None:
    """Writes the digest of ``run``'s records into its manifest: done when a run (or a
    merge) has written its last record, dropped when ``--resume`` appends again."""
    path = run / MANIFEST
    man = json.loads(path.read_text())
    man["records_digest"] = records_digest(_records_text(run))
    write_json_atomic(path, man)


def check_sealed(run: Path, text: str) -> None:
    """RecordsError when ``run``'s manifest seals records (``records_digest``) that are not
    ``text``: a manifest and tables copied beside the records of another run (as once
    happened to a committed table, whose reused records then stood for checkpoints that
    never made them). A run still running, or from before the seal, has none to check."""
    try:
        sealed = json.loads((run / MANIFEST).read_text()).get("records_digest")
    except (OSError, json.JSONDecodeError):
        return
    if sealed is None:
        return
    if not (isinstance(sealed, dict) and isinstance(sealed.get("lines"), int) and isinstance(sealed.get("sha256"), str)):
        raise RecordsError(f"{run}: its manifest's records_digest is not {{'lines': int, 'sha256': str}}: {json.dumps(sealed)[:200]}")
    found = records_digest(text)
    if found != sealed:
        raise RecordsError(
            f"{run}: its records are not the ones its manifest sealed when the run finished ({sealed['lines']} lines, "
            f"sha256 {sealed['sha256'][:16]}; found {found['lines']}, {found['sha256'][:16]}): records.jsonl(.gz) was "
            "replaced or edited after the run; restore them or rerun it (nothing was read)")


def run_records_text(run: Path) -> str:
    """The records of a run folder as text: ``records.jsonl``, else its gzipped copy
    ``records.jsonl.gz`` (how results/ ships large runs), checked against the manifest's
    seal (:func:`check_sealed`)."""
    text = _records_text(run)
    check_sealed(run, text)
    return text


def read_run_records(run: Path) -> List[Dict[str, Any]]:
    """:func:`read_records` of a run folder, shipped plain or gzipped."""
    return [json.loads(line) for line in parse_lines(run_records_text(run), run)]


def open_records(path: Path) -> None:
    """Truncates `path` after its last complete line (a no-op on a clean file)."""
    if not path.exists():
        return
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    if end != len(data):
        with open(path, "r+b") as f:
            f.truncate(end)


class RecordsWriter:
    """Appends records durably: each line is flushed and fsynced before `write` returns."""

    def __init__(self, path: Path) -> None:
        open_records(path)
        self.path = path
        self._f = open(path, "a")

    def write(self, record: Dict[str, Any]) -> None:
        """Writes ``record``, checked against the core's schema first; a record that
        breaks it (a bug, not bad luck) is written as an error record of its key
        instead, so the run keeps going and the fault is in the table."""
        line = json.dumps(record, sort_keys=True)
        try:
            _core.check_record(line)
        except RecordsError as e:
            keys = ("suite", "task", "init_state", "seed", "policy", "arm", "taxonomy", "chain")
            bad = {k: record.get(k) for k in keys}
            bad.update(error={"type": "RecordSchemaError", "message": str(e), "traceback": line[:4000]}, wall_s=float(record.get("wall_s", 0.0)))
            line = json.dumps(bad, sort_keys=True)
        self._f.write(line + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()

