"""Keep freed memory in the process (glibc), so torch's large CPU tensors reuse warm pages.

By default glibc's ``free`` trims the heap and unmaps large blocks as soon as they are released,
so every forward pass over a chunk of frames faults fresh zero pages back in. Measured on this
2-core machine (validation of one synthetic sequence, one torch thread, training runs beside it),
two runs each: 2.1-2.2 million minor page faults, 4.2-4.3 s of system time against 3.1-3.3 s of
user time, 14.6-19.4 s wall; after :func:`keep_freed_memory`, 0.19-0.21 million faults, 0.3 s
system, 6.7-7.5 s wall, peak RSS 1.03-1.11 GB instead of 0.97-0.99. The cost is that the process
keeps its peak footprint until it exits: right for ``horizon validate`` and ``evaluate`` (inference
that reaches its peak every chunk), **wrong for ``horizon train``** with data workers: a worker
forked from a parent that kept ~9 GB of freed heap allocates into those inherited free chunks,
copying the shared pages, and two B = 8 runs side by side (9.1 and 10.2 GB instead of 6.7-6.9,
a worker at 9.7 GB) were OOM-killed on 24 GB (session 5). (onnxruntime has its own arena, so the
service does not need this.)
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

M_TRIM_THRESHOLD = -1  # glibc mallopt parameters (malloc.h)
M_TOP_PAD = -2
M_MMAP_THRESHOLD = -3


@functools.cache
def keep_freed_memory(top_pad: int = 1 << 30) -> bool:
    """Stop glibc from returning freed heap memory to the kernel; ``True`` when applied.

    Sets ``M_TRIM_THRESHOLD`` to its maximum (the heap is never trimmed), ``M_MMAP_THRESHOLD``
    to its maximum (large blocks come from the heap too, not from ``mmap``/``munmap`` per call;
    setting the others switches glibc's own raising of this threshold off) and ``M_TOP_PAD`` to
    ``top_pad`` bytes (the heap grows in large steps). A no-op returning ``False`` where the C
    library is not glibc (musl, macOS). Idempotent.
    """
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    # glibc before 2.35 caps the mmap threshold at 32 MiB (on 64-bit): fall back to that
    mmap = mallopt(M_MMAP_THRESHOLD, 2**31 - 1) or mallopt(M_MMAP_THRESHOLD, 32 << 20)
    return all((mmap, mallopt(M_TRIM_THRESHOLD, 2**31 - 1), mallopt(M_TOP_PAD, top_pad)))
