"""oracle-agreement: the oracle's target, the running expert's labels and PANet scored
against each other on the expert's own episodes."""

import numpy as np
import pytest
from prigo_harness.errors import ConfigError
from prigo_harness.method import class_names
from prigo_harness.tools import oracle_agreement
from prigo_harness.tools.oracle_agreement import Agreement


def test_agreement_counts_steps_chunks_and_swaps():
    names = class_names("full")
    push, pull, idle, rot = (names.index(n) for n in ("push", "pull", "idle", "rotation"))
    a = Agreement(names)
    a.add({"running": np.array([push, push, pull, idle]), "oracle": np.array([pull, push, pull, rot]),
           "panet": np.array([push, push, idle, idle]), "chunk": np.array([0, 0, 1, 1])})
    assert a.steps == 4 and a.chunks == 2
    assert a.rate("oracle", "running") == 0.5   # steps 1 and 2
    assert a.rate("panet", "running") == 0.75   # all but step 2
    assert a.rate("panet", "oracle") == 0.25    # step 1
    # Of the two oracle / running misses, one swaps push and pull (step 0), one does not (step 3).
    assert a.swap_share("oracle", "running") == 0.5
    # Each chunk's most frequent oracle class: pull (1 of 2) in chunk 0, either (1 of 2) in chunk 1.
    assert a.chunk_mode == 2
    # First steps 0 and 2: PANet = oracle on neither, oracle = running on step 2.
    assert (a.first_agree, a.first_oracle_running) == (0, 1)
    b = Agreement(names)
    b.merge(a)
    b.merge(a)
    assert (b.steps, b.chunks, b.chunk_mode, b.rate("oracle", "running")) == (8, 4, 4, 0.5)


def test_cli_writes_a_row_per_task_and_the_total(tmp_path, capsys):
    out = tmp_path / "agree.md"
    assert oracle_agreement.main(["--suite", "libero_goal", "--tasks", "press_the_button", "--init-states", "1",
                                  "--out", str(out)]) == 0
    text = out.read_text()
    assert text.startswith("### libero_goal (init states 50-50")
    rows = [line for line in text.splitlines() if line.startswith("| ") and not line.startswith("| task")]
    assert [r.split(" | ")[0] for r in rows] == ["| press_the_button", "| **all**"]
    assert text.strip() in capsys.readouterr().out


@pytest.mark.parametrize("argv, match", [
    (["--suite", "libero_goal", "--first-init-state", "0"], "evaluation states"),
    (["--suite", "libero_goal", "--tasks", "no_such_task"], "unknown tasks"),
    (["--suite", "libero_goal", "--tasks", "press_the_button", "--n-action-steps", "0"], "n-action-steps"),
])
def test_bad_arguments_are_config_errors(argv, match):
    with pytest.raises(ConfigError, match=match):
        oracle_agreement.main(argv)


def test_online_split_scores_the_oracle_arm_by_chunk():
    names = class_names("full")
    push, pull = names.index("push"), names.index("pull")
    rec = {"arm": "oracle", "suite": "libero_goal", "policy": "fp", "taxonomy": "full",
           "timeline": {"labels": [push] * 5, "oracle": [push, pull, pull, push, push], "panet": [pull, pull, pull, push, pull]}}
    other = dict(rec, arm="pg")  # not the oracle arm: left out
    o = oracle_agreement.online_split([rec, other], "libero_goal", "fp", n_action_steps=3)
    # chunks [0, 3) and [3, 5): PANet = oracle on steps 1, 2, 3; first steps 0 (miss) and 3 (hit)
    assert (o.steps, o.hits, o.chunks, o.first_hits) == (5, 3, 2, 1)
    assert o.chunk_mode == 2 + 2  # pull twice in the first chunk, push twice in the second


def test_run_table_reads_a_committed_run():
    from pathlib import Path

    text = oracle_agreement.run_table("libero_object", Path("results/paper/table1"), 8)
    rows = [line.split(" | ")[0] for line in text.splitlines() if line.startswith("| ") and not line.startswith("| policy")]
    assert rows == ["| dp", "| fp"]
