"""Keeping freed blocks in the heap: glibc takes the setting, and a large tensor allocated again then reuses the
pages of the one freed before it instead of faulting in fresh ones."""

import platform
import subprocess
import sys

import pytest

from pipeline.allocator import keep_freed_blocks

FAULTS = """
import resource, sys, torch
from pipeline.allocator import keep_freed_blocks
if sys.argv[1] == "keep":
    assert keep_freed_blocks()
size = 48 << 20  # above the 32 MB ceiling of glibc's own mmap threshold
for _ in range(2):
    torch.ones(size, dtype=torch.uint8)  # allocated, written, freed
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
torch.ones(size, dtype=torch.uint8)
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", FAULTS, mode], capture_output=True, text=True, check=True)
    return int(out.stdout.split()[-1])


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="mallopt is glibc's")
def test_a_large_tensor_reuses_the_freed_blocks_pages_instead_of_faulting_in_fresh_ones():
    default, kept = _faults("default"), _faults("keep")
    if default < 1000:
        pytest.skip(f"the default allocator faulted only {default} pages (huge pages?): nothing to compare")
    assert kept < default / 10, (kept, default)


def test_where_the_c_library_has_no_mallopt_nothing_changes(monkeypatch):
    monkeypatch.setattr("ctypes.util.find_library", lambda name: None)
    assert keep_freed_blocks() is False
