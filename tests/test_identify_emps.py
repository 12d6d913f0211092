"""The EMPS benchmark (real data, ../shared/data/real/EMPS): published IDIM-LS parameters.

Skipped cleanly when ../shared is absent.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from atid_jax.identify import Settings, identify, load_dataset
from atid_jax.identify.emps import PUBLISHED
from atid_jax.identify.loop import _fit_with, parameters_of, prepare

_CANDIDATES = [Path(__file__).resolve().parents[2] / "shared", Path("../shared")]
SHARED = next((p for p in _CANDIDATES if p.is_dir()), None)
EMPS = SHARED / "data" / "real" / "EMPS" if SHARED else None
BRFD = SHARED / "data" / "real" / "friction_damper_backlash_BRFD" if SHARED else None

pytestmark = pytest.mark.data


def _need(path):
    if path is None or not path.is_dir():
        pytest.skip("../shared/data/real not available")


def test_emps_declared_parameters_match_published():
    _need(EMPS)
    pb = prepare(load_dataset(EMPS), Settings())
    r, _ = _fit_with(pb, (), pb.theta_start, None, None)
    got = dict(zip(pb.layout.names, r.theta, strict=True))
    for name, ref in PUBLISHED.items():
        assert got[name] == pytest.approx(ref, rel=0.05), name


@pytest.mark.slow
def test_emps_loop_traces_residual():
    _need(EMPS)
    res = identify(load_dataset(EMPS), Settings())
    names = [a["name"] for a in res.added]
    assert "asymmetric_friction" in names  # the authors' documented missing effect
    assert res.final.nrmse_val < res.declared.nrmse_val
    p = parameters_of(res.problem, res.declared)
    for name, ref in PUBLISHED.items():
        assert p[name] == pytest.approx(ref, rel=0.05), name


def test_brfd_loads():
    _need(BRFD)
    ds = load_dataset(BRFD)
    assert ds.actuator == "drive" and {r.role for r in ds.records} == {"fit", "validate"}
