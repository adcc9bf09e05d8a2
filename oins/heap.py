"""Freed heap memory handed back to the system (glibc's ``malloc_trim``).

A flight allocates and frees frame-sized arrays (1-4 MB) in several threads for hours. Once
glibc's dynamic mmap threshold has grown past that size, malloc serves them from its arenas,
and a freed block between live ones stays resident: after seed-male's first 30 minutes,
before these releases, the arenas held 188 MB free beside 467 MB in use (``mallinfo2``, 4
threads), which the resident size counted (``benchmarks/run_memory.py seed-male OUT --duration
1800`` logs the arenas' use and free memory beside the resident size each second).
:func:`release` asks glibc to return the free pages (``malloc_trim(0)``, which also gives back
whole free pages inside the arenas); the runner calls it after each stage and the navigation
loop once a minute of flight. Nothing changes in what the process computes.
Without glibc (another C library, another system) it does nothing.
"""

from __future__ import annotations

import ctypes
import functools
import logging

log = logging.getLogger(__name__)


@functools.cache
def _malloc_trim():
    try:
        fn = ctypes.CDLL(None).malloc_trim  # the process's own C library
    except (OSError, AttributeError):
        log.debug("no malloc_trim in this C library: freed heap memory stays with the process")
        return None
    fn.argtypes = [ctypes.c_size_t]
    fn.restype = ctypes.c_int
    return fn


def release() -> bool:
    """Return the heap's free pages to the system; False where the C library cannot be asked
    (then nothing happens). The GIL is released meanwhile (a ctypes call)."""
    fn = _malloc_trim()
    if fn is None:
        return False
    fn(0)
    return True


__all__ = ["release"]
