"""keep_freed_memory: repeated query batches stop faulting their pages in (counted, not timed)."""
from __future__ import annotations

import resource
import sys

import pytest
import torch

from phorhum_cli.io.memory import keep_freed_memory


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc only")
def test_freed_blocks_are_reused_by_the_next_batch():
    assert keep_freed_memory() is True
    assert keep_freed_memory() is True  # idempotent
    x = torch.ones(4096, 2048)  # 32 MB: mmapped by default glibc, and unmapped on free
    for _ in range(3):  # warm up: the heap grows once
        y = x * 2.0
        del y

    def faults_of_ten() -> int:
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        for _ in range(10):
            y = x * 2.0
            del y
        return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

    # without it: 10 x 8192 pages faulted in again; with it, the block is reused. The best of
    # three rounds: run first in a fresh process, torch's worker threads start during the first
    # products and their own blocks can land above the freed one once (16k-25k faults in one
    # round, about half the time)
    faults = min(faults_of_ten() for _ in range(3))
    assert faults < 2000, faults
