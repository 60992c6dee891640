"""The suite-kind registry: every entry point a kind names resolves, and the report's
expert column runs each kind's own expert."""

import dataclasses

import pytest

from prigo_harness.suite_kinds import KINDS, SuiteKind, kind_of


def test_every_entry_point_of_every_kind_loads():
    # The ``module:attribute`` fields (the others are plain names).
    entry = [f.name for f in dataclasses.fields(SuiteKind) if ":" in str(getattr(KINDS[0], f.name))]
    assert entry == ["env", "oracle", "expert", "demos"]
    for kind in KINDS:
        for name in entry:
            assert callable(kind.load(getattr(kind, name))), (kind.name, name)
        assert all(kind_of(s) is kind for s in kind.suites)


def test_expert_success_runs_the_metaworld_kinds_own_expert():
    pytest.importorskip("metaworld")
    from prigo_harness.tools.expert_report import run_task

    suite, index, name, ok, steps, budget = run_task(("metaworld_mt10", 0, 2, "nominal"))
    # Meta-World's scripted policy solves its own task from the first variations.
    assert (suite, index, ok) == ("metaworld_mt10", 0, 2) and 0 < steps <= budget, name
