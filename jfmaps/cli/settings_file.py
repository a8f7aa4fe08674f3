"""Settings files (host-only): ``--config FILE.toml`` reads a command's settings by their
one name (the flag without its dashes: ``k = 30``, ``refine = "icp"``, ``w_comm = 0.5``,
``candidates = [[0.1, 0.001]]``), flags given on the command line win; ``--print-config``
writes the settings a call would use as such a file, and stops. Both cover the recipe and
its weights, and the transfer and training settings of ``jfmaps transfer`` and
``jfmaps learn``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def add_settings_file_flags(p) -> None:
    """``--config`` and ``--print-config``."""
    p.add_argument(
        "--config",
        metavar="FILE.toml",
        help="read the settings from a TOML file (names as the flags', e.g. k = 30); given flags win",
    )
    p.add_argument("--print-config", action="store_true", help="print this call's settings as TOML, and stop")


def _records(args: argparse.Namespace) -> list[type]:
    """The settings records whose flags this command has, besides the recipe."""
    from jfmaps.learn.config import LearnConfig
    from jfmaps.transfer.config import TransferConfig

    return [cls for cls in (TransferConfig, LearnConfig) if all(hasattr(args, n) for n in cls().to_flat())]


def _names(args: argparse.Namespace) -> list[str]:
    from jfmaps.matching.config import FLAT_NAMES, WEIGHT_FLAGS

    names = list(FLAT_NAMES) + list(WEIGHT_FLAGS)
    for cls in _records(args):
        names += [n for n in cls().to_flat() if n not in names]
    return names


def _read(path: Path) -> dict[str, Any]:
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib

    if not path.is_file():
        raise ValueError(f"--config {path}: no such file")
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"--config {path}: not a TOML file ({exc}); write it as `name = value` lines") from None


def apply_settings_file(args: argparse.Namespace) -> None:
    """Fill the settings flags not given on the command line from ``args.config``.

    Raises:
        ValueError: a missing or malformed file, or a name that is not one of this
            command's settings (one line naming the file and the name).
    """
    path = Path(args.config)
    values = _read(path)
    names = _names(args)
    from_file: list[str] = []
    for name, value in values.items():
        if name not in names:
            raise ValueError(f"--config {path}: {name!r} is not a setting of this command; known: {', '.join(names)}")
        if isinstance(value, dict):
            raise ValueError(f"--config {path}: {name} is a table; settings are `name = value` lines")
        if value == "auto":  # the record's automatic choice, as when the flag is not given
            continue
        if name == "candidates" and isinstance(value, list):
            value = tuple(tuple(c) if isinstance(c, list) else c for c in value)
        if name == "learn_terms" and isinstance(value, list):
            value = ",".join(map(str, value)) or "none"
        if getattr(args, name, None) is None:
            setattr(args, name, value)
            from_file.append(name)
    # a refinement chosen by a flag drops the file's fields of another refinement
    from jfmaps.matching.config import _REFINE_KINDS, FLAT_NAMES, MatchConfig

    kind = getattr(args, "refine", None) or MatchConfig().refine_kind
    for name in from_file:
        owner = FLAT_NAMES.get(name, (None, None))[0]
        if owner in _REFINE_KINDS.values() and owner is not _REFINE_KINDS[kind]:
            setattr(args, name, None)


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    raise TypeError(f"no TOML form for {value!r}")


def settings_toml(args: argparse.Namespace) -> str:
    """The settings this call would use (recipe, weights and the command's own records) as
    the lines of a ``--config`` file; "auto" settings are written as comments."""
    import numpy as np

    from jfmaps.cli.common import recipe
    from jfmaps.cli.flags import record_from_args
    from jfmaps.matching.config import WEIGHT_FLAGS

    config, weights = recipe(args)
    lines = ["# jfmaps settings (`--config FILE.toml`; a flag given on the command line wins)", "", "# the recipe"]
    for name, value in config.to_flat().items():
        lines.append(f"# {name} = auto" if value is None else f"{name} = {_toml(value)}")
    lines += ["", "# the energy's weights"]
    for name, (attr, _) in WEIGHT_FLAGS.items():
        w = np.asarray(getattr(weights, attr))
        lines.append(f"{name} = {_toml(float(w))}" if w.ndim == 0 else f"# {name}: learned per descriptor (--weights)")
    for cls in _records(args):
        lines += ["", f"# {cls.__name__}"]
        for name, value in record_from_args(args, cls).to_flat().items():
            lines.append(f"# {name} = auto" if value is None else f"{name} = {_toml(value)}")
    return "\n".join(lines) + "\n"
