"""Helpers shared by the benchmark scripts: timing, the shared data, machine facts."""

from __future__ import annotations

import os
import platform
import statistics
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from jfmaps.datasets import find_shared_data  # noqa: E402


def shared_root() -> Path:
    root = find_shared_data()
    if root is None:
        raise SystemExit("shared data not found: set JFMAPS_DATA to the shared/data folder")
    return root


def median_time(fn, repeats: int) -> tuple[float, object]:
    """Median wall time of ``fn()`` over ``repeats`` calls (results blocked), and the last result."""
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def machine() -> str:
    import numpy
    import scipy

    try:
        import pyFM._version as pv

        pyfm = pv.__version__
    except Exception:
        pyfm = "absent"
    cpu = platform.processor() or platform.machine()
    return (
        f"{os.cpu_count()} cores ({cpu}), Python {platform.python_version()}, jax {jax.__version__}, "
        f"numpy {numpy.__version__}, scipy {scipy.__version__}, pyfmaps {pyfm}"
    )
