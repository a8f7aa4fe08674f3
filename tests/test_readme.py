"""The README's Python example runs as written."""

import re
from pathlib import Path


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
