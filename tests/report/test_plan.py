"""`plan`: from a pilot run's discordance to the init states a wanted effect needs."""

import json

from prigo_harness import _core
from prigo_harness.report.plan import main, plan


def write_run(run, won, lost, ties, states):
    """A pilot on libero_goal's 10 tasks: fp's pg vs nopg pairs with the given counts."""
    run.mkdir()
    lines, i = [], 0
    for outcome, n in (((False, True), won), ((True, False), lost), ((True, True), ties)):
        for _ in range(n):
            task, init = i % 10, i // 10
            for arm, ok in zip(("nopg", "pg"), outcome):
                lines.append(json.dumps({"suite": "libero_goal", "task": task, "init_state": init, "seed": 0, "policy": "fp",
                                         "arm": arm, "taxonomy": "full", "success": ok}))
            i += 1
    (run / "records.jsonl").write_text("\n".join(lines) + "\n")
    (run / "manifest.json").write_text(json.dumps({"config": {"n_init_states": states}, "primary": ["fp pg vs nopg on average"]}))


def test_the_plan_is_the_power_modules_at_the_pilots_discordance(tmp_path, capsys):
    run = tmp_path / "pilot"
    write_run(run, won=6, lost=2, ties=92, states=10)  # 100 pairs, 10 per init state
    [p] = plan([run], ["fp pg vs nopg on average"], effect=0.03, alpha=0.05, power=0.8)
    assert (p.pairs, p.won, p.lost, p.per_state) == (100, 6, 2, 10.0)
    assert p.detectable == _core.minimum_detectable_effect(100, 0.08)
    assert p.needed == _core.pairs_needed(0.03, 0.08)
    assert _core.mcnemar_power(p.needed, 0.08, 0.03) >= 0.8 > _core.mcnemar_power(p.needed - 1, 0.08, 0.03)
    assert main([str(run), "--effect", "3"]) == 0
    out = capsys.readouterr().out
    assert f"3 points needs {p.needed} pairs: {-(-p.needed // 10)} init states per task (10 pairs each)" in out
    # An effect beyond the discordance: no run of this discordance shows it.
    assert main([str(run), "--effect", "9"]) == 0
    assert "the discordance is below the effect" in capsys.readouterr().out


def test_bad_input_exits_2_with_a_message(tmp_path, capsys):
    run = tmp_path / "pilot"
    write_run(run, won=1, lost=1, ties=8, states=1)
    assert main([str(run), "--effect", "0"]) == 2
    assert main([str(tmp_path / "nothing"), "--effect", "3"]) == 2
    assert main([str(run), "--effect", "3", "--comparison", "fp pg vs nopg"]) == 2
    err = capsys.readouterr().err
    assert "--effect" in err and "no records.jsonl" in err and "POLICY ARM vs BASE on SCOPE" in err
