"""Keeping freed blocks in the heap: with the setting, a large tensor is served from glibc's heap and its bytes stay
there when it is freed, ready for the next step's tensors; without it, the tensor is a mapping of its own that
is handed back to the kernel (and mapped and zeroed afresh next time)."""

import ctypes
import platform
import subprocess
import sys

import pytest

from pipeline.allocator import keep_freed_blocks

HEAP = """
import ctypes, sys, torch
from pipeline.allocator import keep_freed_blocks

class MallInfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in
                "arena ordblks smblks hblks hblkhd usmblks fsmblks uordblks fordblks keepcost".split()]

libc = ctypes.CDLL(None)
libc.mallinfo2.restype = MallInfo2
if sys.argv[1] == "keep":
    assert keep_freed_blocks()
tensor = torch.ones(48 << 20, dtype=torch.uint8)  # above the 32 MB ceiling of glibc's own mmap threshold
mapped = libc.mallinfo2().hblkhd  # bytes in blocks mapped on their own
del tensor
print(mapped >> 20, libc.mallinfo2().fordblks >> 20)  # MB mapped while alive, MB free in the heap once freed
"""


def _heap(mode: str) -> tuple[int, int]:
    out = subprocess.run([sys.executable, "-c", HEAP, mode], capture_output=True, text=True, check=True)
    mapped, free = out.stdout.split()
    return int(mapped), int(free)


@pytest.mark.skipif(
    platform.libc_ver()[0] != "glibc" or not hasattr(ctypes.CDLL(None), "mallinfo2"),
    reason="mallopt and mallinfo2 are glibc's (2.33 and later)",
)
def test_a_large_tensor_lives_in_the_heap_and_its_freed_bytes_stay_there():
    default_mapped, default_free = _heap("default")
    kept_mapped, kept_free = _heap("keep")
    assert default_mapped >= 48 and default_free < 48  # its own mapping, handed back when freed
    assert kept_mapped < 48 <= kept_free  # in the heap, and kept there for reuse


def test_where_the_c_library_has_no_mallopt_nothing_changes(monkeypatch):
    monkeypatch.setattr("ctypes.util.find_library", lambda name: None)
    assert keep_freed_blocks() is False
