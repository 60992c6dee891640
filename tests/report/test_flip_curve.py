"""`flip-curve`: guided success against the target's accuracy, each row paired by hand."""

import json

import pytest

from prigo_harness.errors import ConfigError
from prigo_harness.report.flip_curve import curve, main


def write_run(run, flip, outcomes, targets=None):
    """libero_goal, fp, 10 tasks x 2 init states; ``outcomes[arm]`` lists the 20 successes,
    ``targets[arm]`` the class the arm was steered to on each of its 4 steps."""
    run.mkdir()
    lines = []
    for arm, ok in outcomes.items():
        for i, s in enumerate(ok):
            r = {"suite": "libero_goal", "task": i % 10, "init_state": i // 10, "seed": 0, "policy": "fp", "arm": arm,
                 "taxonomy": "full", "success": s, "chain": None}
            if targets and arm in targets:
                key = {"oracle": "oracle", "placebo": "placebo", "pg": "panet"}[arm]
                r["timeline"] = {"labels": [1, 1, 3, 3], "panet": [1, 0, 3, 0], key: targets[arm]}
                if arm == "oracle":
                    r["timeline"]["panet"] = [1, 0, 3, 0]
            lines.append(json.dumps(r))
    (run / "records.jsonl").write_text("\n".join(lines) + "\n")
    (run / "manifest.json").write_text(json.dumps({"config": {"oracle_flip": flip}}))


NOPG = [True] * 10 + [False] * 10


def test_rows_pair_with_the_unguided_twins_and_the_placebo(tmp_path, capsys):
    # oracle: wins the 4 pairs 10-13, loses pair 0; placebo: loses pairs 0-2.
    oracle = [False] + [True] * 9 + [True] * 4 + [False] * 6
    placebo = [False] * 3 + [True] * 7 + [False] * 10
    write_run(tmp_path / "f0", 0.0, {"nopg": NOPG, "oracle": oracle, "placebo": placebo},
              {"oracle": [1, 1, 3, 0], "placebo": [2, 1, 5, 5]})
    flipped = [True] * 10 + [True] * 2 + [False] * 8
    write_run(tmp_path / "f1", 1.0, {"nopg": NOPG, "oracle": flipped}, {"oracle": [0, 0, 0, 3]})
    rows, nopg = curve([tmp_path / "f1", tmp_path / "f0"], "fp")
    assert nopg == {"libero_goal": 50.0}
    by = {r.target: r for r in rows}
    assert [r.target for r in rows] == ["oracle, flip 0", "oracle, flip 1", "placebo"]
    o = by["oracle, flip 0"]
    assert o.success == (13, 20) and (o.vs_nopg["won"], o.vs_nopg["lost"]) == (4, 1)
    # oracle vs placebo: oracle won pairs 1, 2 (placebo lost them) and 10-13; lost none.
    assert (o.vs_placebo["won"], o.vs_placebo["lost"]) == (6, 0)
    assert o.followed == (3 * 20, 4 * 20)  # labels 1 1 3 3 vs targets 1 1 3 0
    # PANet's online accuracy from the unflipped oracle arm: panet 1 0 3 0 vs oracle 1 1 3 0.
    assert o.accuracy == "100% (by construction)"
    f = by["oracle, flip 1"]
    assert f.success == (12, 20) and (f.vs_nopg["won"], f.vs_nopg["lost"]) == (2, 0) and f.vs_placebo is None
    assert f.followed == (20, 80) and f.accuracy == "0% (by construction)"
    p = by["placebo"]
    assert (p.vs_nopg["won"], p.vs_nopg["lost"]) == (0, 3) and p.vs_placebo is None
    assert main([str(tmp_path / "f0"), str(tmp_path / "f1"), "--out", str(tmp_path / "curve.md")]) == 0
    out = capsys.readouterr().out
    assert out == (tmp_path / "curve.md").read_text()
    assert "| oracle, flip 0 | 100% (by construction) | libero_goal | 65.0 [" in out and "| 4 / 1, 0.375 | 6 / 0, 0.0313 |" in out


def test_panet_row_reads_its_online_accuracy(tmp_path):
    write_run(tmp_path / "t1", 0.0, {"nopg": NOPG, "pg": NOPG, "oracle": NOPG}, {"oracle": [1, 1, 3, 0], "pg": [1, 0, 3, 0]})
    rows, _ = curve([tmp_path / "t1"], "fp")
    panet = next(r for r in rows if r.target == "PANet")
    assert panet.accuracy == "75.0% online" and panet.followed == (40, 80)


def test_runs_with_other_unguided_twins_are_refused(tmp_path, capsys):
    write_run(tmp_path / "a", 0.0, {"nopg": NOPG, "oracle": NOPG})
    write_run(tmp_path / "b", 0.5, {"nopg": [not s for s in NOPG], "oracle": NOPG})
    with pytest.raises(ConfigError, match="share their unguided arm"):
        curve([tmp_path / "a", tmp_path / "b"], "fp")
    assert main([str(tmp_path / "a"), "--policy", "dp"]) == 2
    assert "no records of policy 'dp'" in capsys.readouterr().err
    assert main([str(tmp_path / "a"), "--suites", "libero_long"]) == 2  # a filter that leaves nothing
    assert "no records" in capsys.readouterr().err
    assert main([str(tmp_path / "a"), "--suites", "libero_goal,libero_long"]) == 0
