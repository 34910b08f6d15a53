"""The README's notebook example and the commands it names stay true."""

from __future__ import annotations

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_notebook_example_runs():
    blocks = python_blocks()
    assert blocks, "README has a python example"
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)  # noqa: S102
    assert namespace["td"].shape[0] == 64
    assert len(namespace["per_episode"]) == 64
    assert namespace["v"].shape == (2, 500)


def test_install_and_test_commands_are_the_ci_ones():
    text = README.read_text()
    ci = (README.parent / ".ci" / "run").read_text()
    install = re.search(r"^pip install .*?(?= &&)", text, flags=re.M).group(0)
    assert install in ci
    assert "python -m pytest" in text and "python -m pytest" in ci
