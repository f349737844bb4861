"""``horizon.memory.keep_freed_memory``: freed heap memory is reused instead of faulted back in."""

from __future__ import annotations

import subprocess
import sys

import pytest

# Rounds of eight 8 MB buffers, touched and freed: the pattern of a forward pass over a chunk.
PROBE = """
import resource, sys
import numpy as np
from horizon.memory import keep_freed_memory
applied = keep_freed_memory() if sys.argv[1] == "keep" else None
def round_trip():
    buffers = [np.ones(1 << 20) for _ in range(8)]  # 8 x 8 MB, every page written
    del buffers
round_trip()  # warm-up: the first round faults its pages in either way
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(10):
    round_trip()
print(applied, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(mode: str) -> tuple[str, int]:
    out = subprocess.run(
        [sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True
    ).stdout.split()
    return out[0], int(out[1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's allocator")
def test_freed_memory_is_reused_instead_of_faulted_back_in() -> None:
    applied, kept = _faults("keep")
    if applied != "True":
        pytest.skip("not glibc: keep_freed_memory is a no-op here")
    _, default = _faults("default")
    # glibc's default gives some rounds fresh pages (measured here: ~41,000 faults, 0 when kept)
    assert default > 10_000
    assert kept < default / 10
