"""The manifest's ``machine`` entry: the CPU a run's floats came from. A run resumed or
reused on another CPU is not refused but said so, and the manifest keeps both CPUs."""

import json
import shutil

from conftest import run_args

from prigo_harness.run.machine import COMPARED, differences, machine
from prigo_harness.run.records import RECORDS, read_records
from prigo_harness.run.runner import main


def other_cpu(run):
    """Rewrites ``run``'s manifest as if it had run on a CPU without AVX-512 and with
    another L1d; returns that entry."""
    path = run / "manifest.json"
    man = json.loads(path.read_text())
    man["machine"] = {**man["machine"], "cpu": "Other CPU", "simd": ["sse4_2", "avx", "avx2", "fma"],
                      "caches": {**man["machine"]["caches"], "L1d": "32K"}}
    path.write_text(json.dumps(man))
    return man["machine"]


def test_the_manifest_names_this_cpu(serial_run):
    here = json.loads((serial_run / "manifest.json").read_text())["machine"]
    assert here == machine() and here["cores"] >= 1 and here["arch"]
    assert differences(here, here) == [] and differences(here, {}) == []
    there = {**here, "simd": here["simd"] + ["not_a_flag"], "cores": here["cores"] + 1}
    assert differences(here, there) == [f"simd: {there['simd']} -> {here['simd']}"]  # cores is context only
    assert set(COMPARED) <= set(here)


def test_a_run_resumed_on_another_cpu_warns_and_keeps_both(serial_run, checkpoints, tmp_path, capsys):
    run = tmp_path / "moved"
    shutil.copytree(serial_run, run)
    there = other_cpu(run)
    assert main(run_args(run, checkpoints, "--workers", "1", "--resume")) == 0
    err = capsys.readouterr().err
    assert "was started on another CPU (cpu: Other CPU ->" in err and "simd:" in err and "caches:" in err
    man = json.loads((run / "manifest.json").read_text())
    assert man["machine"] == there and man["resumed_on"] == [machine()]
    assert len(read_records(run / RECORDS)) == len(read_records(serial_run / RECORDS))
    # Resumed again on this CPU: still another CPU than the one it started on, said again.
    assert main(run_args(run, checkpoints, "--workers", "1", "--resume")) == 0
    assert "was started on another CPU" in capsys.readouterr().err
    assert json.loads((run / "manifest.json").read_text())["resumed_on"] == [machine()]  # listed once


def test_records_reused_from_another_cpu_are_taken_with_a_warning(serial_run, checkpoints, tmp_path, capsys):
    theirs = tmp_path / "theirs"
    shutil.copytree(serial_run, theirs)
    other_cpu(theirs)
    out = tmp_path / "reused"
    assert main(run_args(out, checkpoints, "--workers", "1", "--reuse", str(theirs))) == 0
    err = capsys.readouterr().err
    assert "reuse: 4 episode(s) from" in err and f"warning: reuse: {theirs} ran on another CPU (cpu: Other CPU" in err
    (entry,) = json.loads((out / "manifest.json").read_text())["reused_from"]
    assert entry["episodes"] == 4 and [d.split(":")[0] for d in entry["machine_differs"]] == ["cpu", "simd", "caches"]
    # From a run on this CPU: no warning, no entry.
    assert main(run_args(tmp_path / "same", checkpoints, "--workers", "1", "--reuse", str(serial_run))) == 0
    assert "another CPU" not in capsys.readouterr().err
    (entry,) = json.loads((tmp_path / "same" / "manifest.json").read_text())["reused_from"]
    assert "machine_differs" not in entry
