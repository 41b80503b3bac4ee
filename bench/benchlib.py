"""What every benchmark under bench/ shares: timing one call with its traced peak memory."""
from __future__ import annotations

import time
import tracemalloc


def measure(fn, *args, **kwargs):
    """``(result, seconds, peak_bytes)`` of one call; peak is what tracemalloc sees
    (NumPy allocations are traced, numba's small scratch buffers are not)."""
    tracemalloc.start()
    t0 = time.perf_counter()
    result = fn(*args, **kwargs)
    dt = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return result, dt, peak
