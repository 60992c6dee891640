"""Selection curves: rows belong to the data a checkpoint learned (a retrained run's old
rows go), and the chains are selected on whole chains, as their table scores them."""

import json

import pytest

from conftest import TINY_POLICY
from prigo_harness.training import demos
from prigo_harness.training.curves import CHAINS_PER_STATE, evaluate, read_rows
from prigo_harness.training.train import read_demos, train_policy
from prigo_harness.vocabulary import CHAIN_LENGTH

pytest.importorskip("h5py")


def _train(demo_file, out, episodes=None, kind="flow"):
    d = read_demos(demo_file, episodes)
    train_policy(d, kind, out, steps=2, batch_size=8, config=json.loads(TINY_POLICY), progress=False)
    return out


def test_a_retrained_run_drops_its_rows_of_other_data(tmp_path):
    assert demos.main(["--suite", "libero_goal", "--tasks", "press_the_button", "--episodes", "2",
                       "--out", str(tmp_path), "--no-progress"]) == 0
    f = tmp_path / "libero_goal.hdf5"
    run = _train(f, tmp_path / "fp", episodes=1)
    first = evaluate({"fp": run}, "libero_goal", ["press_the_button"], [50], tmp_path / "curves", 0, 1)
    assert [(r["run"], r["step"], r["n"]) for r in first] == [("fp", "2", "1")]
    again = evaluate({"fp": run}, "libero_goal", ["press_the_button"], [50], tmp_path / "curves", 0, 1)
    assert again == first  # the same checkpoint: its row is kept, nothing rolled out
    _train(f, run, episodes=2)  # the same run and step, other data
    rows = evaluate({"fp": run}, "libero_goal", ["press_the_button"], [50], tmp_path / "curves", 0, 1)
    assert len(rows) == 1 and rows[0]["data_hash"] != first[0]["data_hash"]
    assert read_rows(tmp_path / "curves" / "curves.csv") == rows
    other = evaluate({"fp": run}, "libero_goal", ["press_the_button"], [51], tmp_path / "curves", 0, 1)
    assert [r["inits"] for r in other] == ["51-51"]  # other selection states: rolled out again
    euler = evaluate({"fp": run}, "libero_goal", ["press_the_button"], [51], tmp_path / "curves", 0, 1, ("euler", 4))
    assert [(r["inits"], r["sampler"]) for r in euler] == [("51-51", "euler-4")]  # another sampler: again


def test_chains_select_on_whole_chains(tmp_path):
    from prigo_harness.vocabulary import SELECTION_CHAINS

    assert demos.main(["--suite", "chains", "--episodes", "1", "--out", str(tmp_path), "--no-progress"]) == 0
    run = _train(tmp_path / "chains.hdf5", tmp_path / "fp")
    (row,) = evaluate({"fp": run}, "chains", [], [50], tmp_path / "curves", 0, 2)
    # One selection state: its five chains, five subtasks each; one chain learned from.
    assert int(row["n"]) == CHAIN_LENGTH * CHAINS_PER_STATE and row["demos_per_task"] == "1"
    assert row["inits"] == f"chains {SELECTION_CHAINS.start}-{SELECTION_CHAINS.start + CHAINS_PER_STATE - 1} from 50-50"


def test_a_dp_selects_with_the_sampler_runs_use_and_older_rows_are_not_reused(tmp_path):
    from prigo_harness.training.curves import write_rows

    assert demos.main(["--suite", "libero_goal", "--tasks", "press_the_button", "--episodes", "1",
                       "--out", str(tmp_path), "--no-progress"]) == 0
    run = _train(tmp_path / "libero_goal.hdf5", tmp_path / "dp", kind="diffusion")
    (row,) = evaluate({"dp": run}, "libero_goal", ["press_the_button"], [50], tmp_path / "curves", 0, 1)
    assert row["sampler"] == "ddpm-10"  # what a run samples the DP with, named
    # A row of the DDIM-10 default (written before the column named it: empty) is stale.
    old = dict(row, sampler="", wins="9", n="9")
    write_rows(tmp_path / "curves" / "curves.csv", [old])
    (again,) = evaluate({"dp": run}, "libero_goal", ["press_the_button"], [50], tmp_path / "curves", 0, 1)
    assert again["sampler"] == "ddpm-10" and again["n"] == "1"


def test_a_run_trained_again_for_another_schedule_is_rolled_out_again(tmp_path):
    """Same data, same run name and step, other weights (``--dp-steps``, ``--policy-steps``):
    the row names the checkpoint's digest, so the old row is not taken for the new weights."""
    from prigo_harness.policies.checkpoints import digest
    from prigo_harness.training.curves import write_rows

    assert demos.main(["--suite", "libero_goal", "--tasks", "press_the_button", "--episodes", "1",
                       "--out", str(tmp_path), "--no-progress"]) == 0
    f = tmp_path / "libero_goal.hdf5"
    run = _train(f, tmp_path / "fp")
    (row,) = evaluate({"fp": run}, "libero_goal", ["press_the_button"], [50], tmp_path / "curves", 0, 1)
    assert row["checkpoint"] == digest(run.with_suffix(".json"))
    d = read_demos(f)
    train_policy(d, "flow", run, steps=2, batch_size=8, seed=1, config=json.loads(TINY_POLICY), progress=False)
    marked = dict(row, wins="7", n="7")  # what a reuse of the stale row would return
    write_rows(tmp_path / "curves" / "curves.csv", [marked])
    (again,) = evaluate({"fp": run}, "libero_goal", ["press_the_button"], [50], tmp_path / "curves", 0, 1)
    assert again["data_hash"] == row["data_hash"] and again["n"] == "1"
    assert again["checkpoint"] == digest(run.with_suffix(".json")) != row["checkpoint"]
    # A row of a file written before the column (no digest) is rolled out again too.
    write_rows(tmp_path / "curves" / "curves.csv", [dict(again, checkpoint="", wins="7", n="7")])
    (third,) = evaluate({"fp": run}, "libero_goal", ["press_the_button"], [50], tmp_path / "curves", 0, 1)
    assert third["n"] == "1"
