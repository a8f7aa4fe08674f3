"""Host memory advice, process-wide: NumPy's transparent huge pages (host-only).

NumPy asks the kernel for transparent huge pages (``madvise(MADV_HUGEPAGE)``) for every
large array. Where the kernel compacts memory to find them on the page fault (THP
``defrag=madvise``, the common default) or a virtual machine hands freed memory back to
its host (free page reporting), the first touch of such memory stalls, and a dense
`jfmaps match` with it (measured: bench/RESULTS.md, Dense meshes).
`jfmaps match` (the function and the command line) therefore runs without NumPy's advice
(with THP ``enabled=always`` the kernel may still use huge pages, without compacting for
them); an explicit ``NUMPY_MADVISE_HUGEPAGE`` in the environment (NumPy's own switch, read
at its import) always wins, and then nothing here changes NumPy's setting. The setting is
process-wide: while one thread is inside `no_numpy_huge_pages`, every thread's new arrays
go without the advice (memory reused from the allocator's heap keeps what it had).
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator

HUGEPAGE_ENV = "NUMPY_MADVISE_HUGEPAGE"


_LOCK = threading.Lock()


_depth = 0  # threads inside `no_numpy_huge_pages`


_saved = True  # NumPy's setting when the first of them entered


def _switches():
    """NumPy's (private) getter and setter of its huge-page advice (both since NumPy 1.23)."""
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
    """No huge-page advice for NumPy's new arrays while a thread is inside the block (in
    every thread: the setting is process-wide), then NumPy's previous setting again once
    the last thread inside has left, unless ``NUMPY_MADVISE_HUGEPAGE`` has been set
    meanwhile (`disable_numpy_huge_pages`); nothing changes when it is set on entry.

    Example:
        >>> with no_numpy_huge_pages():
        ...     x = np.ones(2**24)  # 128 MiB without NumPy's huge-page advice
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
            if _depth == 0 and HUGEPAGE_ENV not in os.environ:
                set_(_saved)
