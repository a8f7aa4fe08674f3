"""The README's Python example runs as written."""

import re
from pathlib import Path

import pytest


@pytest.mark.slow
def test_readme_python_example(tmp_path, monkeypatch):
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks
    monkeypatch.chdir(tmp_path)
    for block in blocks:
        exec(compile(block, "README.md", "exec"), {"__name__": "__main__"})


def test_readme_setup_commands_match_ci():
    root = Path(__file__).resolve().parents[1]
    lines = [ln for ln in (root / "README.md").read_text().splitlines() if ln.startswith("python3 -m venv")]
    assert len(lines) == 2 and "jfmaps demo" in lines[0] and "pytest" in lines[1]
    assert "README.md" in (root / ".ci" / "run").read_text()


def test_readme_layout_matches_the_tree():
    """Every module of the package is named in the README's layout table, in its folder's
    row, and every folder row names a folder that exists."""
    root = Path(__file__).resolve().parents[1]
    text = (root / "README.md").read_text()
    table = text[text.index("## Layout") :].split("\n## ")[0]
    rows = {}
    for line in table.splitlines():
        m = re.match(r"\| `jfmaps/(\w+)/` \| (.*?) \|", line)
        if m:
            rows[m.group(1)] = m.group(2)
    assert rows
    for folder in rows:
        assert (root / "jfmaps" / folder / "__init__.py").exists(), folder
    for path in (root / "jfmaps").glob("*/*.py"):
        if path.stem.startswith("__"):
            continue
        assert path.parent.name in rows, f"{path.parent.name}/ has no row in the README's layout table"
        assert f"`{path.stem}`" in rows[path.parent.name], f"{path.parent.name}/{path.name} is not in its row"
    for path in (root / "jfmaps").glob("*.py"):
        if path.stem != "__init__":
            assert f"`jfmaps/{path.name}`" in table, f"jfmaps/{path.name} is not in the layout table"


def test_readme_commands_parse():
    """Every ``jfmaps`` command line of the README and of the documentation's pages parses:
    its flags exist (a renamed flag fails here)."""
    import shlex

    from jfmaps.cli import build_parser

    root = Path(__file__).resolve().parents[1]
    pages = [root / "README.md", *sorted((root / "docs").rglob("*.md"))]
    text = "\n".join(p.read_text() for p in pages)
    blocks = re.findall(r"```(?:sh|bash)\n(.*?)```", text, flags=re.S)
    lines = [ln for b in blocks for ln in b.splitlines() if ln.startswith("jfmaps ") or ln.startswith("srun jfmaps ")]
    assert len(lines) >= 5
    parser = build_parser()
    for line in lines:
        words = shlex.split(line, comments=True)
        words = words[words.index("jfmaps") + 1 :]
        if ">" in words:
            words = words[: words.index(">")]
        if "&" in words:
            words = words[: words.index("&")]
        parser.parse_args(words)  # exits (SystemExit) on an unknown flag or a bad choice
