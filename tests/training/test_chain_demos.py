"""Chain demonstrations: one HDF5 demo per completed subtask, with its instruction."""

import h5py

from prigo_harness.kinds.chains.env import load_chains
from prigo_harness.training.demos import main
from prigo_harness.vocabulary import CHAIN_LENGTH


def test_chain_demos_are_cut_at_subtask_boundaries(tmp_path):
    assert main(["--suite", "chains", "--episodes", "1", "--out", str(tmp_path), "--no-progress"]) == 0
    chain = load_chains()[-1]
    with h5py.File(tmp_path / "chains.hdf5") as f:
        demos = [f["data"][k] for k in sorted(f["data"], key=lambda k: int(k.split("_")[1]))]
        # The expert completes all five subtasks of the last chain: one demo each.
        assert [d.attrs["task"] for d in demos] == list(chain) and len(chain) == CHAIN_LENGTH
        for d in demos:
            n = d.attrs["num_samples"]
            assert d["actions"].shape == (n, 7) and d["labels"].shape == (n,)
            assert d["dones"][-1] == 1 and d["dones"][:-1].sum() == 0
            assert d["obs"]["object_state"].shape[0] == n and d.attrs["instruction"]


def test_chain_demos_never_reach_the_selection_chains(tmp_path):
    import pytest

    from prigo_harness.errors import ConfigError
    from prigo_harness.vocabulary import SELECTION_CHAINS

    room = len(load_chains()) - SELECTION_CHAINS.stop  # the demos take chains from the end
    with pytest.raises(ConfigError, match="select checkpoints"):
        main(["--suite", "chains", "--episodes", str(room + 1), "--out", str(tmp_path), "--no-progress"])
    assert not (tmp_path / "chains.hdf5").exists()
