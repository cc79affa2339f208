"""Keep numpy's OpenBLAS on one thread while the renderer runs.

The renderer's matrix products are small (160x160 blur and upsampling matrices). On this
2-core machine shared with other jobs, multithreaded OpenBLAS spun on them and rendered
30x slower (19.5 vs 584 frames/s measured for 300 frames); one thread is also what the
frames/s budget assumes. The library is found among the process's loaded objects (Linux
/proc/self/maps); where it cannot be found, nothing changes.
"""
from __future__ import annotations

import ctypes
from contextlib import contextmanager
from functools import lru_cache

_NAMES = [(f"{prefix}_get_num_threads{suffix}", f"{prefix}_set_num_threads{suffix}")
          for prefix in ("scipy_openblas", "openblas") for suffix in ("64_", "")]


@lru_cache(maxsize=1)
def _openblas_controls():
    try:
        with open("/proc/self/maps") as maps:
            paths = sorted({line.split()[-1] for line in maps if "openblas" in line.lower() and "/" in line})
    except OSError:
        return None
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for get_name, set_name in _NAMES:
            if hasattr(lib, get_name) and hasattr(lib, set_name):
                return getattr(lib, get_name), getattr(lib, set_name)
    return None


@contextmanager
def single_thread_blas():
    """Within the block, OpenBLAS (if found) uses one thread; the previous count is restored after."""
    controls = _openblas_controls()
    if controls is None:
        yield
        return
    get_threads, set_threads = controls
    previous = get_threads()
    set_threads(1)
    try:
        yield
    finally:
        set_threads(previous)
