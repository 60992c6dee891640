"""`tables --trend`: nightly trend tables over synthetic run folders written the way the
runner writes them; a significant change is flagged, an unchanged night is not."""

import csv
import json

import pytest

from prigo_harness.run.records import MANIFEST, RECORDS, RecordsWriter, write_json_atomic
from prigo_harness.run.episodes import EpisodeKey
from prigo_harness.run.tables import main as tables_main
from prigo_harness._core import fisher_exact, mcnemar_exact, welch_z_p


def write_night(root, name, outcomes, config_hash="abc123", errors=()):
    """outcomes: {(suite, policy, arm, taxonomy): [outcome per unit]}; a unit is an
    init state of task 0 (libero) or a chain (chains)."""
    run = root / name
    run.mkdir(parents=True)
    write_json_atomic(run / MANIFEST, {"config_hash": config_hash, "created": f"{name}T02:00:00+00:00"})
    w = RecordsWriter(run / RECORDS)
    for (suite, policy, arm, tax), values in outcomes.items():
        for i, v in enumerate(values):
            chain = i if suite == "chains" else None
            key = EpisodeKey(suite, 0, 0 if chain is not None else i, 0, policy, arm, tax, chain)
            rec = {**key.as_dict(), "steps": 24, "chunks": 3, "sample_ms": 10.0, "wall_s": 1.0}
            rec["completed" if suite == "chains" else "success"] = v if suite == "chains" else bool(v)
            w.write(rec)
    for suite, policy, arm, tax in errors:
        key = EpisodeKey(suite, 0, 999, 0, policy, arm, tax)
        w.write({**key.as_dict(), "error": {"type": "RuntimeError", "message": "x", "traceback": ""}, "wall_s": 0.1})
    w.close()


NOPG = ("libero_goal", "fp", "nopg", "full")
PG = ("libero_goal", "fp", "pg", "full")
CH_NOPG = ("chains", "fp", "nopg", "full")
CH_PG = ("chains", "fp", "pg", "full")


@pytest.fixture
def nightly(tmp_path):
    root = tmp_path / "nightly"
    nopg = [i % 2 for i in range(40)]             # 20/40
    pg1 = [1] * 30 + [0] * 10                      # 30/40
    pg2 = [1] * 38 + [0] * 2                       # 8 episodes flip up: McNemar p = 2/2^8
    ch_nopg = [i % 4 for i in range(30)]
    ch_pg1 = [1] * 30
    ch_pg2 = [1] * 8 + [4] * 22                    # 22 chains longer, none shorter
    write_night(root, "2026-12-01", {NOPG: nopg, PG: pg1, CH_NOPG: ch_nopg, CH_PG: ch_pg1})
    write_night(root, "2026-12-02", {NOPG: nopg, PG: pg2, CH_NOPG: ch_nopg, CH_PG: ch_pg2}, errors=[NOPG])
    # Fewer init states: other episode keys, so unpaired; 10/20 is no change from 20/40.
    write_night(root, "2026-12-03", {NOPG: nopg[:20], PG: pg2[:20], CH_NOPG: ch_nopg, CH_PG: ch_pg2}, config_hash="def456")
    (root / "notes").mkdir()  # a folder without records is not a night
    return root


def rows(root):
    with open(root / "trend.csv") as f:
        return {(r["night"], r["suite"], r["arm"]): r for r in csv.DictReader(f)}


def test_flags_a_significant_change_and_not_an_unchanged_night(nightly, capsys):
    assert tables_main(["--trend", str(nightly)]) == 0
    r = rows(nightly)
    assert {k[0] for k in r} == {"2026-12-01", "2026-12-02", "2026-12-03"}
    # libero: noPG unchanged (paired, p = 1), PG up 8 of 8 changed pairs.
    assert r[("2026-12-02", "libero_goal", "nopg")]["flag"] == ""
    assert float(r[("2026-12-02", "libero_goal", "nopg")]["prev_p"]) == 1.0
    pg = r[("2026-12-02", "libero_goal", "pg/full")]
    assert pg["flag"] == "up" and pg["prev_test"] == "McNemar"
    assert float(pg["prev_p"]) == pytest.approx(2 / 2**8)
    assert float(pg["value"]) == pytest.approx(95.0)
    # the PG - noPG difference per night, in percentage points
    assert float(r[("2026-12-01", "libero_goal", "pg/full")]["pg_minus_nopg"]) == pytest.approx(25.0)
    assert float(r[("2026-12-02", "libero_goal", "pg/full")]["pg_minus_nopg"]) == pytest.approx(45.0)
    # an error record is counted apart, not in the rate
    assert r[("2026-12-02", "libero_goal", "nopg")]["errors"] == "1"
    assert r[("2026-12-02", "libero_goal", "nopg")]["n"] == "40"
    # other keys on night 3: unpaired, and 10/20 vs 20/40 is no change
    n3 = r[("2026-12-03", "libero_goal", "nopg")]
    assert n3["prev_test"] == "Fisher, unpaired" and n3["flag"] == "" and float(n3["prev_p"]) == pytest.approx(1.0)
    # chains: average length, sign test
    ch = r[("2026-12-02", "chains", "pg/full")]
    assert ch["metric"] == "avg_len" and ch["prev_test"] == "sign test" and ch["flag"] == "up"
    assert float(ch["value"]) == pytest.approx((8 + 4 * 22) / 30)
    assert r[("2026-12-02", "chains", "nopg")]["flag"] == ""
    assert r[("2026-12-01", "libero_goal", "nopg")]["prev_test"] == ""  # nothing before night 1

    md = (nightly / "trend.md").read_text()
    assert md.startswith("# Nightly trend") and "# Nightly trend" in capsys.readouterr().out
    assert "**▲ p=0.008** (McNemar)" in md and "(unpaired)" in md
    assert "`def456` (changed)" in md
    assert "| fp | pg/full − nopg (pp) | +25.0 | +45.0 |" in md
    assert "## chains: average chain length" in md
    assert (nightly / "trend.png").stat().st_size > 1000


def test_a_wilson_interval_from_the_core(nightly):
    from prigo_harness._core import wilson_interval

    tables_main(["--trend", str(nightly)])
    r = rows(nightly)[("2026-12-01", "libero_goal", "nopg")]
    lo, hi = wilson_interval(20, 40)
    assert float(r["lo"]) == pytest.approx(100 * lo, abs=1e-3) and float(r["hi"]) == pytest.approx(100 * hi, abs=1e-3)


def test_bad_input_is_exit_2(tmp_path):
    assert tables_main(["--trend", str(tmp_path / "missing")]) == 2
    (tmp_path / "empty").mkdir()
    assert tables_main(["--trend", str(tmp_path / "empty")]) == 2
    with pytest.raises(SystemExit) as e:
        tables_main([])  # neither a run folder nor --trend
    assert e.value.code == 2


def test_exact_tests_match_reference_values():
    assert mcnemar_exact(1, 6) == pytest.approx(0.125) and mcnemar_exact(0, 0) == 1.0
    assert mcnemar_exact(5, 5) == 1.0 and mcnemar_exact(0, 10) == pytest.approx(2 / 1024)
    assert mcnemar_exact(400, 600) < 1e-9  # thousands of pairs, no underflow
    # SciPy's fisher_exact (two-sided) on the same tables
    assert fisher_exact(9, 10, 2, 10) == pytest.approx(0.005477494641581329)
    assert fisher_exact(3, 3, 0, 3) == pytest.approx(0.1)
    assert fisher_exact(500, 1000, 500, 1000) == pytest.approx(1.0)
    assert welch_z_p([1, 2, 3, 4], [1, 2, 3, 4]) == pytest.approx(1.0)
    assert welch_z_p([0.0] * 5 + [1.0] * 5, [4.0] * 5 + [5.0] * 5) < 1e-6
