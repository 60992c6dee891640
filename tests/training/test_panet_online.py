"""panet-online scores PANets on panet-dagger files as the run scores the oracle arm: one
class held per chunk for the paper's PANet, one class per chunk position for a PANet of the
policy's horizon, and ``--confusion`` says where the misses go and what a held class can
score at most."""

import numpy as np
import pytest

from prigo_harness.errors import ConfigError
from prigo_harness.policies.checkpoints import checkpoint_path, load_panet
from prigo_harness.policies.native import NativePredictor
from prigo_harness.tools import panet_online
from prigo_harness.training.panet_dagger import ScoredEpisode, episode_predictions, held_ceiling, main as record
from prigo_harness.training.train import main_panet


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("pd") / "cal.hdf5"
    assert record(["--suite", "libero_goal", "--policies", "fp", "--tasks", "put_the_bowl_on_the_plate", "--episodes", "1",
                   "--step-budget", "40", "--first-init-state", "50", "--out", str(out), "--no-progress"]) == 0
    return out


def test_held_ceiling_is_each_chunks_most_frequent_class():
    e = ScoredEpisode(oracle=np.array([3, 3, 4, 0, 0, 0, 4]), pred=np.zeros(7, dtype=np.int64),
                      chunk_start=np.array([1, 0, 0, 1, 0, 0, 1]))
    assert held_ceiling([e]) == (2 + 3 + 1, 7)


def test_confusion_counts_every_step_and_the_ceiling_bounds_a_held_class(recorded, capsys):
    ck = checkpoint_path("libero_goal", "panet_full")
    assert panet_online.main(["--suite", "libero_goal", "--files", str(recorded), "--panets", f"shipped={ck}", "--confusion"]) == 0
    text = capsys.readouterr().out
    eps = episode_predictions(recorded, "libero_goal", ck)
    hits = sum(int((e.pred == e.oracle).sum()) for e in eps)
    ceil, steps = held_ceiling(eps)
    assert steps == 40 and hits <= ceil
    assert f"### shipped: {100 * hits / steps:.1f}% of 40 steps; a class held per chunk scores at most {100 * ceil / steps:.1f}%" in text
    rows = [line for line in text.splitlines() if line.startswith("| ") and line.count("|") == 8 + 4]
    assert len(rows) == 1 + 8  # the header and one row per class
    assert sum(int(v) for r in rows[1:] for v in r.split("|")[2:10]) == 40
    # H = 1: the class predicted at a chunk's first step holds for the chunk.
    for e in eps:
        for a in np.flatnonzero(e.chunk_start):
            assert len(set(e.pred[a:a + 8].tolist())) == 1


def test_a_panet_of_the_policys_horizon_is_scored_per_position(recorded, tmp_path):
    out = tmp_path / "h16"
    assert main_panet(["--suite", "libero_goal", "--demos", str(recorded), "--event-window", "0", "--steps", "3",
                       "--config", '{"horizon": 16}', "--out", str(out), "--no-progress"]) == 0
    model = load_panet(out.with_suffix(".json"))
    assert model.horizon == 16
    (e,) = episode_predictions(recorded, "libero_goal", out.with_suffix(".json"))
    # The prediction at each chunk's first step, read position by position.
    import h5py

    with h5py.File(recorded, "r") as f:
        g = f["data/demo_0"]
        obs = {k: np.asarray(v) for k, v in g["obs"].items()}
        instruction = str(g.attrs["instruction"])
    at = lambda t: {k: v[t] for k, v in obs.items()}  # noqa: E731
    p = NativePredictor(model)
    p.reset(at(0))
    want = []
    for t in range(len(e.oracle)):
        if e.chunk_start[t]:
            row, j = p.predict(at(t), instruction).argmax(axis=-1), 0
        want.append(int(row[j]))
        j += 1
        if t + 1 < len(e.oracle):
            p.observe(at(t + 1))
    assert e.pred.tolist() == want


def test_two_files_of_one_name_are_refused(recorded):
    ck = checkpoint_path("libero_goal", "panet_full")
    with pytest.raises(ConfigError, match="share one"):
        panet_online.compare("libero_goal", [recorded, recorded], {"shipped": ck})
