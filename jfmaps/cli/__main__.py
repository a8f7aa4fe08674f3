"""``python -m jfmaps.cli``: the ``jfmaps`` command (`jfmaps.cli.main.main`), host-only."""

import sys

from jfmaps.cli.main import main

sys.exit(main())
