"""A DAgger file belongs to the policy that ran its round: a rerun appends only missing
episodes, so a file of another policy is refused (dagger) or started afresh (build-reference)."""

import h5py
import pytest

from prigo_harness.errors import ConfigError
from prigo_harness.policies.checkpoints import checkpoint_path, digest
from prigo_harness.training.dagger import main
from prigo_harness.training.demos import dagger_policy
from prigo_harness.training.policy_build import _dagger


def _round(policy, out):
    return main(["--suite", "libero_goal", "--policy", str(policy), "--round", "1", "--episodes", "2",
                 "--tasks", "press_the_button", "--out", str(out), "--no-progress"])


def test_a_file_of_another_policy_is_refused_and_the_build_starts_it_afresh(tmp_path):
    fp, dp = checkpoint_path("libero_goal", "fp"), checkpoint_path("libero_goal", "dp")
    out = tmp_path / "dagger.hdf5"
    assert _round(fp, out) == 0
    assert dagger_policy(out) == digest(fp)
    assert _round(fp, out) == 0  # the same policy: a rerun appends what is missing
    with h5py.File(out, "r") as f:
        n = len([k for k in f["data"] if k.startswith("demo_")])
    assert n == 1  # one of the two episodes gave a demo (the other: no takeover kept)
    with pytest.raises(ConfigError, match="another policy"):
        _round(dp, out)
    # build-reference's round deletes a work file of another policy and runs the round anew
    _dagger("libero_goal", str(dp), 1, 2, ["press_the_button"], str(out), 0)
    assert dagger_policy(out) == digest(dp)
