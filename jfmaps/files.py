"""Atomic file writes (host-only): a file is written next to its destination and renamed
into place, so a reader never sees a partial file and an interrupted write leaves the old
one.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path


def atomic_write(path: str | os.PathLike, write) -> None:
    """Write a file atomically: ``write(tmp_path)`` then rename over ``path``.

    A reader never sees a half-written file, and an interrupted write leaves the old file.
    The file gets the usual permissions of a new file (``0o666`` less the umask), not the
    private ``0o600`` of a temporary one.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp" + p.suffix, dir=p.parent)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _read_umask() -> int:
    """The process's umask, read once at import (reading it means setting it, which is not
    safe while other threads create files)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_UMASK = _read_umask()
