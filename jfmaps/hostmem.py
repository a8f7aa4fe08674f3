"""Host memory, process-wide: NumPy's transparent huge pages, and the memory mappings
of JAX's compiled programs (host-only; JAX is imported only to drop its caches).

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

JAX's caches keep every program compiled in the process, and on the CPU each one holds
about nine memory mappings (jaxlib 0.9: code, data and unwind tables of XLA's JIT); a
default `match` of a new pair of vertex counts adds about 1,200. At the kernel's limit
(``vm.max_map_count``, 65,530 by default, about 55 such pairs) XLA's JIT fails to allocate
("LLVM compilation error: Cannot allocate memory") and the process dies in a segmentation
fault (README, "Dependencies"). `release_compiled_programs` drops JAX's caches before
that: `match` and each bucket of `jfmaps.matching.batch.iter_match_pairs` call it.
"""

from __future__ import annotations

import contextlib
import os
import threading
from collections.abc import Iterator

HUGEPAGE_ENV = "NUMPY_MADVISE_HUGEPAGE"

MAP_LIMIT_SHARE = 0.5  # of vm.max_map_count in use before the compiled programs are dropped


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
        >>> import numpy as np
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


def memory_mappings() -> tuple[int, int] | None:
    """(memory mappings of this process, the kernel's limit ``vm.max_map_count``), or None
    where /proc does not tell (not Linux)."""
    try:
        with open("/proc/self/maps", "rb") as maps:
            count = sum(1 for _ in maps)
        with open("/proc/sys/vm/max_map_count") as limit:
            return count, int(limit.read())
    except (OSError, ValueError):
        return None


def release_compiled_programs(share: float = MAP_LIMIT_SHARE) -> bool:
    """Drop JAX's compiled programs (``jax.clear_caches()``) when this process holds more
    than ``share`` of the kernel's limit of memory mappings; True when it did. Programs
    compiled before then compile again when next called (or load from JAX's persistent
    cache where it is on). Nothing happens where /proc does not tell.

    Example:
        >>> release_compiled_programs(share=1.0)  # never above the whole limit
        False
    """
    used = memory_mappings()
    if used is None or used[0] <= share * used[1]:
        return False
    import jax

    jax.clear_caches()
    return True
