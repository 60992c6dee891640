"""The examples in the extension's own docstrings (Rust doc comments of the bindings),
which pytest's --doctest-modules does not see: they run here."""

import doctest

import pytest

from prigo_harness import _core

TESTS = [t for t in doctest.DocTestFinder().find(_core) if t.examples]


def test_the_extension_has_examples():
    assert {t.name.rsplit(".", 1)[-1] for t in TESTS} >= {"ActionLayout", "Guidance", "Sampler"}


@pytest.mark.parametrize("test", TESTS, ids=lambda t: t.name)
def test_docstring_example(test):
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    runner.run(test)
    assert runner.failures == 0, f"{test.name}: {runner.failures} of {runner.tries} examples failed"
