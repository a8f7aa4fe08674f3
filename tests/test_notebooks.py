"""Every notebook in notebooks/ runs top to bottom in a Jupyter kernel (nbclient), in
fast mode: ``JFMAPS_FAST=1`` in the kernel's environment, which each notebook reads in its
first cell to use smaller bases, fewer pairs and fewer steps.

Each notebook is executed as a temporary copy, in a temporary working folder (the
committed file is never rewritten), under a wall-clock budget for the whole notebook; a
cell error or an exhausted budget fails the test.
"""

import math
import shutil
import time
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
NOTEBOOK_BUDGET_S = 300  # per notebook, kernel start included; fast mode takes 20-90 s on 2 busy cores


def execute(path: Path, workdir: Path, budget_s: float = NOTEBOOK_BUDGET_S):
    """Execute a copy of ``path`` in ``workdir`` with the project's interpreter; return
    the executed notebook (also written over the copy, for a look after a failure)."""
    copy = workdir / path.name
    shutil.copyfile(path, copy)
    nb = nbformat.read(copy, as_version=4)
    deadline = time.monotonic() + budget_s
    client = NotebookClient(
        nb,
        # what is left of the notebook's budget bounds each cell
        timeout_func=lambda cell: max(1, math.ceil(deadline - time.monotonic())),
        startup_timeout=60,
        kernel_name="python3",
        resources={"metadata": {"path": str(workdir)}},
    )
    try:
        client.execute()
    finally:
        nbformat.write(nb, copy)
    return nb


@pytest.fixture(scope="session")
def xla_cache(tmp_path_factory):
    """One JAX compilation cache for the session's kernels: the notebooks' fast modes use
    the same sizes, so a program compiled by one notebook is loaded by the next."""
    return tmp_path_factory.mktemp("xla")


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, monkeypatch, tmp_path, xla_cache):
    # the kernel inherits this process' environment
    monkeypatch.setenv("JFMAPS_FAST", "1")
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(xla_cache))
    monkeypatch.setenv("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    execute(path, tmp_path)


def test_there_are_notebooks():
    assert NOTEBOOKS


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_file_is_small(path):
    """Committed with outputs, pictures included, a notebook stays under 2 MB."""
    assert path.stat().st_size < 2_000_000
