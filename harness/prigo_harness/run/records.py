"""The run folder: ``manifest.json`` (written first) and ``records.jsonl`` (one JSON
object per episode, flushed and fsynced as it lands).

A killed writer can leave a torn last line; :func:`open_records` cuts it off before
appending, so a resumed run never glues a record onto half of another.

Example:
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> w = RecordsWriter(d / "records.jsonl")
    >>> w.write({"suite": "libero_goal", "success": True}); w.close()
    >>> read_records(d / "records.jsonl")[0]["success"]
    True
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Dict, List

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


def read_records(path: Path) -> List[Dict[str, Any]]:
    """Complete records of a file (a torn last line is ignored); a bad line in the middle
    is a RecordsError naming it."""
    if not path.exists():
        return []
    lines = path.read_text().split("\n")
    out = []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError as e:
            if i == len(lines) - 1:
                break
            raise RecordsError(f"{path}:{i + 1}: not a JSON record ({e})") from None
    return out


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
        self._f.write(json.dumps(record, sort_keys=True) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())

    def close(self) -> None:
        self._f.close()
