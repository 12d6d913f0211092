"""notebooks/identification.ipynb runs top to bottom (small SIZE; EMPS part skipped without ../shared)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from .conftest import JAX_CACHE

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

NB = Path(__file__).resolve().parents[1] / "notebooks" / "identification.ipynb"


def test_notebook_runs(tmp_path, monkeypatch):
    # the kernel shares the test session's compile cache (the identification tests' programs)
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(JAX_CACHE))
    monkeypatch.setenv("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "2")
    nb = nbformat.read(NB, as_version=4)
    size = os.environ.get("ATID_NOTEBOOK_SIZE", "0.5")
    nb.cells[1].source = f"SIZE = {size}\nRUN_EMPS = {os.environ.get('ATID_NOTEBOOK_EMPS', 'True')}"
    client = nbclient.NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(NB.parent)}}
    )
    client.execute()
    out = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    assert "validation NRMSE" in out
