"""--dp-dagger-rounds: the DP runs its own number of DAgger rounds, the FP --dagger-rounds."""

import contextlib
import io
import json

from prigo_harness.policies.checkpoints import load_policy, meta
from prigo_harness.training import demos
from prigo_harness.training.build_reference import main


def test_the_dp_stops_after_its_own_rounds(tmp_path):
    assert demos.main(["--suite", "libero_goal", "--tasks", "press_the_button", "--episodes", "3",
                       "--out", str(tmp_path / "demos"), "--no-progress"]) == 0
    with contextlib.redirect_stdout(io.StringIO()):
        status = main(["--suites", "libero_goal", "--skip-demos", "--demos", str(tmp_path / "demos"), "--episodes", "3",
                       "--policy-steps", "2", "--snapshot-every", "1", "--select-states", "1", "--eval-states", "0",
                       "--dagger-rounds", "1", "--dp-dagger-rounds", "0", "--dagger-episodes", "1", "--dagger-below", "1",
                       "--panet-steps", "1", "--panet-dagger-episodes", "0", "--out", str(tmp_path / "ck"), "--work", str(tmp_path / "work"),
                       "--results", str(tmp_path / "res"), "--no-progress"])
    assert status == 0
    curve = json.loads((tmp_path / "res" / "training" / "reference" / "libero_goal" / "selection.json").read_text())
    assert sorted(curve) == ["dp_r0", "fp_r0", "fp_r1"]
    assert not (tmp_path / "work" / "libero_goal" / "dagger_dp_r1.hdf5").exists()
    recipe = meta(load_policy(tmp_path / "ck" / "libero_goal" / "dp.json"))["info"]["selection"]["recipe"]
    assert (recipe["dagger_rounds"], recipe["dp_dagger_rounds"]) == (1, 0)
