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

    def build(*extra: str) -> None:
        with contextlib.redirect_stdout(io.StringIO()):
            status = main(["--suites", "libero_goal", "--skip-demos", "--demos", str(tmp_path / "demos"), "--eval-states", "0",
                           "--episodes", "2", "--panet-episodes", "2", "--keep-policies", "--panet-dagger-episodes", "1",
                           "--panet-steps", "1", "--out", str(tmp_path / "ck"), "--work", str(tmp_path / "work"),
                           "--results", str(tmp_path / "res"), "--no-progress", *extra])
        assert status == 0

    def learned(tax: str) -> dict:
        return json.loads((tmp_path / "ck" / "libero_goal" / f"panet_{tax}.json").read_text())["info"]

    build()  # the default: the oracle-arm episodes alone, labelled as the oracle labels (no event window)
    assert sorted(p.name for p in (tmp_path / "work" / "libero_goal").glob("panet_dagger_*.hdf5")) == [
        "panet_dagger_dp.hdf5", "panet_dagger_fp.hdf5"]
    for tax in ("full", "no_hybrid"):
        assert learned(tax)["episodes"] == 2  # one oracle-arm episode of each policy
        assert learned(tax)["training_states"]["init_states"]["press_the_button"] == [PANET_DAGGER_START]
        assert learned(tax)["event_window"] == 0
    build("--panet-data", "all")  # the same episodes (recorded once) beside the demos
    for tax in ("full", "no_hybrid"):
        assert learned(tax)["episodes"] == 4  # two demos, one oracle-arm episode of each policy
        assert learned(tax)["training_states"]["init_states"]["press_the_button"] == [1000, 1001, PANET_DAGGER_START]
        assert learned(tax)["event_window"] == 2
    row = json.loads((tmp_path / "res" / "reference.json").read_text())[0]
    assert row["demos"]["panet_data"] == "all" and row["demos"]["event_window"] == 2
    # the kept policies' recipe is the build's that made them, not this invocation's defaults
    row["recipe"]["dp_steps"] = 48000
    (tmp_path / "res" / "reference.json").write_text(json.dumps([row]))
    build("--panet-data", "all", "--reuse")
    again = json.loads((tmp_path / "res" / "reference.json").read_text())[0]
    assert again["recipe"]["dp_steps"] == 48000 and again["cpu_s_panets"] == row["cpu_s_panets"]
    assert "| libero_goal | full | demos + 1 oracle-arm episode / task / policy | 2 |" in (tmp_path / "res" / "reference.md").read_text()


def test_oracle_data_without_oracle_episodes_is_refused():
    import pytest

    from prigo_harness.errors import ConfigError
    from prigo_harness.training.build_reference import parse_args

    with pytest.raises(ConfigError, match="needs --panet-dagger-episodes"):
        parse_args(["--panet-data", "oracle", "--panet-dagger-episodes", "0"])
