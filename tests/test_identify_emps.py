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


# --- the benchmark's own protocol (atid_jax.identify.emps_protocol) ---------------------------
#
# Bounds measured with `python benchmarks/emps_protocol.py` (docs/identification.md §5, "On the
# benchmark's own protocol"). Published IDIM-LS parameters simulated here: closed loop, position
# RMSE 1.50 / 2.28 um and force 4.27 / 5.08 % (fit / held-out); open loop 5.15 / 8.30 mm. The
# same model with the mass doubled: closed loop 33.6 / 36.2 um and 91 / 92 %, open loop 23 mm.

_CL_POSITION_BOUND_M = 3e-6  # mass x 1.1 already exceeds it (3.4 / 4.4 um)
_CL_FORCE_BOUND = {"fit": 0.055, "held_out": 0.060}  # below the published 5.848 / 8.94 %
_OL_POSITION_BOUND_M = {"fit": 6.5e-3, "held_out": 10e-3}  # viscous x 1.1 exceeds it (12 mm)
# the effects `identify` adds on EMPS, in its order (docs §5); refitted here one by one exactly
# as the loop does, instead of running the whole candidate search (minutes)
_FINAL_SEQUENCE = ("motor_lag", "asymmetric_friction", "stribeck_friction")


def test_emps_protocol_simulation_is_exact_on_a_linear_drive():
    """No data needed: M v' = F_d - F_v v with a held force, against the closed forms."""
    import math

    import numpy as np

    from atid_jax.identify import emps_protocol as ep

    m_kg, fv, f, gtau, dt = 95.0, 200.0, 20.0, 35.0, 1e-3
    big_t = m_kg / fv
    t = np.arange(2000) * dt
    q = f / fv * (t - big_t * (1 - np.exp(-t / big_t)))  # from rest under a constant force
    v19 = f / fv * (1 - math.exp(-t[19] / big_t))
    loop = ep.Loop(q, q, np.full_like(q, f / gtau), np.zeros_like(q), dt, 160.18, 243.45, gtau)
    model = ep.DriveModel(m_kg, 0.0, fv, 0.0, 1e-3)
    q_s, _ = ep.simulate_position(model, loop, False, initial=(q[19], v19))
    assert np.max(np.abs(q_s - q)) < 1e-12  # measured 1.1e-14 m
    # a force step f at t = 0.5 s through a first-order lag tau lags the position by
    # f / fv [(T^2 (1 - e^(-s/T)) - tau^2 (1 - e^(-s/tau))) / (T - tau) - T (1 - e^(-s/T))], s = t - 0.5
    step = loop._replace(vir_V=np.where(t >= 0.5, 2 * f / gtau, f / gtau))
    tau = 0.010
    ends = []
    for lag in (0.5 * dt, tau + 0.5 * dt):  # identified lags: the hold's dt / 2 is taken off
        m_lag = ep.DriveModel(m_kg, 0.0, fv, 0.0, 1e-3, lag_time_s=lag)
        ends.append(ep.simulate_position(m_lag, step, False, initial=(q[19], v19))[0][-1])
    s = t[-1] - 0.5
    want = f / fv * (
        (big_t**2 * (1 - math.exp(-s / big_t)) - tau**2 * (1 - math.exp(-s / tau))) / (big_t - tau)
        - big_t * (1 - math.exp(-s / big_t))
    )
    assert ends[0] - ends[1] == pytest.approx(want, rel=1e-6)
    # closed loop: the command is eq. 6 on the simulated position (no saturation reached)
    cl = loop._replace(qg_m=q + 1e-5)
    q_c, nu_c = ep.simulate_position(model, cl, True, initial=(q[19], v19))
    assert np.max(np.abs(nu_c[25:] - ep.controller_output_V(cl, q_c)[25:])) < 1e-9


@pytest.fixture(scope="module")
def emps_loops():
    _need(EMPS)
    from atid_jax.identify import emps_protocol as ep

    ds = load_dataset(EMPS)
    return ds, ep.loops_of_dataset(ds)


def _protocol_violations(model, loops) -> list[str]:
    from atid_jax.identify import emps_protocol as ep

    bad = []
    for role, loop in loops.items():
        cl = ep.simulation_errors(model, loop, True)
        ol = ep.simulation_errors(model, loop, False)
        if not cl["position_rmse_m"] < _CL_POSITION_BOUND_M:
            bad.append(f"{role} closed-loop position RMSE {cl['position_rmse_m']:.3g} m")
        if not cl["force_rel"] < _CL_FORCE_BOUND[role]:
            bad.append(f"{role} closed-loop force {cl['force_rel']:.4f}")
        if not ol["position_rmse_m"] < _OL_POSITION_BOUND_M[role]:
            bad.append(f"{role} open-loop position RMSE {ol['position_rmse_m']:.3g} m")
    return bad


def test_emps_protocol_published_model_reproduces_measured_position(emps_loops):
    import dataclasses

    from atid_jax.identify import emps_protocol as ep

    _, loops = emps_loops
    model = ep.model_from_parameters(PUBLISHED, ep.default_width_m_s(loops["fit"]))
    assert _protocol_violations(model, loops) == []
    # the bounds reject a wrong model: every one of them fails with the mass doubled
    doubled = dataclasses.replace(model, mass_kg=2 * model.mass_kg)
    assert len(_protocol_violations(doubled, loops)) == 6
    # ... and the open-loop bound a 10 % viscous error
    viscous = dataclasses.replace(model, viscous_friction_Ns_m=1.1 * model.viscous_friction_Ns_m)
    assert any("open-loop" in v for v in _protocol_violations(viscous, loops))


def _declared_and_final(ds):
    from types import SimpleNamespace

    from atid_jax.identify.loop import _score, _starts

    pb = prepare(ds, Settings())
    r, on = _fit_with(pb, (), pb.theta_start, None, None)
    stage = declared = _score(pb, r.theta, on, "declared", (), r.rss)
    for name in _FINAL_SEQUENCE:
        r, on = _fit_with(pb, stage.effects, stage.theta, name, _starts(pb, name, stage))
        effects = (*stage.effects, name)
        stage = _score(pb, r.theta, on, f"+{name}", effects, r.rss)
    return SimpleNamespace(problem=pb, stages=[declared, stage], declared=declared, final=stage)


def test_emps_protocol_errors_declared_and_final(emps_loops):
    from atid_jax.identify import emps_protocol as ep

    ds, _ = emps_loops
    errs = ep.protocol_errors(_declared_and_final(ds))
    assert errs["final_effects"] == list(_FINAL_SEQUENCE)
    m = errs["models"]
    for label in ("declared", "final", "published"):
        for role in ("fit", "held_out"):
            e = m[label][role]
            assert e["closed_loop"]["finite"] and e["open_loop"]["finite"]
            assert {"position_rmse_m", "position_rel", "force_rel"} <= set(e["closed_loop"])
            assert all(0 < e["inverse"][k] < 1 for k in ("force_rel_raw", "force_rel_in_band"))
    d, f = m["declared"], m["final"]
    # closed loop (PDF §3.5): the final model's simulated force is better on both records, and
    # better than the published reference model's figures (5.848 / 8.94 %)
    for role in ("fit", "held_out"):
        assert f[role]["closed_loop"]["force_rel"] < d[role]["closed_loop"]["force_rel"]
        assert f[role]["closed_loop"]["position_rmse_m"] < _CL_POSITION_BOUND_M
    assert f["held_out"]["closed_loop"]["force_rel"] < errs["published"]["closed_loop_force_held_out_pct"] / 100
    # the 3.11 % of the asymmetric IDIM-LS model (PDF §4.2) is a fit-record figure. Like for like
    # (fit record, in band) the final model is below it (measured 2.15 %); on the held-out record it
    # is NOT below it: measured 4.06 % in band (inverse) and 3.42 % simulated in closed loop. Both
    # are below the published held-out figures (IDIM-LS cross-test 5.98 %, closed loop 8.94 %).
    pub = errs["published"]
    assert f["fit"]["inverse"]["force_rel_in_band"] < pub["idim_asym_force_fit_pct"] / 100
    assert f["fit"]["closed_loop"]["force_rel"] < pub["idim_asym_force_fit_pct"] / 100
    assert 0.038 < f["held_out"]["inverse"]["force_rel_in_band"] < 0.044
    assert 0.032 < f["held_out"]["closed_loop"]["force_rel"] < 0.037
    assert f["held_out"]["inverse"]["force_rel_in_band"] < pub["idim_force_held_out_pct"] / 100
    assert f["held_out"]["inverse"]["force_rel_in_band"] < d["held_out"]["inverse"]["force_rel_in_band"]
    # open loop (nonlinear_benchmarks): the final model drifts MORE on the held-out record
    # (measured 10.1 mm against 8.2 mm declared; 3.1 against 5.2 mm on the fit record)
    assert 7.2e-3 < d["held_out"]["open_loop"]["position_rmse_m"] < 9.2e-3
    assert 9.0e-3 < f["held_out"]["open_loop"]["position_rmse_m"] < 11.5e-3
    assert f["fit"]["open_loop"]["position_rmse_m"] < d["fit"]["open_loop"]["position_rmse_m"]
    assert "EMPS protocol" in ep.summary_line(errs)
