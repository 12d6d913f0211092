"""The README's Python example runs as written (the quickstart commands are run by CI itself)."""

from __future__ import annotations

import re

import numpy as np

from .conftest import REPO


def test_readme_python_block_runs(capsys):
    text = (REPO / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 1, "expected one ```python block in README.md"
    exec(compile(blocks[0], "README.md", "exec"), {"__name__": "readme"})
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 3
    rms = float(lines[0])
    ratios = [float(x) for x in lines[1].strip("[]").split(",")]
    grad = float(lines[2])
    assert 0.3 < rms < 1.5  # m/s², class B at 72 km/h
    assert ratios[0] < ratios[1] < ratios[2]  # more static friction, more body acceleration
    assert np.isfinite(grad) and abs(grad) < 1e3  # a sane gradient, not a stability blow-up
