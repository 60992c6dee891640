"""Chain demonstrations: one HDF5 demo per completed subtask, with its instruction."""

import h5py

from collections import Counter

from prigo_harness.kinds.chains.demos import demo_chains
from prigo_harness.kinds.chains.env import load_chains
from prigo_harness.training.demos import main
from prigo_harness.vocabulary import CHAIN_LENGTH


def test_chain_demos_are_cut_at_subtask_boundaries(tmp_path):
    assert main(["--suite", "chains", "--episodes", "1", "--out", str(tmp_path), "--no-progress"]) == 0
    chain = load_chains()[demo_chains(load_chains(), 1)[0]]
    with h5py.File(tmp_path / "chains.hdf5") as f:
        demos = [f["data"][k] for k in sorted(f["data"], key=lambda k: int(k.split("_")[1]))]
        # The expert completes all five subtasks of the first demo chain: one demo each.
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


def test_demo_chains_take_every_chain_of_a_rare_subtask_first():
    from prigo_harness.vocabulary import SELECTION_CHAINS

    chains = load_chains()
    pool = range(SELECTION_CHAINS.stop, len(chains))
    in_pool = Counter(t for c in pool for t in chains[c])
    mean = sum(in_pool.values()) / len(in_pool)
    rare = {t for t, k in in_pool.items() if k < mean / 2}
    # The drawer's and slider's second moves and the placements: a fixed chain file, so fixed names.
    assert rare == {"close_drawer", "move_slider_right", "turn_off_lightbulb", "place_red_block_in_drawer",
                    "place_green_block_in_drawer", "place_blue_block_in_drawer"}
    holding = [c for c in reversed(pool) if rare & set(chains[c])]
    order = demo_chains(chains, 200)
    assert order[: len(holding)] == holding and len(set(order)) == 200
    assert min(order) >= SELECTION_CHAINS.stop
    rest = [c for c in reversed(pool) if c not in set(holding)]
    assert order[len(holding):] == rest[: 200 - len(holding)]
    got = Counter(t for c in order for t in chains[c])
    assert all(got[t] == in_pool[t] for t in rare)  # every demo of them the pool has
    assert demo_chains(chains, 5) == holding[:5]


def test_a_demo_file_of_another_order_counts_what_it_shares(tmp_path):
    from prigo_harness.training.build_reference import demo_count

    chains = load_chains()
    order = demo_chains(chains, len(chains))
    path = tmp_path / "chains.hdf5"
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        # The first three chains of the order, then the fifth: three count.
        for k, c in enumerate([order[0], order[1], order[2], order[4]]):
            data.create_group(f"demo_{k}").attrs["chain"] = c
    assert demo_count(path, "chains") == 3
