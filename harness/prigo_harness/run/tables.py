"""Tables and plots of a run folder, and ``python -m prigo_harness tables``.

The tables (CSV, Markdown, JSON) are built by the Rust core from ``records.jsonl``
(``rust/core/src/report/tables.rs``); the plots by :mod:`prigo_harness.run.plots`.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path
from typing import List, Optional

from .. import _core
from ..cli import command_parser
from ..errors import PriGoError
from ..suite_kinds import KINDS
from .records import MANIFEST, RECORDS, check_sealed, parse_lines, run_records_text


def write_tables(out: Path) -> str:
    """Writes ``<out>/tables`` from ``<out>/records.jsonl`` (or, where only that is
    shipped, ``records.jsonl.gz``); returns the Markdown."""
    records = out / RECORDS
    if not records.exists() and (out / (RECORDS + ".gz")).exists():
        with tempfile.TemporaryDirectory() as tmp:  # the core reads a file
            (Path(tmp) / RECORDS).write_text(run_records_text(out))
            return _write(out, Path(tmp) / RECORDS)
    if records.exists():
        check_sealed(out, records.read_text())
    return _write(out, records)


def reuse_note(out: Path) -> str:
    """A section saying which records came from other runs (``run --reuse``; the manifest's
    ``reused_from``), whose timings were measured there; '' for a run without any."""
    try:
        reused = json.loads((out / MANIFEST).read_text()).get("reused_from", [])
    except (OSError, json.JSONDecodeError):
        return ""
    if not reused:
        return ""
    runs = "; ".join(f"{e['run']} ({e['episodes']})" for e in reused)
    return (f"\n## Reused records\n\n{sum(e['episodes'] for e in reused)} records were taken from other runs "
            f"(`run --reuse`): {runs}. Their outcomes are these episodes' (same key, and the same config for what "
            "reaches their arm); their `wall_s` and `sample_ms` were measured in those runs, so the overhead table "
            "above compares timings of different runs. Time overhead from a run without `--reuse`.\n")


def primary_of(out: Path) -> Optional[List[str]]:
    """The primary comparisons a run named before it ran (its manifest's ``primary``, else
    its config's), or None (the paper's, :data:`~prigo_harness.vocabulary.DEFAULT_PRIMARY`)."""
    try:
        man = json.loads((out / MANIFEST).read_text())
    except (OSError, json.JSONDecodeError):
        return None
    named = man.get("primary", man.get("config", {}).get("primary"))
    return list(named) if named else None


def kind_tables(records: Path, tables: Path) -> str:
    """The sections of the suite kinds' own tables (:attr:`SuiteKind.tables`) for the kinds
    the records hold, written into ``tables``; '' when none has any."""
    rows = [json.loads(line) for line in parse_lines(records.read_text(), records)]
    suites = {r.get("suite") for r in rows}
    sections = [k.load(k.tables)(rows, tables) for k in KINDS if k.tables and suites & set(k.suites)]
    return "\n".join(s for s in sections if s)


def _write(out: Path, records: Path) -> str:
    md_text = _core.write_tables(str(records), str(out / "tables"), primary_of(out))
    # Beside the core's tables, in its tables.md too.
    extra = [s for s in (kind_tables(records, out / "tables"), reuse_note(out)) if s]
    if extra:
        md_text = md_text.rstrip("\n") + "\n\n" + "\n".join(s.strip("\n") + "\n" for s in extra)
        (out / "tables" / "tables.md").write_text(md_text)
    try:
        from .plots import plot_all
    except ImportError:  # matplotlib is optional for the tables themselves
        return md_text
    plot_all(out, records)
    return md_text


def main(argv: Optional[List[str]] = None) -> int:
    """`python -m prigo_harness tables RUN_DIR`: re-render tables and plots from records;
    `tables RUN RUN ... --out DIR`: one table of runs that differ only in init states or
    seeds (:mod:`prigo_harness.run.merge`);
    `tables --trend DIR`: the nightly trend over DIR's run folders (:mod:`prigo_harness.run.trend`)."""
    p = command_parser("tables")
    p.add_argument("run", nargs="*", help="run folder holding records.jsonl; several: merged into --out first")
    p.add_argument("--out", metavar="DIR", help="with several run folders: the merged folder (records, manifest, tables)")
    p.add_argument("--trend", metavar="DIR", help="folder of nightly run folders (e.g. results/nightly): trend.md, .csv, .png")
    p.add_argument("--alpha", type=float, default=0.05, help="significance level of the night-to-night flags (--trend)")
    a = p.parse_args(argv)
    if bool(a.run) == (a.trend is not None):
        p.error("give either run folders or --trend DIR")
    if len(a.run) > 1 and a.out is None:
        p.error("several run folders merge into --out DIR")
    if len(a.run) == 1 and a.out is not None:
        p.error("--out is for merging several run folders")
    try:
        if a.trend is not None:
            from .trend import write_trend

            print(write_trend(Path(a.trend), a.alpha))
            print(f"trend.md, trend.csv, trend.png, index.html: {a.trend}", file=sys.stderr)
        elif len(a.run) > 1:
            from .merge import merge_runs

            merged = merge_runs([Path(r) for r in a.run], Path(a.out))
            print(f"merged {len(a.run)} runs: init states {merged['init_states'][0]}..{merged['init_states'][-1]}, "
                  f"seeds {merged['seeds']} -> {a.out}", file=sys.stderr)
            print(write_tables(Path(a.out)))
        else:
            print(write_tables(Path(a.run[0])))
    except PriGoError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0
