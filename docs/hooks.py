"""MkDocs hooks of the jfmaps documentation (``docs/mkdocs.yml``).

The pages hold placeholders that are filled at build time, so that the site follows the
files it documents instead of copying them:

- ``<!-- setup-commands -->``: the set-up command lines of README.md (the lines that start
  with ``python3 -m venv .venv``), as one shell block;
- ``<!-- cli-reference -->``: every subcommand of ``jfmaps`` with its usage line and a table
  of its arguments per group, read from the parser itself
  (``jfmaps.cli.main.build_parser``), and the complete ``--help`` text;
- ``<!-- include PATH -->``: a repository file (PATH relative to the repository root),
  whole; ``<!-- include PATH section="words" level=N title="Text" -->``: one section of
  it, the one heading whose text contains "words" (ignoring case) and what follows up to
  the next heading of the same or a higher level, re-levelled so that the section heading
  has level N and optionally retitled. (Key words rather than whole headings, so that a
  page keeps its section when the file's headings are reworded; none or several matches
  stop the build.) Links of the included text that point outside the site are reduced
  to their text; images under ``bench/figures`` are published with the site.

It also publishes the repository's pictures that pages use (``docs/demo_match.png``, which
README.md links at that path, and ``bench/figures/*.png``), and it checks that every name of
``jfmaps.__all__`` has its entry in the Python API pages: a missing one is a warning, so
``mkdocs build --strict`` fails on it.
"""

from __future__ import annotations

import argparse
import ast
import logging
import os
import re
import shlex
from pathlib import Path

from mkdocs.exceptions import PluginError
from mkdocs.structure.files import File, Files

log = logging.getLogger("mkdocs.hooks.jfmaps")

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
HELP_COLUMNS = 80  # the width of the rendered --help texts
# repository files published with the site: (source, its path in the site)
PUBLISHED = [(DOCS / "demo_match.png", "demo_match.png")] + [
    (png, f"figures/{png.name}") for png in sorted((ROOT / "bench" / "figures").glob("*.png"))
]
FIGURE_DIRS = {"bench/figures": "figures"}  # folders of included files' images -> site folder

PLACEHOLDER = re.compile(r"<!--\s*(setup-commands|cli-reference|include\s+[^>]*?)\s*-->")
FENCE = re.compile(r"^\s*(```|~~~)")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")
LINK = re.compile(r"(!?)\[([^\]]*)\]\(([^)\s]+)\)")
API_ENTRY = re.compile(r"^:::\s+([\w.]+)", re.MULTILINE)

_documented: set[str] = set()


# --- published files -----------------------------------------------------------------------


def on_files(files: Files, config) -> Files:
    for source, dest in PUBLISHED:
        if files.get_file_from_path(dest) is None:
            files.append(File.generated(config, dest, abs_src_path=str(source)))
    return files


def on_serve(server, config, builder):
    """``mkdocs serve``: rebuild when a file that the pages include or document changes."""
    for path in (ROOT / "README.md", ROOT / "bench" / "RESULTS.md", ROOT / "jfmaps"):
        server.watch(str(path))
    return server


# --- placeholders ----------------------------------------------------------------------------


def on_page_markdown(markdown: str, page, config, files) -> str:
    if page.file.src_uri.startswith("api/"):
        _documented.update(API_ENTRY.findall(markdown))

    def fill(match: re.Match) -> str:
        directive = match.group(1)
        if directive == "setup-commands":
            return setup_commands()
        if directive == "cli-reference":
            return cli_reference()
        return include(directive, page.file.src_uri)

    return PLACEHOLDER.sub(fill, markdown)


def setup_commands() -> str:
    lines = [line for line in _read("README.md").splitlines() if line.startswith("python3 -m venv .venv")]
    if not lines:
        raise PluginError("README.md has no set-up command line (a line starting 'python3 -m venv .venv')")
    return "```sh\n" + "\n".join(lines) + "\n```"


def _read(rel: str) -> str:
    path = ROOT / rel
    if not path.is_file():
        raise PluginError(f"include: no file {rel} in the repository")
    return path.read_text(encoding="utf-8")


def include(directive: str, page_uri: str) -> str:
    words = shlex.split(directive)
    rel, options = words[1], dict(w.split("=", 1) for w in words[2:])
    unknown = set(options) - {"section", "level", "title"}
    if unknown:
        raise PluginError(f"include {rel}: unknown options {sorted(unknown)} on page {page_uri}")
    text = _read(rel)
    if "section" in options:
        text = section(text, options["section"], int(options.get("level", 2)), options.get("title"), rel)
    return relink(text, Path(rel).parent.as_posix(), page_uri)


def _lines_outside_fences(lines: list[str]):
    """(index, line, inside a fenced code block) for each line."""
    fenced = False
    for i, line in enumerate(lines):
        if FENCE.match(line):
            fenced = not fenced
            yield i, line, True
        else:
            yield i, line, fenced


def section(text: str, heading: str, level: int, title: str | None, rel: str) -> str:
    lines = text.splitlines()
    headings = [(i, HEADING.match(line)) for i, line, fenced in _lines_outside_fences(lines) if not fenced]
    headings = [(i, len(m.group(1)), m.group(2)) for i, m in headings if m]
    found = [h for h in headings if heading.lower() in h[2].lower()]
    if len(found) != 1:
        names = "".join(f"; {h[2]}" for h in found)
        raise PluginError(f"include {rel}: {len(found)} headings contain {heading!r} (need exactly one){names}")
    start, own, _ = found[0]
    end = next((i for i, lv, _ in headings if i > start and lv <= own), len(lines))
    body = lines[start:end]
    shift = level - own
    out = []
    for j, line, fenced in _lines_outside_fences(body):
        m = None if fenced else HEADING.match(line)
        if m:
            text_ = title if (j == 0 and title) else m.group(2)
            line = "#" * min(6, max(1, len(m.group(1)) + shift)) + " " + text_
        out.append(line)
    return "\n".join(out).rstrip() + "\n"


def relink(text: str, base: str, page_uri: str) -> str:
    """Links of a file included from folder ``base``: images of a published folder point to
    the site's copy, web links stay, any other link (a repository file) becomes its text."""
    depth = page_uri.count("/")

    def fix(m: re.Match) -> str:
        bang, label, target = m.groups()
        if re.match(r"^[a-z]+:", target) or target.startswith("#"):
            return m.group(0)
        resolved = os.path.normpath(os.path.join(base, target)).replace(os.sep, "/")
        for folder, site in FIGURE_DIRS.items():
            if resolved.startswith(folder + "/"):
                return f"{bang}[{label}]({'../' * depth}{site}{resolved[len(folder) :]})"
        return label if not bang else f"*{label}*"

    return LINK.sub(fix, text)


# --- the CLI reference -----------------------------------------------------------------------


def _table_cell(text: str) -> str:
    text = " ".join(text.split()).replace("|", "\\|")
    return re.sub(r"<(?=[A-Za-z/!])", "&lt;", text)


def _actions_table(parser: argparse.ArgumentParser, actions) -> list[str]:
    formatter = parser._get_formatter()
    rows = ["| argument | description |", "|---|---|"]
    for action in actions:
        if action.help == argparse.SUPPRESS:
            continue
        invocation = formatter._format_action_invocation(action)
        help_text = formatter._expand_help(action) if action.help else ""
        rows.append(f"| `{_table_cell(invocation)}` | {_table_cell(help_text)} |")
    return rows if len(rows) > 2 else []


def _command_parsers(parser: argparse.ArgumentParser):
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {a.dest: a.help for a in sub._choices_actions}
    return [(name, p, helps.get(name, "")) for name, p in sub.choices.items()]


def cli_reference() -> str:
    previous = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(HELP_COLUMNS)  # argparse's width, for reproducible help texts
    try:
        from jfmaps.cli.main import build_parser

        parser = build_parser()
        commands = _command_parsers(parser)
        out = ["| command | what it does |", "|---|---|"]
        out += [f"| [`jfmaps {name}`](#jfmaps-{name}) | {_table_cell(text)} |" for name, _, text in commands]
        out += ["", '??? note "`jfmaps --help`"', "", "    ```text"]
        out += ["    " + line if line else "" for line in parser.format_help().rstrip().splitlines()]
        out += ["    ```", ""]
        for name, sub, text in commands:
            out += [f"## `jfmaps {name}` {{#jfmaps-{name}}}", "", text[:1].upper() + text[1:] + ".", ""]
            out += ["```text", sub.format_usage().strip(), "```", ""]
            for group in sub._action_groups:
                rows = _actions_table(sub, group._group_actions)
                if rows:
                    title = {"options": "Options", "positional arguments": "Positional arguments"}.get(
                        group.title or "", f"Options: {group.title}"
                    )
                    out += [f"**{title}**", ""] + rows + [""]
            out += [f'??? note "`jfmaps {name} --help`"', "", "    ```text"]
            out += ["    " + line if line else "" for line in sub.format_help().rstrip().splitlines()]
            out += ["    ```", ""]
        return "\n".join(out)
    finally:
        if previous is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = previous


# --- the API reference covers the public API -------------------------------------------------


def public_names() -> list[str]:
    tree = ast.parse(_read("jfmaps/__init__.py"))
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "__all__" for t in node.targets):
            return [n for n in ast.literal_eval(node.value) if not n.startswith("__")]
    raise PluginError("jfmaps/__init__.py has no __all__")


def on_env(env, config, files):
    # (every page's markdown has been read by now; the API pages are rendered after this)
    missing = [name for name in public_names() if f"jfmaps.{name}" not in _documented]
    if missing:
        log.warning("the API pages (docs/pages/api/) have no '::: jfmaps.NAME' entry for: %s", ", ".join(missing))
    _documented.clear()
    return env
