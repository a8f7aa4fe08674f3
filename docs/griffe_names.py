"""A Griffe extension for the API reference: one docstring entry per name, and record
fields shown with their default values.

jfmaps' Google-style docstrings name related arguments together, ``basis1, basis2: the
bases.`` Griffe reads one name per entry, so it would warn that the parameter
``basis1, basis2`` is not in the signature and render one row for both. Before the
docstrings are parsed, this extension repeats such an entry once per name in the
``Args``, ``Attributes`` (and the other parameter-like) sections, so that each name gets its
own row, its type from the signature, and the check for documented names that do not exist
still applies to each of them. The docstrings themselves are left as they are.

The settings records declare each field as ``setting(default, flat_name, help)``
(`jfmaps.records.setting`); in a record's signature and attributes this extension shows the
default alone, the flat name and help being the CLI's (see the CLI reference).
"""

from __future__ import annotations

import re
from typing import Any

import griffe

SECTIONS = re.compile(
    r"^(\s*)(Args|Arguments|Params|Parameters|Attributes|Other Parameters|Keyword Args|Keyword Arguments):\s*$"
)
ENTRY = re.compile(r"^(\s+)(\**\w+(?:\s*,\s*\**\w+)+)(\s*\([^)]*\))?(:\s.*|:)$")


def split_entries(text: str) -> str:
    """The docstring with each ``a, b: description`` entry of a parameter-like section
    repeated once per name (continuation lines included)."""
    lines = text.split("\n")
    out: list[str] = []
    i = 0
    section_indent: int | None = None
    while i < len(lines):
        line = lines[i]
        indent = len(line) - len(line.lstrip())
        header = SECTIONS.match(line)
        if header:
            section_indent = len(header.group(1))
            out.append(line)
            i += 1
            continue
        if section_indent is not None and line.strip() and indent <= section_indent:
            section_indent = None  # the section ended
        entry = ENTRY.match(line) if section_indent is not None else None
        if entry is None:
            out.append(line)
            i += 1
            continue
        pad, names, kind, rest = entry.group(1), entry.group(2), entry.group(3) or "", entry.group(4)
        block_end = i + 1  # the entry's continuation lines: indented deeper than the entry
        while block_end < len(lines) and (
            not lines[block_end].strip() or len(lines[block_end]) - len(lines[block_end].lstrip()) > len(pad)
        ):
            block_end += 1
        while block_end > i + 1 and not lines[block_end - 1].strip():
            block_end -= 1  # trailing blank lines stay outside the entry
        for name in (n.strip() for n in names.split(",")):
            out.append(f"{pad}{name}{kind}{rest}")
            out.extend(lines[i + 1 : block_end])
        i = block_end
    return "\n".join(out)


def setting_default(value: Any) -> Any:
    """The default of a ``setting(default, ...)`` expression; any other value as it is."""
    if isinstance(value, griffe.ExprCall) and value.function.canonical_path == "jfmaps.records.setting":
        first = value.arguments[0] if value.arguments else None
        if first is not None and not isinstance(first, griffe.ExprKeyword):
            return first
    return value


class SplitNames(griffe.Extension):
    """Repeat every multi-name docstring entry once per name, and show record fields'
    defaults (see the module docstring)."""

    def on_object(self, *, obj: griffe.Object, **kwargs: Any) -> None:
        if obj.docstring is not None and "," in obj.docstring.value:
            obj.docstring.value = split_entries(obj.docstring.value)
        if isinstance(obj, griffe.Attribute):
            obj.value = setting_default(obj.value)
        elif isinstance(obj, griffe.Class) and "__init__" in obj.members:
            init = obj.members["__init__"]
            if isinstance(init, griffe.Function):
                for param in init.parameters:
                    param.default = setting_default(param.default)
