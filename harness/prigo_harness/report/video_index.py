"""Where a run folder's report lives and the index of its videos (``report/videos.json``):
what the replays write and the HTML report reads, so neither imports the other."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict, List

from ..run.records import write_json_atomic

REPORT_DIR = "report"
VIDEO_DIR = "videos"
VIDEO_INDEX = "videos.json"


def update_index(run: Path, summaries: List[Dict[str, Any]]) -> None:
    """Merges ``summaries`` into ``report/videos.json`` (one entry per video file)."""
    path = run / REPORT_DIR / VIDEO_INDEX
    entries = {e["video"]: e for e in (json.loads(path.read_text()) if path.exists() else [])}
    entries.update({s["video"]: s for s in summaries if "video" in s})
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, sorted(entries.values(), key=lambda e: e["video"]))


def read_index(run: Path) -> List[Dict[str, Any]]:
    """The entries of ``report/videos.json`` (none before the first video)."""
    path = run / REPORT_DIR / VIDEO_INDEX
    return json.loads(path.read_text()) if path.exists() else []
