"""The suite-kind registry: every entry point a kind names resolves, and the report's
expert column runs each kind's own expert."""

import dataclasses

import pytest

from prigo_harness.suite_kinds import KINDS, SuiteKind, kind_of


def test_every_entry_point_of_every_kind_loads():
    # The ``module:attribute`` fields (the others are plain names); '' is "none" where a
    # field allows it (Meta-World runs no DAgger, only the chains add tables).
    entry = [f.name for f in dataclasses.fields(SuiteKind) if any(":" in str(getattr(k, f.name)) for k in KINDS)]
    assert entry == ["env", "oracle", "expert", "demos", "dagger", "tables"]
    for kind in KINDS:
        for name in entry:
            value = getattr(kind, name)
            assert value or name in ("dagger", "tables"), (kind.name, name)
            assert not value or callable(kind.load(value)), (kind.name, name)
        assert all(kind_of(s) is kind for s in kind.suites)
    assert [k.name for k in KINDS if k.dagger] == ["libero", "chains"]


def test_expert_success_runs_the_metaworld_kinds_own_expert():
    pytest.importorskip("metaworld")
    from prigo_harness.tools.expert_report import run_task

    suite, index, name, ok, steps, budget = run_task(("metaworld_mt10", 0, 2, "nominal"))
    # Meta-World's scripted policy solves its own task from the first variations.
    assert (suite, index, ok) == ("metaworld_mt10", 0, 2) and 0 < steps <= budget, name


def test_the_chains_expert_row_follows_runs_protocol():
    from prigo_harness.training.build_reference import expert_success
    from prigo_harness.tools.expert_report import chain_length

    # build-reference's chains row: every chain from init state 0, as `run` starts them.
    assert expert_success("chains", 1, 2) == (chain_length(0, init_state=0) + chain_length(1, init_state=0)) / 2
    assert expert_success("chains", 1, 0) is None
    # The report's own protocol (chain i from init state i mod 10) is the same chain's length there.
    assert 0 <= chain_length(1) <= 5
