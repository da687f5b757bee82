"""Shared timing helper of the benchmarks."""

import time


def best_of(fn, repeat):
    """(result of the last call, best wall time in s over ``repeat`` calls):
    the best run is the one least disturbed by other load on the machine."""
    ts, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t0)
    return out, min(ts)
