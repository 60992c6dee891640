"""The core's episode-record schema through the bindings: `check_record` on single lines
and `parse_records` on whole files, including every records file committed under
results/."""

import json
from pathlib import Path

import pytest

from prigo_harness import _core, errors

ROOT = Path(__file__).resolve().parents[2]

KEY = {"suite": "libero_goal", "task": 3, "init_state": 0, "seed": 0, "policy": "dp", "arm": "pg", "taxonomy": "full", "chain": None}
GOOD = {
    **KEY,
    "success": True,
    "steps": 24,
    "chunks": 3,
    "sample_ms": 10.5,
    "label_hist": [1, 2, 3, 4, 5, 6, 2, 1],
    "timeline": {"labels": [0, 3, 3], "panet": [0, 3, 4]},
    "confusion": [[1 if i == j else 0 for j in range(8)] for i in range(8)],
    "loss_before": 1.2,
    "loss_after": 1.1,
    "wall_s": 2.5,
}


def line(**changes):
    rec = {**GOOD, **changes}
    return json.dumps({k: v for k, v in rec.items() if v is not ...}, sort_keys=True)


def refused(text, match):
    with pytest.raises(errors.RecordsError, match=match):
        _core.check_record(text)


def test_constants():
    assert _core.RECORD_SCHEMA_VERSION == 1
    assert _core.CHAIN_LENGTH == 5


def test_good_records_pass():
    assert _core.check_record(line()) is None
    chain = line(suite="chains", task=0, chain=4, success=..., completed=5, confusion=...)
    assert _core.check_record(chain) is None
    # An error record: the key, the error and the wall time only.
    err = json.dumps({**KEY, "error": {"type": "RuntimeError", "message": "boom", "traceback": "Traceback ..."}, "wall_s": 0.1})
    assert _core.check_record(err) is None
    # The runner's minimal outcome record (no statistics) is valid too.
    assert _core.check_record(json.dumps({**KEY, "success": False})) is None


def test_bad_records_name_the_field():
    refused(line(sucess=True), "unknown field `sucess`")
    refused(line(label_hist=[1] * 7), r"field `label_hist`: expected 8")
    refused(line(confusion=[[0] * 8] * 7), r"field `confusion`")
    refused(line(completed=2), "`success` and `completed` are both set")
    refused(line(success=..., completed=6, suite="chains", chain=0), r"field `completed`: 6 exceeds the chain length 5")
    refused(line(success=...), "no outcome")
    refused(line(sample_ms=float("nan")), r"field `sample_ms`: NaN")
    refused(line(wall_s=float("-inf")), r"field `wall_s`: Infinity")
    refused(line(task="3"), r"field `task`: invalid type")
    refused(line(arm="guided"), r"field `arm`")
    refused(line(taxonomy="fulll"), r"field `taxonomy`")
    refused(line(error={"type": "X", "message": "m"}), r"field `error`: missing field `traceback`")
    refused(line()[:-10], "EOF|expected")


def test_parse_keeps_original_lines_drops_a_torn_tail_and_dedupes():
    a, b = line(), line(init_state=1, success=False)
    a2 = line(success=False, wall_s=3.0)
    text = "\n".join([a, b, a2, a[: len(a) // 2]])
    assert _core.parse_records(text) == [a2, b]
    # Followed by a newline, the half line is no longer a torn tail but a bad line.
    with pytest.raises(errors.RecordsError, match="line 4: "):
        _core.parse_records(text + "\n")
    # Another arm or taxonomy is another record.
    c = line(arm="nopg")
    assert _core.parse_records(f"{a}\n{c}\n") == [a, c]
    assert _core.parse_records("") == []


def test_a_bad_middle_line_names_the_line():
    with pytest.raises(errors.RecordsError, match="line 2: "):
        _core.parse_records("\n".join([line(), "not json", line(init_state=1)]))
    with pytest.raises(errors.RecordsError, match=r"line 2: field `label_hist`"):
        _core.parse_records("\n".join([line(), line(init_state=1, label_hist=[0] * 7), line(init_state=2)]))
    # A complete last line that breaks the schema is an error too, not a torn line.
    with pytest.raises(errors.RecordsError, match=r"line 2: field `completed`"):
        _core.parse_records("\n".join([line(), line(success=..., completed=6)]))


def test_committed_records_load():
    import gzip

    # Plain and gzipped (how results/ ships large runs); the Rust twin of this test reads plain files only.
    files = sorted([*ROOT.glob("results/**/records.jsonl"), *ROOT.glob("results/**/records.jsonl.gz")])
    assert any(f.suffix == ".gz" for f in files) and any(f.suffix == ".jsonl" for f in files)
    for f in files:
        text = gzip.decompress(f.read_bytes()).decode() if f.suffix == ".gz" else f.read_text()
        lines = [s for s in text.split("\n") if s.strip()]
        for s in lines:
            _core.check_record(s)
        assert _core.parse_records(text) == lines, f  # no duplicates committed


def test_write_tables_keeps_working(tmp_path):
    recs = tmp_path / "records.jsonl"
    rows = [line(init_state=i, arm=arm, success=(i < 3 or arm == "pg")) for i in range(6) for arm in ("nopg", "pg")]
    recs.write_text("\n".join(rows) + "\n")
    md = _core.write_tables(str(recs), str(tmp_path / "tables"))
    assert "## Success rate" in md and (tmp_path / "tables" / "success.csv").exists()
    recs.write_text("\n".join([rows[0], line(sucess=True), rows[1]]) + "\n")
    with pytest.raises(errors.RecordsError, match=r"records.jsonl: line 2: unknown field `sucess`"):
        _core.write_tables(str(recs), str(tmp_path / "tables"))
