"""Big NumPy arrays on transparent huge pages, for the log tools' hour-long arrays.

A fresh ``np.empty`` of 1.8 GB (an hour of /tick records) costs one page fault per
4 KiB page when first written; on this project's test machines (virtual machines)
touching 1.8 GB that way took 6.2 s, against 1.4 s for the same memory mapped with
``MADV_HUGEPAGE`` (2 MiB pages; Debian's default THP mode is ``madvise``, so the
request is needed). ``empty`` gives such an array for sizes where it matters and a
plain ``np.empty`` below that or where the kernel has no THP.
"""
from __future__ import annotations

import mmap
from typing import Any

import numpy as np

__all__ = ["empty", "HUGE_MIN_BYTES"]

HUGE_MIN_BYTES = 16 << 20


def empty(shape: Any, dtype: Any = np.uint8) -> np.ndarray:
    """An uninitialised (in fact zero-filled when large) C-contiguous array."""
    dtype = np.dtype(dtype)
    shape = (shape,) if np.isscalar(shape) else tuple(shape)
    nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if nbytes < HUGE_MIN_BYTES:
        return np.empty(shape, dtype)
    mm = mmap.mmap(-1, nbytes)
    if hasattr(mmap, "MADV_HUGEPAGE"):
        try:
            mm.madvise(mmap.MADV_HUGEPAGE)
        except OSError:
            pass        # no THP in this kernel: 4 KiB pages, correct and slower
    return np.frombuffer(mm, dtype).reshape(shape)
