"""Host memory advice, process-wide: NumPy's transparent huge pages (host-only).

NumPy asks the kernel for transparent huge pages (``madvise(MADV_HUGEPAGE)``) for every
large array. Where the kernel compacts memory to find them on the page fault (THP
``defrag=madvise``, the common default) or a virtual machine hands freed memory back to
its host (free page reporting), the first touch of such memory stalls: on the bench
machine 1 GiB took 6-11 s against 0.3 s in 4 KiB pages, and a 446k-vertex
`jfmaps match` 63-70 s against 55-58 s (bench/RESULTS.md, "Dense meshes"). `jfmaps match`
(the function and the command line) therefore allocates without them; an explicit
``NUMPY_MADVISE_HUGEPAGE`` in the environment (NumPy's own switch, read at its import)
always wins, and then nothing here changes NumPy's setting.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator

__all__ = ["HUGEPAGE_ENV", "disable_numpy_huge_pages", "no_numpy_huge_pages"]

HUGEPAGE_ENV = "NUMPY_MADVISE_HUGEPAGE"
_LOCK = threading.Lock()
_depth = 0  # threads inside `no_numpy_huge_pages`
_saved = True  # NumPy's setting when the first of them entered


def _switches():
    """NumPy's (private, stable since 1.16) getter and setter of its huge-page advice."""
    try:
        from numpy._core import multiarray
    except ImportError:  # NumPy 1.x
        from numpy.core import multiarray
    return multiarray._get_madvise_hugepage, multiarray._set_madvise_hugepage


def disable_numpy_huge_pages() -> None:
    """For a process's entry point (the command line): no huge pages for NumPy's arrays
    from now on, in this process and in the processes it spawns (through the environment),
    unless ``NUMPY_MADVISE_HUGEPAGE`` is already set."""
    if HUGEPAGE_ENV in os.environ:
        return
    os.environ[HUGEPAGE_ENV] = "0"
    _switches()[1](False)


@contextlib.contextmanager
def no_numpy_huge_pages() -> Iterator[None]:
    """No huge pages for the NumPy arrays allocated inside the block (any thread), then
    NumPy's previous setting again once the last thread inside has left; nothing changes
    when ``NUMPY_MADVISE_HUGEPAGE`` is set.

    Example:
        >>> with no_numpy_huge_pages():
        ...     x = np.ones(2**24)  # 128 MiB in 4 KiB pages
    """
    global _depth, _saved
    if HUGEPAGE_ENV in os.environ:
        yield
        return
    get, set_ = _switches()
    with _LOCK:
        if _depth == 0:
            _saved = get()
            set_(False)
        _depth += 1
    try:
        yield
    finally:
        with _LOCK:
            _depth -= 1
            if _depth == 0:
                set_(_saved)
