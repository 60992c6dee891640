"""The guided update's step rules through the bindings and the runner (issue 15 §0):
the backtracking rule never raises the loss in a real sampling loop, the records count
what it did, and a run warns when raw steps overshoot."""

import json

import numpy as np
import pytest
from conftest import run_args as args

from prigo_harness import _core, errors, method
from prigo_harness.run.records import RECORDS, read_records
from prigo_harness.run.runner import main


def _sample(rule, eta, seed=0):
    rng = np.random.default_rng(seed)
    target = rng.dirichlet(np.ones(8) * 0.3, size=(2, 16))
    g = method.Guidance(eta=eta, temperature=0.1, scores="calibrated", thresholds=(0.1, 0.15, 0.5), step_rule=rule)
    s = method.Sampler.ddim(num_inference_steps=10, clip_sample=False)
    den = lambda x, t: 0.5 * np.tanh(x)  # noqa: E731 - a smooth stand-in denoiser
    return s.sample(den, batch=2, horizon=16, action_dim=7, seed=seed, guidance=g, target=target,
                    prev_width=np.ones(2)).stats


@pytest.mark.parametrize("eta", [0.5, 2.0, 50.0])
def test_backtracking_never_raises_the_loss_and_raw_does(eta):
    st = _sample("backtracking", eta)
    assert np.all(st["loss_after"] <= st["loss_before"])
    assert np.all(st["step_len"] <= 0.05 + 1e-12) and st["halvings"].shape == st["rejected"].shape == (10, 2)
    raw = _sample("raw", eta)
    assert np.all(raw["halvings"] == 0) and np.all(raw["rejected"] == 0)
    if eta >= 2.0:  # the paper's raw step overshoots on this steep objective
        assert np.any(raw["loss_after"] > raw["loss_before"])


def test_step_rule_settings_are_checked():
    with pytest.raises(errors.ConfigError, match="step rule"):
        method.Guidance(step_rule="armijo")
    with pytest.raises(errors.ConfigError, match="max_step"):
        method.Guidance(max_step=0.0)
    with pytest.raises(errors.ConfigError, match="max_halvings"):
        method.Guidance(max_halvings=31)
    g = method.Guidance(temperature=0.3)
    p = g.soft_distribution(np.zeros((1, 4, 7)), prev_width=np.ones(1))
    assert p.shape == (1, 4, 8) and np.allclose(p.sum(-1), 1.0)


def test_a_backtracking_run_records_its_steps_and_a_raw_overshoot_warns(checkpoints, tmp_path, capfd):
    out = tmp_path / "bt"
    assert main(args(out, checkpoints, "--tasks", "0", "--workers", "1", "--guidance", "step_rule=backtracking",
                     "--guidance", "eta=5", "--guidance", "scores=calibrated", "--guidance", "temperature=0.1",
                     "--guidance", "max_step=0.05", "--guidance", "window=0,1")) == 0
    g = json.loads((out / "manifest.json").read_text())["config"]["policy_guidance"][0]["guidance"]
    assert g["step_rule"] == "backtracking" and g["max_step"] == 0.05
    recs = {r["arm"]: r for r in read_records(out / RECORDS)}
    pg = recs["pg"]
    assert pg["loss_rises"] == 0 and pg["guided_steps"] == 30
    # At eta 5 the step is its bound on every update (no halving was needed: the loss fell
    # at the full bounded length), so eta does not matter here; the loss at the clean
    # estimate falls, and temperature 0.1 makes the soft distribution peaked.
    assert pg["steps_shrunk"] == pg["steps_rejected"] == 0 and abs(pg["step_len"] - 0.05) < 1e-9
    assert pg["loss_after"] < pg["loss_before"]
    assert 0 < pg["soft_entropy"] < 0.5 * np.log(8)
    # Both arms' first chunks start from one state and one noise: they differ by guidance only.
    assert np.shape(pg["first_chunk"]) == np.shape(recs["nopg"]["first_chunk"]) == (8, 7)
    assert "steps_shrunk" not in recs["nopg"] and "warning:" not in capfd.readouterr().err

    raw = tmp_path / "raw"
    assert main(args(raw, checkpoints, "--tasks", "0", "--workers", "1", "--guidance", "eta=50", "--guidance",
                     "scores=calibrated", "--guidance", "temperature=0.1", "--guidance", "step_rule=raw",
                     "--warn-loss-rises", "0")) == 0
    rec = {r["arm"]: r for r in read_records(raw / RECORDS)}["pg"]
    err = capfd.readouterr().err
    assert rec["loss_rises"] > 0 and "raised the guidance loss" in err and "step_rule=backtracking" in err


def test_loss_rise_warnings_read_the_records_file(tmp_path):
    # The aggregation is the core's (rust/core/tests/tables.rs); here the binding reads a file and names it.
    r = {"suite": "libero_goal", "task": 0, "init_state": 0, "seed": 0, "policy": "fp", "arm": "pg", "taxonomy": "full",
         "chain": None, "success": True, "steps": 8, "chunks": 1, "sample_ms": 1.0, "wall_s": 0.1,
         "label_hist": [8, 0, 0, 0, 0, 0, 0, 0], "timeline": {"labels": [0] * 8, "panet": []},
         "loss_before": 2.0, "loss_after": 1.0, "guided_steps": 10}
    path = tmp_path / RECORDS
    path.write_text(json.dumps({**r, "loss_rises": 1}) + "\n" + json.dumps({**r, "init_state": 1, "loss_rises": 2}) + "\n")
    assert _core.loss_rise_warnings(str(path), 0.2) == []
    (line,) = _core.loss_rise_warnings(str(path), 0.1)
    assert "libero_goal fp pg/full: 3 of 20 guided updates (15%)" in line
    with pytest.raises(errors.RecordsError, match="missing.jsonl"):
        _core.loss_rise_warnings(str(tmp_path / "missing.jsonl"), 0.1)
