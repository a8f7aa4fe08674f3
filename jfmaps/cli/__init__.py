"""The ``jfmaps`` command line (host)."""

from jfmaps.cli.main import build_parser, console_main, main
