"""Shared fixtures. ATID_TEST_SCALE (default 1) scales the size of Monte-Carlo tests."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

import atid_jax  # noqa: F401  (enables float64)
from atid_jax.config import load_config

REPO = Path(__file__).resolve().parents[1]
SHARED = (REPO / ".." / "shared").resolve()
SCALE = float(os.environ.get("ATID_TEST_SCALE", "1"))


def scaled(n: float, minimum: float = 1) -> float:
    """n times ATID_TEST_SCALE, at least `minimum`."""
    return max(minimum, n * SCALE)


@pytest.fixture(scope="session")
def paper():
    return load_config(REPO / "configs" / "paper.toml")


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    if not SHARED.is_dir():
        pytest.skip("../shared is absent (a user's checkout has none)")
    return SHARED


def pytest_configure(config):
    # Share compiled XLA programs between test processes (xdist workers) and runs.
    import jax

    cache = REPO / ".pytest_cache" / "jax"
    jax.config.update("jax_compilation_cache_dir", str(cache))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.0)
