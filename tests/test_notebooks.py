"""Every notebook in notebooks/ runs top to bottom in a Jupyter kernel (nbclient), in
fast mode: ``JFMAPS_FAST=1`` in the kernel's environment, which each notebook reads in its
first cell to use smaller bases, fewer pairs and fewer steps.

Each notebook is executed as a temporary copy, in a temporary working folder (the
committed file is never rewritten), under a wall-clock budget for the whole notebook; a
cell error or an exhausted budget fails the test.

The notebooks stay honest: each one's last cell prints its key numbers as one line,
``SUMMARY {json}``, and its metadata records that line's dict for a full run
(``metadata.jfmaps.summary``) and for a fast one (``summary_fast``), both written by
``python notebooks/refresh.py NAME`` (which also rewrites the committed outputs from the
full run). The fast run here must reproduce ``summary_fast`` (to a relative 1e-3), and
the committed Summary output must be ``summary``: a notebook whose committed results no
longer follow from the code fails.
"""

import json
import math
import shutil
import time
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
NOTEBOOK_BUDGET_S = 300  # per notebook, kernel start included; fast mode takes 20-90 s on 2 busy cores
SUMMARY = "SUMMARY "  # the prefix of the line printed by each notebook's Summary cell
REL_TOL, ABS_TOL = 1e-3, 1e-6  # a fast run against its recorded summary (printed to 4 digits)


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


def printed_summary(nb) -> dict:
    """The dict of the notebook's ``SUMMARY {...}`` output line (exactly one, on stdout)."""
    lines = [
        line[len(SUMMARY) :]
        for cell in nb.cells
        if cell.cell_type == "code"
        for out in cell.get("outputs", [])
        if out.get("output_type") == "stream" and out.get("name") == "stdout"
        for line in out["text"].splitlines()
        if line.startswith(SUMMARY)
    ]
    assert len(lines) == 1, f"expected one {SUMMARY.strip()} line in the outputs, found {len(lines)}"
    return json.loads(lines[0])


def recorded(nb, name: str, key: str) -> dict:
    """``metadata.jfmaps[key]`` of a notebook."""
    record = nb.metadata.get("jfmaps", {})
    assert key in record, f"{name}: no metadata.jfmaps.{key}; run `python notebooks/refresh.py {name}`"
    return record[key]


def close(a, b) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(a, b, rel_tol=REL_TOL, abs_tol=ABS_TOL)
    return a == b


def summary_mismatches(name: str, got: dict, want: dict, what: str, same=close) -> list[str]:
    """One line per differing key of ``got`` (this run) against ``want`` (``what``)."""
    fix = f"run `python notebooks/refresh.py {name}`"
    if set(got) != set(want):
        return [f"{name}: summary keys {sorted(got)} against {what} {sorted(want)}; {fix}"]
    return [
        f"{name}: {key!r} is {got[key]!r}, {what} records {want[key]!r}; {fix}"
        for key in want
        if not same(got[key], want[key])
    ]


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
    want = recorded(nbformat.read(path, as_version=4), path.name, "summary_fast")
    nb = execute(path, tmp_path)
    bad = summary_mismatches(path.name, printed_summary(nb), want, "metadata.jfmaps.summary_fast")
    assert not bad, "the fast run no longer gives the recorded numbers:\n" + "\n".join(bad)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_outputs_are_the_recorded_run(path):
    """The committed Summary output is the recorded full run's (``metadata.jfmaps.summary``),
    so the outputs and the recorded numbers come from one run."""
    nb = nbformat.read(path, as_version=4)
    want = recorded(nb, path.name, "summary")
    bad = summary_mismatches(path.name, printed_summary(nb), want, "metadata.jfmaps.summary", same=lambda a, b: a == b)
    assert not bad, "the committed outputs are not those of the recorded run:\n" + "\n".join(bad)


def test_summary_mismatch_names_notebook_key_values_and_remedy():
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("")])
    nb.cells[0].outputs = [nbformat.v4.new_output("stream", name="stdout", text='x\nSUMMARY {"a": 0.1234, "b": 2.0}\n')]
    got = printed_summary(nb)
    assert got == {"a": 0.1234, "b": 2.0}
    assert summary_mismatches("n.ipynb", got, {"a": 0.12345, "b": 2.001}, "m") == []  # within 1e-3
    (line,) = summary_mismatches("n.ipynb", got, {"a": 0.1234, "b": 2.01}, "m")
    assert all(s in line for s in ("n.ipynb", "'b'", "2.0", "2.01", "python notebooks/refresh.py n.ipynb"))
    (line,) = summary_mismatches("n.ipynb", got, {"a": 0.1234}, "m")
    assert "keys" in line
    nb.cells[0].outputs.append(nb.cells[0].outputs[0])
    with pytest.raises(AssertionError, match="found 2"):
        printed_summary(nb)


def test_there_are_notebooks():
    assert NOTEBOOKS


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_file_is_small(path):
    """Committed with outputs, pictures included, a notebook stays under 2 MB."""
    assert path.stat().st_size < 2_000_000
