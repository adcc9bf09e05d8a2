"""oins.heap.release: freed arena memory between live blocks goes back to the system."""

import gc
import resource
import sys

import numpy as np
import pytest

from oins import heap


def _rss_bytes() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize()


@pytest.mark.skipif(not sys.platform.startswith("linux") or heap._malloc_trim() is None, reason="glibc only")
def test_release_returns_the_free_pages_between_live_blocks():
    """200 blocks of 1 MB served from the arena (a freed 16 MB block first raises glibc's mmap
    threshold), every other one freed: 100 MB free in holes the heap's top cannot give back.
    The resident size drops by at least half of it after release (every hole is 256 whole
    pages), and the live blocks keep their contents."""
    big = np.ones(16 << 20, np.uint8)
    del big  # glibc raises its mmap threshold to this size: the next 1 MB blocks come from the arena
    blocks = [np.full(1 << 20, k % 251, np.uint8) for k in range(200)]
    keep = blocks[1::2]
    del blocks
    gc.collect()
    before = _rss_bytes()
    assert heap.release() is True
    after = _rss_bytes()
    assert before - after > 50 << 20, (before >> 20, after >> 20)
    assert all(int(b[0]) == int(b[-1]) == (2 * i + 1) % 251 for i, b in enumerate(keep))
