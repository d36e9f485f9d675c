"""The README's code sample "Using the systems in your own diagram" runs.

The sample is the fenced ``python`` block right after the marker comment
``<!-- readme-sample: compose -->`` in README.md; it is run in a fresh
interpreter (this venv's) in a temporary folder, and must exit cleanly and
print what it measured.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
MARKER = "<!-- readme-sample: compose -->"
SAMPLE_TIMEOUT = 300  # [s]; the sample simulates 0.2 s

_FENCED_PYTHON = re.compile(r"\s*```python[^\n]*\n(.*?)^```[ \t]*$", re.S | re.M)


def extract_sample(text: str, marker: str = MARKER) -> str:
    """The fenced python block that directly follows ``marker`` in ``text``."""
    start = text.find(marker)
    if start < 0:
        raise ValueError(f"no {marker!r} in the text")
    if text.find(marker, start + len(marker)) >= 0:
        raise ValueError(f"{marker!r} occurs more than once")
    block = _FENCED_PYTHON.match(text, start + len(marker))
    if block is None:
        raise ValueError(f"no ```python block right after {marker!r}")
    return block.group(1)


def test_extract_sample():
    text = f"intro\n{MARKER}\n```python\nprint(1)\n\nprint(2)\n```\nafter\n"
    assert extract_sample(text) == "print(1)\n\nprint(2)\n"
    with pytest.raises(ValueError, match="no"):
        extract_sample("```python\nprint(1)\n```\n")
    with pytest.raises(ValueError, match="right after"):
        extract_sample(f"{MARKER}\ntext\n```python\nprint(1)\n```\n")


def test_readme_compose_sample_runs(tmp_path: Path):
    sample = extract_sample(README.read_text(encoding="utf-8"))
    script = tmp_path / "readme_sample.py"
    script.write_text(sample, encoding="utf-8")
    result = subprocess.run(
        [sys.executable, str(script)],
        cwd=tmp_path,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=SAMPLE_TIMEOUT,
    )
    assert result.returncode == 0, (
        f"the README sample failed (exit code {result.returncode}):\n"
        f"{result.stderr[-3000:]}"
    )
    assert result.stdout.strip(), "the README sample printed nothing"
