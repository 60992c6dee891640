"""A finished run seals its records in its manifest (`records_digest`): records that are not
the sealed ones are refused by every reader of a run folder (`--reuse`, `tables`, merges),
a `--resume` that appends again seals anew, and a gzipped copy is the same records."""

import gzip
import json
import shutil

import pytest

from conftest import run_args

from prigo_harness.errors import RecordsError
from prigo_harness.run.merge import merge_runs
from prigo_harness.run.records import MANIFEST, RECORDS, records_digest, run_records_text
from prigo_harness.run.runner import main
from prigo_harness.run.tables import write_tables


def manifest(run):
    return json.loads((run / MANIFEST).read_text())


def test_a_finished_run_is_sealed_and_a_gzipped_copy_reads_the_same(serial_run, tmp_path):
    text = (serial_run / RECORDS).read_text()
    assert manifest(serial_run)["records_digest"] == records_digest(text)
    assert records_digest(text)["lines"] == text.count("\n") > 0
    shipped = tmp_path / "shipped"  # as results/ ships a run: the records gzipped
    shipped.mkdir()
    shutil.copy(serial_run / MANIFEST, shipped / MANIFEST)
    (shipped / (RECORDS + ".gz")).write_bytes(gzip.compress(text.encode()))
    assert run_records_text(shipped) == text
    assert "Success" in write_tables(shipped)


def test_records_other_than_the_sealed_ones_are_refused(serial_run, checkpoints, tmp_path, capsys):
    stale = tmp_path / "stale"
    shutil.copytree(serial_run, stale)
    lines = (stale / RECORDS).read_text().splitlines(keepends=True)
    (stale / RECORDS).write_text("".join(lines[:-1]))  # another run's records: one episode fewer
    with pytest.raises(RecordsError, match="not the ones its manifest sealed"):
        run_records_text(stale)
    with pytest.raises(RecordsError, match="not the ones its manifest sealed"):
        write_tables(stale)
    with pytest.raises(RecordsError, match="not the ones its manifest sealed"):
        merge_runs([stale, serial_run], tmp_path / "merged")  # read first, before the shared keys
    # --reuse exits 2 before writing anything.
    out = tmp_path / "out"
    assert main(run_args(out, checkpoints, "--workers", "1", "--arms", "nopg,pg,oracle", "--reuse", str(stale))) == 2
    assert "not the ones its manifest sealed" in capsys.readouterr().err
    assert not out.exists()
    # An edited record of the same count is caught as well.
    edited = lines[0].replace('"success": true', '"success": false') if '"success": true' in lines[0] \
        else lines[0].replace('"success": false', '"success": true')
    (stale / RECORDS).write_text("".join([edited, *lines[1:]]))
    with pytest.raises(RecordsError, match="not the ones its manifest sealed"):
        run_records_text(stale)
    # A seal that is not one is a typed error too, not a KeyError.
    man = manifest(stale)
    man["records_digest"] = "abc"
    (stale / MANIFEST).write_text(json.dumps(man))
    with pytest.raises(RecordsError, match="records_digest is not"):
        run_records_text(stale)


def test_a_resume_that_appends_seals_anew(serial_run, checkpoints, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(serial_run, run)
    lines = (run / RECORDS).read_text().splitlines(keepends=True)
    (run / RECORDS).write_text("".join(lines[:-1]))  # as if killed before its last episode
    man = manifest(run)
    man.pop("records_digest")  # a killed run was never sealed
    (run / MANIFEST).write_text(json.dumps(man))
    assert main(run_args(run, checkpoints, "--workers", "1", "--resume")) == 0
    text = (run / RECORDS).read_text()
    assert text.count("\n") == len(lines) and manifest(run)["records_digest"] == records_digest(text)
    # Resuming a sealed run drops the seal while it appends; with nothing to run it seals the same records.
    assert main(run_args(run, checkpoints, "--workers", "1", "--resume")) == 0
    assert manifest(run)["records_digest"] == records_digest((run / RECORDS).read_text())
