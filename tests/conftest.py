"""Shared fixtures and the test session's JAX compile cache."""

from __future__ import annotations

from pathlib import Path

import pytest

import atid_jax  # noqa: F401  (enables float64)
from atid_jax.config import load_config

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def paper():
    return load_config(REPO / "configs" / "paper.toml")


def pytest_configure(config):
    # Share compiled XLA programs between test processes (xdist workers) and runs.
    import jax

    cache = REPO / ".pytest_cache" / "jax"
    jax.config.update("jax_compilation_cache_dir", str(cache))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.0)
