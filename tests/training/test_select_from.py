"""build-reference --select-from: selection rolls out only a training's later snapshots,
keeps the rows it already has, and drops the stale ones of a run trained again."""

import contextlib
import io
import json

import pytest

from conftest import TINY_POLICY
from prigo_harness.errors import ConfigError
from prigo_harness.training import demos
from prigo_harness.training.build_reference import main, parse_args
from prigo_harness.training.curves import evaluate, late_rows, read_rows
from prigo_harness.training.train import read_demos, train_policy

pytest.importorskip("h5py")

TASK = ["press_the_button"]


@pytest.mark.parametrize("bad", ["1", "-0.1", "2"])
def test_a_fraction_outside_zero_to_one_is_refused(bad):
    with pytest.raises(ConfigError, match="--select-from"):
        parse_args(["--select-from", bad])


def test_the_default_rolls_out_the_second_half():
    from prigo_harness.training.policy_build import Recipe

    assert parse_args([]).select_from == Recipe.select_from == 0.5


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp("demos")
    assert demos.main(["--suite", "libero_goal", "--tasks", *TASK, "--episodes", "2", "--out", str(d), "--no-progress"]) == 0
    return d / "libero_goal.hdf5"


def _train(demo_file, out, episodes):
    train_policy(read_demos(demo_file, episodes), "flow", out, steps=4, batch_size=8, snapshot_every=1,
                 config=json.loads(TINY_POLICY), progress=False)
    return out


def _steps(rows):
    return sorted(int(r["step"]) for r in rows)


def test_only_the_later_snapshots_are_rolled_out_and_the_rest_is_kept(recorded, tmp_path):
    run = _train(recorded, tmp_path / "fp", 1)
    curves = tmp_path / "curves"
    late = evaluate({"fp": run}, "libero_goal", TASK, [50], curves, 0, 1, select_from=0.5)
    assert _steps(late) == [2, 3, 4]  # 2 >= 0.5 * 4
    # every snapshot afterwards: only step 1 is rolled out, the others' rows are kept as they were
    full = evaluate({"fp": run}, "libero_goal", TASK, [50], curves, 0, 1)
    assert _steps(full) == [1, 2, 3, 4] and [r for r in full if r["step"] != "1"] == late
    # a build at 0.5 again rolls out nothing, and selects among its late rows only
    assert evaluate({"fp": run}, "libero_goal", TASK, [50], curves, 0, 1, select_from=0.5) == full
    assert _steps(late_rows(full, 0.5)) == [2, 3, 4] and _steps(late_rows(full, 0.0)) == [1, 2, 3, 4]


def test_a_run_trained_again_drops_its_early_rows_too(recorded, tmp_path):
    run = _train(recorded, tmp_path / "fp", 1)
    curves = tmp_path / "curves"
    first = evaluate({"fp": run}, "libero_goal", TASK, [50], curves, 0, 1)
    _train(recorded, run, 2)  # other data: every old row, rolled out now or not, is stale
    rows = evaluate({"fp": run}, "libero_goal", TASK, [50], curves, 0, 1, select_from=0.5)
    assert _steps(rows) == [2, 3, 4] and {r["data_hash"] for r in rows} != {r["data_hash"] for r in first}
    assert read_rows(curves / "curves.csv") == rows


def test_the_build_selects_from_the_later_snapshots_and_records_it(recorded, tmp_path):
    argv = ["--suites", "libero_goal", "--skip-demos", "--demos", str(recorded.parent), "--episodes", "2",
            "--policy-steps", "4", "--snapshot-every", "1", "--select-states", "1", "--eval-states", "0",
            "--dagger-rounds", "0", "--panet-steps", "1", "--panet-dagger-episodes", "0", "--select-from", "0.75",
            "--out", str(tmp_path / "ck"), "--work", str(tmp_path / "work"), "--results", str(tmp_path / "res"),
            "--no-progress"]
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(argv) == 0
    rows = read_rows(tmp_path / "res" / "training" / "reference" / "libero_goal" / "curves.csv")
    assert {r["run"]: _steps(x for x in rows if x["run"] == r["run"]) for r in rows} == {"dp_r0": [3, 4], "fp_r0": [3, 4]}
    from prigo_harness.policies.checkpoints import load_policy, meta

    for name in ("dp", "fp"):
        sel = meta(load_policy(tmp_path / "ck" / "libero_goal" / f"{name}.json"))["info"]["selection"]
        assert sel["step"] in (3, 4) and sel["recipe"]["select_from"] == 0.75
