"""The docstrings' examples run: every ``>>>`` line of jfmaps that is not marked
``# doctest: +SKIP`` (illustrative examples that need meshes or data are) gives the output
written under it, as ``python -m pytest --doctest-modules jfmaps`` checks."""

from __future__ import annotations

import doctest
import importlib
import io
import pkgutil

import jfmaps


def _modules():
    for info in pkgutil.walk_packages(jfmaps.__path__, "jfmaps."):
        if not info.name.endswith("__main__"):  # (running it is the CLI)
            yield importlib.import_module(info.name)


def test_docstring_examples_give_their_outputs():
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    report = io.StringIO()
    ran = 0
    for module in [jfmaps, *_modules()]:
        for test in doctest.DocTestFinder().find(module, module.__name__):
            ran += runner.run(test, out=report.write).attempted
    assert ran >= 10, f"only {ran} docstring examples ran"
    assert runner.failures == 0, report.getvalue()


def test_a_wrong_example_is_a_failure():
    test = doctest.DocTestParser().get_doctest(">>> 1 + 1\n3\n", {}, "wrong", None, 0)
    runner = doctest.DocTestRunner()
    runner.run(test, out=lambda _: None)
    assert runner.failures == 1
