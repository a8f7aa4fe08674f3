"""Settings records: frozen dataclasses whose fields carry their flat name (the keyword of
the API and the flag of the CLI, one name per setting) and their help text, and the
checks the records run on construction. The recipe (`jfmaps.matching.config`), the
transfer (`jfmaps.transfer.config`) and the training (`jfmaps.learn.config`) records are
built from them; `jfmaps.cli.flags` generates the command-line flags from the same
fields."""

from __future__ import annotations

import dataclasses
from typing import Any, Literal, get_args, get_type_hints


def setting(default: Any, flat: str, help: str, parse: Any = None) -> Any:
    """A record field with its flat name (API keyword and CLI flag) and help text;
    ``parse``: how the field's value is read from a flag's text, for values that are not a
    scalar (e.g. names, comma-separated)."""
    metadata = {"flat": flat, "help": help} | ({"parse": parse} if parse is not None else {})
    return dataclasses.field(default=default, metadata=metadata)


def flat_of(cls: type, name: str) -> str:
    """The flat name of field ``name`` of record class ``cls``."""
    return next(f.metadata["flat"] for f in dataclasses.fields(cls) if f.name == name)


def check_int(record: Any, *names: str, minimum: int = 1) -> None:
    """Raise `ValueError` naming the flat name when a field is not an integer >= minimum."""
    for name in names:
        value = getattr(record, name)
        if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
            raise ValueError(f"{flat_of(type(record), name)} must be an integer >= {minimum}, got {value!r}")


def check_number(record: Any, *names: str, positive: bool = False) -> None:
    """Raise `ValueError` naming the flat name when a field is not a non-negative (or, with
    ``positive``, a positive) finite number."""
    import math

    for name in names:
        value = getattr(record, name)
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
        if not ok or value < 0 or (positive and value == 0):
            need = "a positive" if positive else "a non-negative"
            raise ValueError(f"{flat_of(type(record), name)} must be {need} number, got {value!r}")


def check_choices(record: Any) -> None:
    """Raise `ValueError` naming the flat name when a `Literal` field holds another value."""
    hints = get_type_hints(type(record))
    for f in dataclasses.fields(record):
        choices = get_args(hints[f.name]) if getattr(hints[f.name], "__origin__", None) is Literal else None
        if choices and getattr(record, f.name) not in choices:
            raise ValueError(f"{f.metadata['flat']} must be one of {choices}, got {getattr(record, f.name)!r}")


def to_flat(record: Any) -> dict[str, Any]:
    """A record's settings by flat name."""
    return {f.metadata["flat"]: getattr(record, f.name) for f in dataclasses.fields(record) if "flat" in f.metadata}


def replace_flat(record: Any, **flat: Any) -> Any:
    """``record`` with some settings replaced by flat name.

    Raises:
        ValueError: an unknown name (the message lists the known ones), or an invalid
            value (from the record's checks).
    """
    names = {f.metadata["flat"]: f.name for f in dataclasses.fields(record) if "flat" in f.metadata}
    unknown = set(flat) - set(names)
    if unknown:
        raise ValueError(f"unknown settings {sorted(unknown)}; known: {sorted(names)}")
    return dataclasses.replace(record, **{names[n]: v for n, v in flat.items()})
