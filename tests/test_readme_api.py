"""The README's Python API example runs as written."""

from __future__ import annotations

import re

import numpy as np

from tests.conftest import ROOT


def test_readme_python_example_runs(monkeypatch):
    text = (ROOT / "README.md").read_text()
    code = re.search(r"## Python API\n\n```python\n(.*?)```", text, re.S).group(1)
    monkeypatch.chdir(ROOT)
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)
    assert scope["result"].ok
    assert np.all(np.isfinite(scope["q"]))
    assert len(scope["log"].t) > 0
