"""The README's worked Python example runs as written."""

from __future__ import annotations

import re

import pytest

from _shared import REPO_ROOT


def _worked_example() -> str:
    text = (REPO_ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    examples = [b for b in blocks if "worked example" in text[: text.index(b)].rsplit("```", 1)[0][-300:]]
    assert examples, "README.md has no worked Python example"
    return examples[0]


@pytest.mark.slow
def test_the_readme_python_example_runs(tmp_path, monkeypatch, capsys):
    pytest.importorskip("embreex", reason="the example simulates a drive: needs the 'sim' extra")
    monkeypatch.chdir(tmp_path)
    exec(compile(_worked_example(), "README.md", "exec"), {"__name__": "readme"})
    out = capsys.readouterr().out
    assert re.search(r"\d+\.\d\d km/h, \d+\.\d\d deg/s RMS", out), out
    assert "last estimate:" in out
    assert (tmp_path / "report_tiny" / "metrics.json").is_file()
