"""The study notebooks run top to bottom at their small size (ATID_NOTEBOOK_SCALE=small).

The full size is one variable at the top of each notebook (`SCALE`, read from the environment);
the test sets the small one, so every cell — every study included — is executed and cannot rot.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from .conftest import JAX_CACHE

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

REPO = Path(__file__).resolve().parents[1]
NOTEBOOKS = ("sensitivity.ipynb", "characteristics.ipynb")


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_runs_at_small_size(name, monkeypatch):
    path = REPO / "notebooks" / name
    if not path.exists():
        pytest.fail(f"notebooks/{name} is missing")
    nb = nbformat.read(path, as_version=4)
    monkeypatch.setenv("ATID_NOTEBOOK_SCALE", "small")
    monkeypatch.setenv("TQDM_DISABLE", "1")
    # the kernel shares the test session's compile cache: a program another test process (or an
    # earlier run) compiled is loaded, not compiled again (the small size is tests/test_studies.py's,
    # 2 seeds x 3 s with tsit5)
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(JAX_CACHE))
    monkeypatch.setenv("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "2")
    client = nbclient.NotebookClient(
        nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}},
    )
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors
    # the scale cell really chose the small size
    texts = "".join(
        o.get("text", "") + str(o.get("data", {}).get("text/plain", ""))
        for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
    )
    assert "'seeds': 2" in texts or "seeds=2" in texts or "2 seeds" in texts
    n_images = sum(
        "image/png" in o.get("data", {})
        for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
    )
    assert n_images >= 2
    assert os.environ.get("ATID_NOTEBOOK_SCALE") == "small"
