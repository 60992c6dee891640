"""The chains' per-subtask table (kinds/chains/subtasks.py), counted by hand, and `tables`
writing it beside the core's tables only where a run has chains."""

import csv
import json
from collections import Counter

from prigo_harness.kinds.chains.env import load_chains
from prigo_harness.kinds.chains.subtasks import subtask_rates
from prigo_harness.run.tables import kind_tables

CHAINS = (("open_drawer", "lift_red_block", "close_drawer"), ("lift_red_block", "open_drawer", "move_slider_left"))


def rec(chain, completed, arm="nopg", **kw):
    return {"suite": "chains", "task": 0, "init_state": 0, "seed": 0, "chain": chain, "completed": completed, "policy": "fp",
            "arm": arm, "taxonomy": "full", **kw}


def test_attempts_are_the_subtasks_a_chain_reached():
    records = [rec(0, 0), rec(0, 2), rec(1, 3), rec(1, 1, arm="pg"), rec(0, 1, error="boom")]
    got = {(r.arm, r.subtask): (r.ok, r.attempts) for r in subtask_rates(records, CHAINS)}
    # chain 0 failed its first subtask once and completed two once; chain 1 completed all three.
    assert got == {
        ("nopg", "open_drawer"): (2, 3),  # chain 0 x2 (one failed there), chain 1's second
        ("nopg", "lift_red_block"): (2, 2),  # chain 0's second (reached once), chain 1's first
        ("nopg", "close_drawer"): (0, 1),
        ("nopg", "move_slider_left"): (1, 1),
        ("pg/full", "lift_red_block"): (1, 1),
        ("pg/full", "open_drawer"): (0, 1),
    }


def test_tables_write_the_section_and_csv_for_chain_runs_only(tmp_path):
    chains = load_chains()
    records = tmp_path / "records.jsonl"
    records.write_text("".join(json.dumps(r) + "\n" for r in [rec(0, 1), rec(1, 0)]))
    (tmp_path / "tables").mkdir()
    md = kind_tables(records, tmp_path / "tables")
    assert md.startswith("## Chains: success per subtask")
    # Chain 0 did its first subtask and failed its second; chain 1 failed its first.
    ok, attempts = Counter([chains[0][0]]), Counter([chains[0][0], chains[0][1], chains[1][0]])
    with open(tmp_path / "tables" / "chain_subtasks.csv") as f:
        rows = list(csv.DictReader(f))
    assert {r["subtask"]: (int(r["succeeded"]), int(r["attempts"])) for r in rows} == {s: (ok[s], n) for s, n in attempts.items()}
    assert all(f"| {s} | " in md for s in attempts)
    libero = tmp_path / "libero.jsonl"
    libero.write_text(json.dumps({"suite": "libero_goal", "task": 0, "init_state": 0, "seed": 0, "policy": "fp",
                                  "arm": "nopg", "taxonomy": "full", "success": True}) + "\n")
    assert kind_tables(libero, tmp_path / "tables") == ""
