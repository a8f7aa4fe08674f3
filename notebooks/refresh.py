"""Regenerate the committed outputs and recorded summaries of the notebooks.

    python notebooks/refresh.py                  # every notebook in notebooks/
    python notebooks/refresh.py 03_refinement    # some (file names, with or without .ipynb)

For each notebook, two runs in a Jupyter kernel (nbclient, the ``python3`` kernel of this
interpreter):

1. in full (``JFMAPS_FAST`` unset), with ``notebooks/`` as the working folder; its outputs
   are written back into the notebook, and the one-line summary its last cell prints
   (``SUMMARY {...}``) is recorded as ``metadata.jfmaps.summary``;
2. in the test suite's fast mode (``JFMAPS_FAST=1``), on a copy in a temporary folder as
   ``tests/test_notebooks.py`` runs it; its summary is recorded as
   ``metadata.jfmaps.summary_fast``.

The notebook file is written once, after both runs succeeded. The test suite re-runs each
notebook in fast mode and compares its summary with ``summary_fast``, and checks that the
committed summary output is ``summary``; after a change of the code that moves a notebook's
numbers, run this script for it and commit the notebook. Full runs take minutes each (the
shared data, where a notebook finds it, and training).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import nbformat
from nbclient import NotebookClient

HERE = Path(__file__).resolve().parent
PREFIX = "SUMMARY "
CELL_TIMEOUT_S = 3600  # per cell; a full run trains models


def read_summary(nb) -> dict:
    """The dict printed by the notebook's ``SUMMARY {...}`` line (exactly one in its
    outputs)."""
    found = []
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        for out in cell.get("outputs", []):
            if out.get("output_type") == "stream" and out.get("name") == "stdout":
                found += [line[len(PREFIX) :] for line in out["text"].splitlines() if line.startswith(PREFIX)]
    if len(found) != 1:
        raise ValueError(f"expected one {PREFIX.strip()} line in the outputs, found {len(found)}")
    return json.loads(found[0])


def execute(nb, workdir: Path, fast: bool):
    """Execute ``nb`` in place in a fresh kernel started in ``workdir``, ``JFMAPS_FAST=1``
    in its environment when ``fast`` (unset otherwise)."""
    env = {k: v for k, v in os.environ.items() if k != "JFMAPS_FAST"}
    if fast:
        env["JFMAPS_FAST"] = "1"
    client = NotebookClient(
        nb,
        timeout=CELL_TIMEOUT_S,
        startup_timeout=120,
        kernel_name="python3",
        record_timing=False,  # no execution timestamps in the committed cells
        resources={"metadata": {"path": str(workdir)}},
    )
    client.execute(env=env)
    return nb


def refresh(path: Path) -> dict:
    """Run ``path`` in full (outputs written back) and in fast mode, record both summaries
    in its metadata; return the metadata record."""
    source = nbformat.read(path, as_version=4)
    t0 = time.monotonic()
    full = execute(copy.deepcopy(source), path.parent, fast=False)
    t1 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="jfmaps_nb_") as tmp:
        fast = execute(copy.deepcopy(source), Path(tmp), fast=True)
    t2 = time.monotonic()
    record = {"summary": read_summary(full), "summary_fast": read_summary(fast)}
    full.metadata["jfmaps"] = record
    nbformat.validate(full)
    nbformat.write(full, path)
    print(f"{path.name}: full {t1 - t0:.0f} s, fast {t2 - t1:.0f} s", flush=True)
    for mode, summary in record.items():
        print(f"  {mode:12s} {json.dumps(summary)}", flush=True)
    return record


def resolve(name: str) -> Path:
    """A notebook of notebooks/ by its file name, with or without ``.ipynb`` (or a path)."""
    p = Path(name)
    for cand in (p, HERE / p.name, HERE / f"{p.name}.ipynb"):
        if cand.suffix == ".ipynb" and cand.is_file():
            return cand.resolve()
    raise SystemExit(f"no notebook {name!r} in {HERE}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", metavar="NAME", help="notebooks to refresh (default: all)")
    args = parser.parse_args(argv)
    paths = [resolve(n) for n in args.names] if args.names else sorted(HERE.glob("*.ipynb"))
    for path in paths:
        refresh(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
