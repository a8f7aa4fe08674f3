"""Command-line flags generated from settings records (`jfmaps.records`): one flag per
field, named by the field's flat name (``k_final`` -> ``--k-final``), with its type,
choices and help from the record, defaulting to "not given" so that the record's own
default applies; host-only."""

from __future__ import annotations

import argparse
import dataclasses
import functools
from typing import Any, Literal, get_args, get_type_hints

# a record class's resolved annotations, once per class (resolved per flag, they took
# 0.12 of the parser's 0.19 s under cProfile)
_type_hints = functools.cache(get_type_hints)


def flag_kwargs(cls: type, f: dataclasses.Field) -> dict[str, Any]:
    """argparse keywords of one record field: the type from its annotation, its help and
    default from the record."""
    hint = _type_hints(cls)[f.name]
    default: Any = f.default
    help_text = f.metadata["help"]
    if f.metadata["flat"] == "candidates":
        return {"metavar": "W_COMM:W_ORIENT,...", "help": help_text}
    if getattr(hint, "__origin__", None) is tuple:  # names, comma-separated (the command parses them)
        return {"metavar": "A,B,...", "help": f"{help_text} (default {','.join(default) or 'none'})"}
    if getattr(hint, "__origin__", None) is Literal:
        return {"choices": get_args(hint), "help": f"{help_text} (default {default})"}
    args = set(get_args(hint)) or {hint}
    if bool in args:
        if type(None) in args:  # bool | None
            return {
                "type": {"auto": None, "on": True, "off": False}.__getitem__,
                "metavar": "{auto,on,off}",
                "help": f"{help_text}: auto, on or off (default auto)",
            }
        return {"action": argparse.BooleanOptionalAction, "help": f"{help_text} (default {default})"}
    scalar = int if int in args else float
    shown = "auto" if default is None else default
    return {"type": scalar, "help": f"{help_text} (default {shown})"}


def add_record_flags(group, cls: type, skip: tuple[str, ...] = ()) -> None:
    """One flag per field of record class ``cls`` (fields with a flat name, less ``skip``)."""
    for f in dataclasses.fields(cls):
        name = f.metadata.get("flat")
        if name and name not in skip:
            group.add_argument("--" + name.replace("_", "-"), dest=name, default=None, **flag_kwargs(cls, f))


def given_flags(args: argparse.Namespace, cls: type) -> dict[str, Any]:
    """The flags of record class ``cls`` given on the command line, by flat name."""
    names = [f.metadata["flat"] for f in dataclasses.fields(cls) if "flat" in f.metadata]
    return {n: getattr(args, n) for n in names if getattr(args, n, None) is not None}


def record_from_args(args: argparse.Namespace, cls: type) -> Any:
    """The record of class ``cls`` with the flags given on the command line (a field's
    ``parse`` reads its text) and its defaults for the others."""
    parsers = {f.metadata["flat"]: f.metadata["parse"] for f in dataclasses.fields(cls) if "parse" in f.metadata}
    given = given_flags(args, cls)
    for name, parse in parsers.items():
        if isinstance(given.get(name), str):
            given[name] = parse(given[name])
    return cls().replace(**given)
