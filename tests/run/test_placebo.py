"""The placebo arm: guidance toward a class drawn per chunk, with pg's settings, paired
with the other arms; its records carry the drawn class, and the tables test pg and the
oracle against it inside Table 1's family."""

import json

import numpy as np
import pytest

from prigo_harness import _core
from prigo_harness.errors import ConfigError
from prigo_harness.policies.placebo import PlaceboTarget
from prigo_harness.run.config import load


class Uniform:
    taxonomy = "no_push_pull"

    def __init__(self):
        self.resets = 0

    def reset(self, obs):
        self.resets += 1

    def observe(self, obs):
        pass

    def predict(self, obs, instruction):
        return np.full(6, 1 / 6)


def test_draws_cover_the_allowed_classes_and_repeat_under_the_seed():
    t = PlaceboTarget(Uniform(), horizon=3, layout="libero", smoothing=0.1, seed=11)
    t.reset(None)
    drawn = []
    for _ in range(200):
        p = t.predict(None, "")
        assert p.shape == (3, 6) and np.allclose(p.sum(axis=1), 1.0)
        assert np.all(p.argmax(axis=1) == t.last_class) and np.isclose(p.max(), 0.9 + 0.1 / 6)
        drawn.append(t.last_class)
    assert set(drawn) == set(range(6))  # every class of the taxonomy, none outside it
    t.reset(None)  # a reset starts the episode's stream again: a rerun draws the same
    assert [int(t.predict(None, "")[0].argmax()) for _ in range(200)] == drawn
    other = PlaceboTarget(Uniform(), horizon=3, seed=12)
    other.reset(None)
    assert [int(other.predict(None, "")[0].argmax()) for _ in range(200)] != drawn
    # Meta-World's layout has no rotation: the full taxonomy's rotation classes never come.
    mw = PlaceboTarget(type("P", (Uniform,), {"taxonomy": "full"})(), horizon=2, layout="metaworld", seed=0)
    mw.reset(None)
    assert {int(mw.predict(None, "")[0].argmax()) for _ in range(100)} == {0, 1, 2, 3, 4}
    with pytest.raises(ConfigError, match="smoothing"):
        PlaceboTarget(Uniform(), horizon=3, smoothing=1.0)


def test_the_config_takes_the_placebo_arm_and_names_its_primary_comparisons():
    cfg = load("quick", suites=("libero_goal",), arms=("nopg", "pg", "placebo"))
    assert cfg.taxonomies == ("full",) and ("placebo", "full") in cfg.arm_pairs()
    assert cfg.primary == tuple(_core.default_primary()) and "primary" not in cfg.to_dict()
    named = load("quick", primary=["dp  pg vs placebo on libero_goal"])
    assert named.primary == ("dp pg vs placebo on libero_goal",) and named.hash() != cfg.hash()
    for bad, says in [(["fp pg vs nopg"], "expected"), (["fp pg vs nopg on libero_90"], "unknown scope"),
                      (["fp pgg vs nopg on average"], "unknown arm")]:
        with pytest.raises(ConfigError, match=f"primary: .*{says}"):
            load("quick", primary=bad)


def test_a_placebo_run_records_its_classes_and_the_tables_test_pg_against_it(checkpoints, tmp_path):
    from conftest import run_args

    from prigo_harness.run.records import MANIFEST, RECORDS, read_records
    from prigo_harness.run.runner import main

    out = tmp_path / "placebo"
    assert main(run_args(out, checkpoints, "--workers", "1", "--arms", "nopg,pg,placebo",
                         "--primary", "fp pg vs placebo on libero_goal")) == 0
    recs = read_records(out / RECORDS)
    assert len(recs) == 6 and not any("error" in r for r in recs)
    for r in (r for r in recs if r["arm"] == "placebo"):
        t = r["timeline"]
        assert len(t["placebo"]) == len(t["panet"]) == len(t["labels"]) == r["steps"]
        # One class per chunk of executed actions (8 per chunk).
        chunks = [t["placebo"][i:i + 8] for i in range(0, r["steps"], 8)]
        assert all(len(set(c)) == 1 for c in chunks) and set(t["placebo"]) <= set(range(8))
        assert r["guided_steps"] > 0
    man = json.loads((out / MANIFEST).read_text())
    assert man["primary"] == ["fp pg vs placebo on libero_goal"]
    md = (out / "tables" / "tables.md").read_text()
    assert "| fp | w/ placebo |" in md and "McNemar p pg vs placebo [Holm] (pairs: won / lost)" in md
    assert "primary: fp pg vs placebo on libero_goal (n = 2," in md
    tests = (out / "tables" / "tests.csv").read_text().splitlines()
    assert tests[0] == "family,comparison,pairs,won / lost,discordant (%),p,Holm p,MDE 80% (points)"
    assert any(line.startswith("Table 1 (success),fp pg vs placebo on libero_goal,2,") and ",primary," in line for line in tests)
    # A rerun gives the same records (the draws are seeded by the episode).
    again = tmp_path / "again"
    assert main(run_args(again, checkpoints, "--workers", "1", "--arms", "nopg,pg,placebo",
                         "--primary", "fp pg vs placebo on libero_goal")) == 0
    strip = lambda rs: sorted(json.dumps({k: v for k, v in r.items() if k not in ("wall_s", "sample_ms")}, sort_keys=True) for r in rs)  # noqa: E731
    assert strip(read_records(again / RECORDS)) == strip(recs)


def test_the_placebo_draws_are_uniform_over_the_allowed_classes():
    # 6000 chunks of the full taxonomy on the LIBERO layout: eight classes, each 1/8; every
    # count within 4.5 standard deviations of 750 (a seeded draw: the test is deterministic).
    t = PlaceboTarget(type("P", (Uniform,), {"taxonomy": "full", "predict": lambda s, o, i: np.full(8, 1 / 8)})(),
                      horizon=1, layout="libero", seed=3)
    t.reset(None)
    counts = np.bincount([int(t.predict(None, "")[0].argmax()) for _ in range(6000)], minlength=8)
    sd = np.sqrt(6000 * (1 / 8) * (7 / 8))
    assert counts.shape == (8,) and np.all(np.abs(counts - 750) < 4.5 * sd), counts
    chi2 = float(((counts - 750) ** 2 / 750).sum())
    assert chi2 < 24.3, chi2  # the 0.001 quantile of chi-square with 7 degrees of freedom
