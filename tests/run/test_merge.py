"""`tables RUN RUN --out DIR`: runs that cover different init states merge into the run
that covers them all, and nothing else merges."""

import gzip
import json
import shutil

import pytest
from conftest import measured, run_args

from prigo_harness.errors import RecordsError
from prigo_harness.run.merge import merge_runs
from prigo_harness.run.records import RECORDS, read_records
from prigo_harness.run.runner import main
from prigo_harness.run.tables import main as tables_main


@pytest.fixture(scope="module")
def second_state(tmp_path_factory, checkpoints):
    """The reference config on init state 1 only (the serial run has init state 0)."""
    out = tmp_path_factory.mktemp("state1")
    assert main(run_args(out, checkpoints, "--workers", "1", "--first-init-state", "1")) == 0
    return out


def test_merged_halves_equal_the_run_of_both_states(serial_run, second_state, checkpoints, tmp_path):
    # One half shipped gzipped, as results/ keeps records.
    packed = tmp_path / "packed"
    shutil.copytree(serial_run, packed)
    (packed / (RECORDS + ".gz")).write_bytes(gzip.compress((packed / RECORDS).read_bytes()))
    (packed / RECORDS).unlink()
    assert tables_main([str(packed), str(second_state), "--out", str(tmp_path / "merged")]) == 0
    assert tables_main([str(packed)]) == 0 and (packed / "tables" / "success.png").exists()  # a shipped run re-renders
    merged = read_records(tmp_path / "merged" / RECORDS)
    assert sorted({r["init_state"] for r in merged}) == [0, 1] and len(merged) == 8
    assert main(run_args(tmp_path / "both", checkpoints, "--workers", "1", "--episodes", "2")) == 0
    assert measured(merged) == measured(read_records(tmp_path / "both" / RECORDS))
    man = json.loads((tmp_path / "merged" / "manifest.json").read_text())
    assert man["init_states"] == [0, 1] and [m["init_states"] for m in man["merged_from"]] == [[0], [1]]
    assert "Success rate" in (tmp_path / "merged" / "tables" / "tables.md").read_text()


def test_other_experiments_and_shared_keys_do_not_merge(serial_run, second_state, checkpoints, tmp_path, capsys):
    other = tmp_path / "eta"
    assert main(run_args(other, checkpoints, "--workers", "1", "--first-init-state", "1", "--guidance", "eta=0.7")) == 0
    with pytest.raises(RecordsError, match=r"not one experiment: config\.guidance\.eta: 0\.05 vs 0\.7"):
        merge_runs([serial_run, other], tmp_path / "m1")
    twin = tmp_path / "twin"
    shutil.copytree(serial_run, twin)
    with pytest.raises(RecordsError, match="both recorded"):
        merge_runs([serial_run, twin], tmp_path / "m2")
    assert not (tmp_path / "m2").exists() and not (tmp_path / "m1").exists()
    # The CLI: a typed refusal, exit 2, nothing written; and --out is required for several runs.
    assert tables_main([str(serial_run), str(twin), "--out", str(tmp_path / "m3")]) == 2
    assert "both recorded" in capsys.readouterr().err and not (tmp_path / "m3").exists()
    with pytest.raises(SystemExit):
        tables_main([str(serial_run), str(second_state)])
    with pytest.raises(RecordsError, match="must not be one of the runs"):
        merge_runs([serial_run, second_state], serial_run)


def test_success_plot_keeps_oracle_apart_and_takes_full_rates(tmp_path, monkeypatch):
    # n = 100 with 0 and 100 successes: Wilson's ends equal the rate up to rounding (a
    # negative error bar made matplotlib raise on results/paper's merged Table 1).
    from prigo_harness.run import plots

    base = {"suite": "libero_goal", "task": 0, "seed": 0, "policy": "fp", "taxonomy": "full", "chain": None}
    recs = [{**base, "init_state": i, "arm": arm, "success": ok}
            for i in range(100) for arm, ok in (("nopg", False), ("pg", True), ("oracle", i < 50))]
    import matplotlib.axes

    seen, original = [], matplotlib.axes.Axes.bar

    def bar(self, xs, ys, *args, label=None, **kwargs):  # the real bar, watched
        seen.append((label, list(ys)))
        return original(self, xs, ys, *args, label=label, **kwargs)

    monkeypatch.setattr(matplotlib.axes.Axes, "bar", bar)
    assert plots.plot_success(recs, tmp_path / "success.png") and (tmp_path / "success.png").stat().st_size > 0
    assert sorted(seen) == [("fp nopg", [0.0]), ("fp oracle/full", [50.0]), ("fp pg/full", [100.0])]
