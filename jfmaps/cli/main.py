"""The ``jfmaps`` command line, a thin layer over the public API (host-only): the parser of
the commands (one module each in `jfmaps.cli`, shared parts in `jfmaps.cli.common`) and
`main`, where an error in the input gives one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import atexit
import gc
import sys
import warnings

from jfmaps.cli import demo, evaluate, learn, match, train, transfer, view
from jfmaps.cli import eval as eval_  # the module of `jfmaps eval`; `eval` is a builtin
from jfmaps.cli.common import setup_jax, warn
from jfmaps.cli.settings_file import apply_settings_file, settings_toml

COMMANDS = (match, eval_, view, transfer, evaluate, learn, train, demo)  # in the order `jfmaps --help` lists them


def build_parser() -> argparse.ArgumentParser:
    from jfmaps import __version__

    parser = argparse.ArgumentParser(prog="jfmaps", description="Functional maps in JAX.")
    parser.add_argument("--version", action="version", version=f"jfmaps {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    for command in COMMANDS:
        command.add_parser(sub)
    return parser


def console_main(argv: list[str] | None = None) -> int:
    """Entry point of the ``jfmaps`` console script and of ``python -m jfmaps.cli``:
    `main`, with the interpreter's last garbage collections left to the operating system.

    At exit they walk every object JAX, SciPy and jfmaps made (0.3-0.4 s of a warm match's
    wall on this machine, `bench_end_to_end --part exit`); `gc.freeze`, registered here
    as an atexit handler after JAX's (atexit runs the last registered first), moves them
    out of the collector's reach. The other handlers (JAX's included) still run and the
    streams are flushed; only finalizers that Python does not promise at exit are skipped
    (as spack does, spack/spack#53020). A process that calls `main` itself (a notebook, a
    test) keeps its collections."""
    atexit.unregister(gc.freeze)  # (once, however often it runs in one process)
    atexit.register(gc.freeze)
    return main(argv)


def main(argv: list[str] | None = None) -> int:
    """The ``jfmaps`` command line on ``argv`` (default ``sys.argv[1:]``); returns the exit
    status. The console script runs it through `console_main`."""
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # the command as given (training records keep it)
    from jfmaps.hostmem import disable_numpy_huge_pages
    from jfmaps.mesh.record import MeshError, MeshWarning
    from jfmaps.spectral.eigensolve import BasisError
    from jfmaps.viz import VizDependencyError

    disable_numpy_huge_pages()  # (jfmaps.hostmem: the first touch of huge pages stalls)
    setup_jax()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("always", MeshWarning)
            warnings.showwarning = _warning_line
            if getattr(args, "config", None):
                apply_settings_file(args)
            if getattr(args, "print_config", False):
                print(settings_toml(args), end="")
                return 0
            return args.func(args)
    except (MeshError, BasisError, ValueError, OSError, RuntimeError, VizDependencyError) as exc:
        print(f"jfmaps: error: {exc}", file=sys.stderr)
        return 2


def _warning_line(message, category, filename, lineno, file=None, line=None):
    warn(message)


if __name__ == "__main__":
    sys.exit(console_main())
