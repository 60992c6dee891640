"""build-reference --panet-dagger-episodes: the PANets also learn the installed policies'
oracle-arm episodes, recorded from PANet's own training states."""

import contextlib
import io
import json
import shutil

from prigo_harness.policies.checkpoints import CHECKPOINTS
from prigo_harness.training import demos
from prigo_harness.training.build_reference import main
from prigo_harness.training.panet_dagger import PANET_DAGGER_START


def test_the_panets_learn_the_oracle_arm_episodes(tmp_path):
    assert demos.main(["--suite", "libero_goal", "--tasks", "press_the_button", "--episodes", "2",
                       "--out", str(tmp_path / "demos"), "--no-progress"]) == 0
    shutil.copytree(CHECKPOINTS / "libero_goal", tmp_path / "ck" / "libero_goal")
    with contextlib.redirect_stdout(io.StringIO()):
        status = main(["--suites", "libero_goal", "--skip-demos", "--demos", str(tmp_path / "demos"), "--eval-states", "0",
                       "--episodes", "2", "--panet-episodes", "2", "--keep-policies", "--panet-dagger-episodes", "1",
                       "--panet-steps", "1", "--out", str(tmp_path / "ck"), "--work", str(tmp_path / "work"),
                       "--results", str(tmp_path / "res"), "--no-progress"])
    assert status == 0
    assert sorted(p.name for p in (tmp_path / "work" / "libero_goal").glob("panet_dagger_*.hdf5")) == [
        "panet_dagger_dp.hdf5", "panet_dagger_fp.hdf5"]
    for tax in ("full", "no_hybrid"):
        info = json.loads((tmp_path / "ck" / "libero_goal" / f"panet_{tax}.json").read_text())["info"]
        assert info["episodes"] == 4  # two demos, one oracle-arm episode of each policy
        assert info["training_states"]["init_states"]["press_the_button"] == [1000, 1001, PANET_DAGGER_START]


def test_oracle_data_without_oracle_episodes_is_refused():
    import pytest

    from prigo_harness.errors import ConfigError
    from prigo_harness.training.build_reference import parse_args

    with pytest.raises(ConfigError, match="needs --panet-dagger-episodes"):
        parse_args(["--panet-data", "oracle", "--panet-dagger-episodes", "0"])
