"""Shared timing helper of the benchmarks."""

from __future__ import annotations

import time


def best_of(repeat: int, fn):
    """(fastest wall time of ``repeat`` calls in seconds, the last call's result)."""
    times, result = [], None
    for _ in range(repeat):
        started = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - started)
    return min(times), result
