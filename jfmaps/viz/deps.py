"""The ``viz`` extra's optional dependencies (host-only): `require` checks that matplotlib
or plotly can be imported and raises `VizDependencyError`, naming the install command
``pip install "jfmaps[viz]"``, when one is missing. The viz modules import them inside the
functions that need them, so importing jfmaps or running the CLI does not pay for them.
"""

from __future__ import annotations


class VizDependencyError(ImportError):
    """matplotlib or plotly is missing; the message gives the install command."""


def require(*modules: str) -> None:
    """Check that the ``viz`` extra's modules are importable.

    Args:
        modules: module names, e.g. ``"matplotlib"``, ``"plotly"``.

    Raises:
        VizDependencyError: one is missing.
    """
    import importlib.util

    for name in modules:
        if importlib.util.find_spec(name) is None:
            raise VizDependencyError(
                f'pictures and the viewer need {name}, which is not installed: pip install "jfmaps[viz]"'
            )
