"""``python -m jfmaps.cli``: the ``jfmaps`` command (`jfmaps.cli.main.console_main`), host-only."""

import sys

from jfmaps.cli.main import console_main

sys.exit(console_main())
