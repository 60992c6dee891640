"""Timing shared by the benchmarks: a call's mean time over a round of calls, and several
calls interleaved round by round, so that each sees the same load as the others (every
ratio a benchmark reports is measured this way)."""

from __future__ import annotations

import time
from typing import Callable, Dict, List


def mean_ms(fn: Callable[[], object], iters: int) -> float:
    """Milliseconds per call of ``fn`` over ``iters`` calls in a row."""
    t = time.perf_counter()
    for _ in range(iters):
        fn()
    return (time.perf_counter() - t) / iters * 1e3


def interleaved_ms(fns: Dict[str, Callable[[], object]], iters: int, rounds: int) -> Dict[str, List[float]]:
    """Per function, its :func:`mean_ms` of each of ``rounds`` rounds, the functions
    alternating within every round (a benchmark takes the best round: the least
    disturbed by other load)."""
    samples: Dict[str, List[float]] = {k: [] for k in fns}
    for _ in range(rounds):
        for k, f in fns.items():
            samples[k].append(mean_ms(f, iters))
    return samples
