"""Compiled kernels that switch on once they are ready (numba, behind an AVAILABLE flag).

The scar and channel kernels (somv2v/scar/features_kernel.py, somv2v/channel/map_kernels.py) each
have a numpy twin that gives the same numbers. A node starts compiling (or loading from numba's
cache) in a background thread and keeps serving frames on numpy meanwhile; the kernel module's
``build`` compiles, exercises every signature the callers pass, then installs the compiled
functions and sets its AVAILABLE flag. Without numba nothing switches on.
"""
from __future__ import annotations

import threading
from typing import Callable


def compile_once(lock: threading.Lock, ready: Callable[[], bool], build: Callable, thread_name: str,
                 background: bool = False, after: Callable | None = None) -> bool:
    """Run ``build(jit)`` once under ``lock`` unless ``ready()``; jit = numba.njit(nogil=True, cache=True).
    False without numba. background: in a daemon thread (returns True at once). after: run first
    (another module's warm-up), so that two threads never import numba at once (concurrent imports
    of numpy.random can deadlock)."""
    if background:
        threading.Thread(target=compile_once, args=(lock, ready, build, thread_name, False, after),
                         name=thread_name, daemon=True).start()
        return True
    if after is not None:
        after()
    with lock:
        if ready():
            return True
        try:
            import numba
        except ImportError:
            return False
        # cache=True: the compiled code is kept beside the module (or in NUMBA_CACHE_DIR), so a respawned
        # node loads it instead of compiling again
        build(numba.njit(nogil=True, cache=True))
        return True
