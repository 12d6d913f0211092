"""Exact non-smooth reference: event-driven switching and true stick-slip (MODEL.md §2.4).

The JAX simulator (`atid_jax.suspension`) replaces sgn, the dead-zone D and the torque clip by
smoothed versions whose widths live in the config ``[smoothing]`` section. This module solves
the *same* equations with the exact non-smooth elements, so that the error of the smoothing can
be measured (``benchmarks/smoothing_error.py``, ``docs/smoothing.md``). It is plain NumPy /
Python (scipy ``solve_ivp``), one road realisation at a time, and deliberately written
independently of `atid_jax.suspension` (the tests check the two vector fields agree).

Method
------
The vector field is piecewise smooth: inside a fixed *mode* every element is a smooth (here
affine) law. A mode assigns

* to each dead-zone ``D(u; a) = u - clip(u, -a, a)`` one branch ``-1 | 0 | +1``
  (``u + a`` | ``0`` | ``u - a``): the screw-nut contact (``u = k_s d + c_s d'``,
  ``a = k_s eps``), every planet mesh (``u = k_r e + c_r e'``, ``a = k_r g_r``), the motor
  torque clip (``u`` = commanded torque, ``a = T_lim``; branch ``+-1`` delivers ``+-T_lim``)
  and the speed derating ``max(w_r, |w|)`` of ``T_lim`` (branch 0: ``w_r``, ``+-1``: ``+-w``);
* to each Coulomb friction one of *slip* ``-1 | +1`` (the Coulomb term is ``T_c d``, fixed
  for the whole segment, so ``sgn`` never sees a zero crossing) or *stick* ``0``.

Each segment is integrated by ``solve_ivp`` (stiff: Radau by default) with terminal
``events`` for every switching surface that can end the mode, with directions chosen so that
the surface the segment starts on can not re-trigger at once. Each surface is moved by a
hysteresis ``eta`` (``HYSTERESIS = 1e-9`` times the switch's scale) to the far side of the
current mode (gap: ``|u| = a + eta``; contact: ``|u| = a - eta``; stick: ``|X| = L + eta``;
slip: ``d v = -eta``), so that a segment never starts on, or a hair beyond, its own exit
surface (a grazing contact would otherwise be missed by the sign-change detection):

=========================  ================================  =====================================
element / mode             event function (direction)         new mode
=========================  ================================  =====================================
dead-zone, gap ``0``       ``u - a`` (up), ``u + a`` (down)   ``+1`` / ``-1``
dead-zone, ``+1``          ``u - a`` (down)                   ``0``
dead-zone, ``-1``          ``u + a`` (up)                     ``0``
friction, slip ``d``       ``d * v`` (down: v reaches 0)      try stick (see below)
friction, stick ``0``      ``X - L`` (up), ``X + L`` (down)   slip ``+1`` / ``-1``
=========================  ================================  =====================================

``v`` is the sliding rate (screw: ``G y'``; planet i: ``w_rel,i``), ``X`` the friction the
element needs to stay stuck (computed from the constrained equations below) and ``L`` its
Coulomb limit. At every event the integration restarts from the located state with the new
mode; the mode is then made consistent: every stuck element whose required friction exceeds
its limit is released in the direction of that friction (``|X| > L`` -> slip ``sgn X``),
one at a time, until none is violated. When a slipping element reaches ``v = 0`` it is stuck
if ``|X| <= L`` and otherwise keeps slipping in the direction of ``X`` (a reversal). Entering
stick projects the velocity exactly onto the constraint (a round-off-sized correction).

Equations of the rotating assembly in a given mode (axial units; ``G = 2 pi / P``, carrier
``s = R G y``, planet class ``j`` of multiplicity ``n_j``, ``rho = (Z2 - Z1) / Z1``,
``w_rel,j = -(rho p_j' + s') / R``, pin torque ``T_j``, mesh force ``F_j``):

    b_1 y'' = F_d + F_drive - G T_f - R G sum_j n_j F_j + G sum_j n_j T_j
    m_pe p_j'' = F_j + rho T_j / R

* screw slipping, ``T_f = T_c d + T_v G y'``; planet j slipping, ``T_j = T_fpm d_j + T_fpv
  w_rel,j``;
* planet j stuck on its pin (``w_rel,j = 0``, the planet locked to the carrier):
  ``rho p_j'' = -R G y''``, and ``T_j`` is the constraint torque; eliminating it gives
  ``(b_1 + sum_stuck n_j m_pe (R G / rho)^2) y'' = F_d + F_drive - G T_f - R G sum_j n_j F_j
  + G sum_slip n_j T_j - (G R / rho) sum_stuck n_j F_j`` and then
  ``T_j = (R / rho)(m_pe p_j'' - F_j)``, required ``|T_j| <= T_fpm``;
* screw stuck: ``y'' = 0``, stuck planets have ``p_j'' = 0`` and ``T_j = -(R / rho) F_j``;
  the friction the screw needs is ``X = G T_f = F_d + F_drive - R G sum_j n_j F_j +
  G sum_j n_j T_j`` (the net axial force on the rotor excluding Coulomb; the viscous term
  vanishes at ``y' = 0``), required ``|X| <= G T_c``.

This is the full constrained (complementarity) formulation: the planet-pin stick is the
kinematic constraint coupling ``p_j'`` to ``s'``, with the constraint torque eliminated in closed
form (it holds whether the mesh is in its backlash or in contact). SF is the special case with no
planets and ``b_1 = b``. Planets with equal backlash follow identical trajectories (identical
equations from identical initial states), so they are integrated once as a class of
multiplicity ``n_j``; unequal ``planet_backlash_m`` gives one class per value.

Internal state (relative coordinates, so that the micrometre-sized contact deflections are
state variables with their own absolute tolerance rather than differences of centimetre-sized
ones)::

    [x_s, v_s, x_u, v_u, z, z', d, d', e_1..e_M, e_1'..e_M']
    z = x_b - x_u,  d = z - y (screw-nut deflection),  e_j = s - p_j (mesh deflection)

This is the same state as the JAX model after a fixed linear change of variables, started from
the same rest state. The road is the same `atid_jax.road.RoadSignal` (Catmull-Rom between
samples, re-implemented here in scalar Python).

The generic machinery (`HybridSystem`, `integrate_hybrid`) is also used by `CoulombOscillator`,
a 1-DOF mass with Coulomb friction that the tests check against a hand-solved answer.

Usage::

    run = simulate_exact_seed("pf", p, seed=0)           # or simulate_exact(model, p, road)
    atid_jax.metrics.per_seed_metrics(run.channels)      # same channels and save times as JAX
    run.stats                                            # segments, mode changes, cost

`make_smoothed_solver` runs the smoothed JAX model on the same roads with given widths (one
vmapped batch), for the comparison in ``benchmarks/smoothing_error.py``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy.integrate import solve_ivp

__all__ = [
    "CHANNELS",
    "RoadNP",
    "HybridSystem",
    "integrate_hybrid",
    "HybridResult",
    "Suspension",
    "ReferenceRun",
    "simulate_exact",
    "simulate_exact_seed",
    "CoulombOscillator",
    "WIDTH_FIELDS",
    "widths_of",
    "make_smoothed_solver",
    "relative_error",
]

# same channel names and order as atid_jax.suspension.Quantities
CHANNELS = (
    "body_acc_m_s2",
    "tire_load_N",
    "suspension_travel_m",
    "active_force_N",
    "actuator_speed_m_s",
    "actuator_power_W",
    "motor_torque_Nm",
    "motor_speed_rad_s",
    "road_velocity_m_s",
    "input_power_W",
    "dissipated_power_W",
)

DZ, FR = "deadzone", "friction"


def _dz(branch: int, u: float, a: float) -> float:
    """Dead-zone D(u; a) on a fixed branch."""
    if branch > 0:
        return u - a
    if branch < 0:
        return u + a
    return 0.0


def _dz_exact(u: float, a: float) -> float:
    return u - min(max(u, -a), a)


def _sign(x: float) -> int:
    return 1 if x > 0 else (-1 if x < 0 else 0)


class RoadNP:
    """Scalar Catmull-Rom road, bit-for-bit the formulas of `atid_jax.road.RoadSignal`."""

    def __init__(self, samples_m, dt_s: float):
        self.q = [float(v) for v in np.asarray(samples_m, dtype=np.float64).ravel()]
        self.dt = float(dt_s)
        self.n = len(self.q)

    @classmethod
    def from_signal(cls, road) -> RoadNP:
        return cls(np.asarray(road.samples_m), road.dt_s)

    def __call__(self, t: float) -> tuple[float, float]:
        """(q, dq/dt) at time t."""
        n, q = self.n, self.q
        x = min(max(t / self.dt, 0.0), n - 1.0)
        k = min(int(math.floor(x)), n - 2)
        s = x - k
        p0, p1, p2, p3 = q[max(k - 1, 0)], q[k], q[k + 1], q[min(k + 2, n - 1)]
        m1 = 0.5 * (p2 - p0)
        m2 = 0.5 * (p3 - p1)
        s2 = s * s
        s3 = s2 * s
        elev = (2 * s3 - 3 * s2 + 1) * p1 + (s3 - 2 * s2 + s) * m1 + (-2 * s3 + 3 * s2) * p2 + (s3 - s2) * m2
        ds = (6 * s2 - 6 * s) * p1 + (3 * s2 - 4 * s + 1) * m1 + (-6 * s2 + 6 * s) * p2 \
            + (3 * s2 - 2 * s) * m2
        return elev, ds / self.dt


# --------------------------------------------------------------------------------------------
# generic event-driven integrator for piecewise-smooth systems with dead-zones and frictions
# --------------------------------------------------------------------------------------------


class HybridSystem:
    """Interface of a piecewise-smooth system for `integrate_hybrid`.

    A subclass sets ``names`` and ``kinds`` (one of ``DZ``/``FR`` per switch; ``None`` for a
    switch frozen in the branch ``frozen_mode[i]``, e.g. a zero clearance), ``switch_scales``
    (the hysteresis of each switch is `HYSTERESIS` times its scale), optionally ``max_step``,
    and implements

    * ``evaluate(t, w, mode) -> (dw, values)``: the vector field in `mode` and, per switch,
      ``(u, a)`` for a dead-zone, ``(v,)`` for a slipping friction and ``(X, L)`` for a stuck
      one (see the module docstring);
    * ``project(w, mode) -> w``: enforce the velocity constraints of the stuck frictions.
    """

    names: tuple = ()
    kinds: tuple = ()
    switch_scales: tuple = ()  # per switch: scale of u (DZ) or (scale of v, scale of X) (FR)
    frozen_mode: dict = {}
    # events are only looked for at step ends: a switching function that moves with time
    # while the state rests (a stuck mass under a time-varying force) needs a bounded step
    max_step: float = np.inf

    def evaluate(self, t: float, w: np.ndarray, mode: tuple) -> tuple[np.ndarray, list]:
        raise NotImplementedError

    def project(self, w: np.ndarray, mode: tuple) -> np.ndarray:
        return w

    # ---- cached evaluation (solve_ivp calls fun and every event separately) ----
    def _cached(self, t, w, mode):
        key = (t, w.tobytes(), mode)
        if key != getattr(self, "_key", None):
            self._key = key
            self._val = self.evaluate(t, w, mode)
        return self._val

    def initial_mode(self, t: float, w: np.ndarray) -> tuple:
        """A mode consistent with (t, w): dead-zone branches from u, frictions from v (stuck
        if v = 0; `integrate_hybrid` then releases those whose required friction is too large)."""
        mode = [self.frozen_mode.get(i, 1 if kind == FR else 0) for i, kind in enumerate(self.kinds)]
        for _ in range(3):  # a half-width may depend on another switch's branch
            _, vals = self.evaluate(t, w, tuple(mode))
            for i, kind in enumerate(self.kinds):
                if kind == DZ:
                    u, a = vals[i]
                    mode[i] = 1 if u > a else (-1 if u < -a else 0)
        for i, kind in enumerate(self.kinds):
            if kind == FR:
                mode[i] = _sign(vals[i][0])
        return tuple(mode)


class HybridResult(NamedTuple):
    t: np.ndarray  # saved times
    w: np.ndarray  # (n_times, n_state)
    modes: list  # the mode at each saved time
    stats: dict


HYSTERESIS = 1e-9  # relative offset of every switching surface from the current mode's side


def _eta(system: HybridSystem, i: int, slot: int = 0) -> float:
    s = system.switch_scales[i]
    return HYSTERESIS * (s[slot] if isinstance(s, tuple) else s)


def _consistent(system: HybridSystem, t, w, mode: list):
    """Release stuck frictions whose required friction exceeds the limit (one at a time)."""
    for _ in range(4 * len(mode) + 4):
        _, vals = system.evaluate(t, w, tuple(mode))
        worst, worst_i = 0.0, -1
        for i, kind in enumerate(system.kinds):
            if kind == FR and mode[i] == 0:
                x, lim = vals[i]
                excess = abs(x) - lim - _eta(system, i, 1)
                if excess > worst:
                    worst, worst_i = excess, i
        if worst_i < 0:
            return mode
        mode[worst_i] = _sign(vals[worst_i][0])
    raise RuntimeError("could not find a consistent stick-slip mode")


def _events(system: HybridSystem, mode: tuple):
    """Terminal event functions for `mode` and, for each, (switch index, which).

    Every surface is offset by a hysteresis eta (HYSTERESIS times the switch's scale) towards
    the far side of the current mode, so the state a segment starts from (on the surface it
    just crossed, to round-off) is strictly on the near side of every event function: the
    sign-change detection of solve_ivp can neither re-trigger at once nor miss an immediate
    exit. The law of each mode is applied unchanged across the eta band (an O(eta) effect).
    """
    funcs, tags = [], []

    def make(i, which, offset, sign=1.0):
        def g(t, w):
            vals = system._cached(t, w, mode)[1][i]
            if which == "hi":
                return vals[0] - (vals[1] + offset)
            if which == "lo":
                return vals[0] + (vals[1] + offset)
            return sign * vals[0] + offset

        return g

    for i, kind in enumerate(system.kinds):
        m = mode[i]
        if kind == DZ:
            eta = _eta(system, i)
            if m == 0:  # gap: enter contact beyond a + eta
                specs = [("hi", 1.0, eta), ("lo", -1.0, eta)]
            elif m > 0:  # contact: leave below a - eta
                specs = [("hi", -1.0, -eta)]
            else:
                specs = [("lo", 1.0, -eta)]
        elif kind == FR and m == 0:  # stuck: release beyond L + eta
            eta = _eta(system, i, 1)
            specs = [("hi", 1.0, eta), ("lo", -1.0, eta)]
        elif kind == FR:  # slipping in direction m: event when m * v falls to -eta
            specs = [("v", -1.0, _eta(system, i, 0))]
        else:
            specs = []
        for which, direction, offset in specs:
            g = make(i, which, offset, float(m))
            g.terminal = True
            g.direction = direction
            funcs.append(g)
            tags.append((i, which))
    return funcs, tags


def _transition(system: HybridSystem, t, w, mode: tuple, i: int, which: str):
    """New (mode, state) after switch i's event `which` fired at (t, w)."""
    m = list(mode)
    kind = system.kinds[i]
    if kind == DZ:
        m[i] = 0 if mode[i] != 0 else (1 if which == "hi" else -1)
    elif mode[i] != 0:  # slipping element came to rest: try to stick
        m[i] = 0
    else:  # stuck element: required friction reached the limit
        m[i] = 1 if which == "hi" else -1
    w = system.project(w, tuple(m))
    m = _consistent(system, t, w, m)
    w = system.project(w, tuple(m))
    return tuple(m), w


def integrate_hybrid(
    system: HybridSystem,
    w0: Sequence[float],
    t_end: float,
    t_save: Sequence[float],
    *,
    method: str = "Radau",
    rtol: float = 1e-9,
    atol=1e-12,
    max_step: float | None = None,
    max_segments: int = 10_000_000,
    t0: float = 0.0,
    log_events: bool = False,
) -> HybridResult:
    """Integrate `system` from (t0, w0) to t_end, restarting at every mode change.

    Returns the state at `t_save` (ascending, within [t0, t_end]) and statistics: number of
    segments, of mode changes per switch, right-hand-side evaluations and the wall time; with
    `log_events`, also ``stats["events"]``: (time, switch name, old mode, new mode) per event.
    """
    tic = time.perf_counter()
    if max_step is None:
        max_step = system.max_step
    t_save = np.asarray(t_save, dtype=np.float64)
    w = np.asarray(w0, dtype=np.float64).copy()
    t = float(t0)
    mode = system.initial_mode(t, w)
    mode = tuple(_consistent(system, t, w, list(mode)))
    w = system.project(w, mode)
    out_w = np.full((t_save.size, w.size), np.nan)
    out_modes: list = [None] * t_save.size
    idx = int(np.searchsorted(t_save, t, side="left"))
    n_seg = n_fev = n_jev = n_lu = n_fallback = 0
    switch_counts = [0] * len(system.kinds)
    events: list = []
    stuck_at_same_t = 0
    while t < t_end:
        if n_seg > max_segments:
            raise RuntimeError(f"more than {max_segments} mode changes before t = {t:g}")
        funcs, tags = _events(system, mode)
        m = mode

        def fun(tt, ww, m=m):
            return system._cached(tt, ww, m)[0]

        sel = t_save[idx:]
        t_eval = sel if (sel.size and sel[-1] == t_end) else np.append(sel, t_end)  # never empty
        kw = dict(t_eval=t_eval, events=funcs or None, rtol=rtol, atol=atol, max_step=max_step)
        try:
            sol = solve_ivp(fun, (t, t_end), w, method=method, **kw)
        except ValueError:
            # an event bracket whose interpolated end values disagree in sign with the step
            # values (LSODA's interpolant is not exact at the step ends): redo with Radau
            if method == "Radau":
                raise
            n_fallback += 1
            sol = solve_ivp(fun, (t, t_end), w, method="Radau", **kw)
        n_seg += 1
        n_fev += sol.nfev
        n_jev += sol.njev
        n_lu += sol.nlu
        if sol.status < 0:
            raise RuntimeError(f"solve_ivp failed at t = {t:g} in mode {mode}: {sol.message}")
        k = min(len(sol.t), sel.size)
        if k:
            out_w[idx : idx + k] = np.asarray(sol.y)[:, :k].T
            out_modes[idx : idx + k] = [mode] * k
            idx += k
        if sol.status == 0:
            break
        # the terminal event that fired (the earliest one)
        fired = [(te[0], j) for j, te in enumerate(sol.t_events) if te.size]
        t_ev, j = min(fired)
        w_ev = sol.y_events[j][0]
        i, which = tags[j]
        switch_counts[i] += 1
        stuck_at_same_t = stuck_at_same_t + 1 if t_ev <= t else 0
        if stuck_at_same_t > 100:
            raise RuntimeError(f"mode chattering without progress at t = {t:g} (mode {mode})")
        t = float(t_ev)
        old_mode = mode
        mode, w = _transition(system, t, w_ev, mode, i, which)
        if log_events:
            events.append((t, system.names[i], old_mode, mode))
    stats = {
        "segments": n_seg,
        "mode_changes": {name: c for name, c, kind in zip(system.names, switch_counts, system.kinds,
                                                           strict=True) if kind is not None},
        "nfev": n_fev,
        "njev": n_jev,
        "nlu": n_lu,
        "radau_fallbacks": n_fallback,
        "wall_s": time.perf_counter() - tic,
    }
    if log_events:
        stats["events"] = events
    return HybridResult(t_save, out_w, out_modes, stats)


# --------------------------------------------------------------------------------------------
# the quarter car with the SF / PF ball-screw actuator
# --------------------------------------------------------------------------------------------


# effect parameters that only shape an effect whose amplitude is 0 (the reference refuses the rest)
_EFFECT_SHAPES = ("stribeck_speed_rad_s", "periodic_period_rad")


def _f(x) -> float:
    return float(np.asarray(x))


class Suspension(HybridSystem):
    """The SF or PF quarter car of MODEL.md §1-2 with exact non-smooth elements.

    Switch order: contact (DZ), screw friction (FR), motor clip (DZ), speed derating (DZ),
    then per planet class j: mesh_j (DZ), pin_j (FR). With ``audit=True`` two quadrature
    states, the input energy and the dissipated energy, are appended (they do not feed back).
    """

    def __init__(self, model: str, p, road: RoadNP, audit: bool = False):
        if model not in ("sf", "pf"):
            raise ValueError(f"the exact reference covers models 'sf' and 'pf', not {model!r}")
        extra = [f"effects.{f.name}" for f in dataclasses.fields(p.effects)
                 if f.name not in _EFFECT_SHAPES and _f(getattr(p.effects, f.name)) != 0.0]
        if extra:
            raise ValueError(f"the exact reference covers MODEL.md's friction law only; {', '.join(extra)} "
                             "must be 0")
        self.model = model
        self.road = road
        self.audit = bool(audit)
        v, tid, sc, mo, ge = p.vehicle, p.tid, p.screw, p.motor, p.gear
        self.m_s, self.m_u = _f(v.sprung_mass_kg), _f(v.unsprung_mass_kg)
        self.K, self.Kt = _f(v.spring_N_m), _f(v.tire_stiffness_N_m)
        self.k, self.c = _f(tid.tuned_spring_N_m), _f(tid.tuned_damping_Ns_m)
        self.r = _f(p.control.r_kg)
        self.G = 2.0 * math.pi / _f(sc.lead_m)
        self.ks, self.cs = _f(sc.axial_stiffness_N_m), _f(sc.axial_damping_Ns_m)
        self.a_c = self.ks * _f(sc.clearance_m)
        self.Tc, self.Tv = _f(sc.static_friction_Nm), _f(sc.viscous_friction_Nms)
        self.m_n = _f(sc.node_mass_kg)
        self.limits = bool(mo.limits_enabled)
        self.parallel = mo.routing == "parallel"
        self.T_peak = _f(mo.peak_torque_Nm)
        self.w_r = _f(mo.rated_speed_rpm) * 2.0 * math.pi / 60.0
        names = ["contact", "screw", "clip", "speed"]
        kinds: list = [DZ if self.a_c > 0 else None, FR if self.Tc > 0 else None,
                       DZ if self.limits else None, DZ if self.limits else None]
        # frozen switches: D(u; 0) = u is branch +1; without Coulomb friction the slip law
        # (with T_c = 0) holds everywhere
        frozen = {0: 1} if self.a_c == 0 else {}
        if self.Tc == 0:
            frozen[1] = 1
        scales: list = [max(self.a_c, 1.0), (1.0, max(self.G * self.Tc, 1.0)), self.T_peak, self.w_r]
        self.classes: list[tuple[float, int]] = []  # (backlash, number of planets)
        if model == "sf":
            self.b1 = _f(tid.inertance_kg)
        else:
            from .elements.planetary import PlanetaryGeometry

            geom = PlanetaryGeometry.from_params(p)
            self.R = _f(geom.radius_m)
            self.b1 = _f(geom.carrier_inertance_kg)
            self.m_pe = _f(geom.planet_mass_kg)
            self.rho = float(geom.spin_ratio)
            self.kr = _f(ge.mesh_stiffness_N_m)
            self.cr = _f(geom.mesh_damping_Ns_m(p))
            self.Tfpm, self.Tfpv = _f(ge.static_friction_Nm), _f(ge.viscous_friction_Nms)
            gaps = [float(g) for g in np.asarray(geom.backlash_m(p))]
            self.classes = [(g, gaps.count(g)) for g in sorted(set(gaps))]
            self.planet_class = [sorted(set(gaps)).index(g) for g in gaps]  # class of planet i
            for j, (g, _) in enumerate(self.classes):
                names += [f"mesh{j}", f"pin{j}"]
                kinds += [DZ if g > 0 else None, FR if self.Tfpm > 0 else None]
                if g == 0:
                    frozen[4 + 2 * j] = 1
                if self.Tfpm == 0:
                    frozen[5 + 2 * j] = 1
                scales += [max(self.kr * g, 1.0), (1.0, max(self.Tfpm, 1e-6))]
        self.names = tuple(names)
        self.kinds = tuple(kinds)
        self.switch_scales = tuple(scales)
        self.frozen_mode = frozen
        self.M = len(self.classes)
        self.n_state = 8 + 2 * self.M + (2 if self.audit else 0)

    def to_model_state(self, w: np.ndarray) -> np.ndarray:
        """The state of `atid_jax.suspension` ([x_b, v_b, y, y'] and one entry per planet).

        The map is linear, so it also maps a state derivative to the model's derivative.
        """
        w = np.asarray(w, dtype=np.float64)
        x_s, v_s, x_u, v_u, z, zd, d, dd = w[:8]
        y, yd = z - d, zd - dd
        base = [x_s, v_s, x_u, v_u, x_u + z, v_u + zd, y, yd]
        if self.model == "sf":
            return np.array(base)
        s, sd = self.R * self.G * y, self.R * self.G * yd
        pp = [s - w[8 + c] for c in self.planet_class]
        pd = [sd - w[8 + self.M + c] for c in self.planet_class]
        return np.array(base + pp + pd)

    def from_model_state(self, y) -> np.ndarray:
        """Inverse of `to_model_state` (the planets of one class must be in equal states)."""
        y = np.asarray(y, dtype=np.float64)
        x_s, v_s, x_u, v_u, x_b, v_b, yy, yd = y[:8]
        z, zd = x_b - x_u, v_b - v_u
        w = [x_s, v_s, x_u, v_u, z, zd, z - yy, zd - yd]
        if self.M:
            n_pl = len(self.planet_class)
            pp, pd = y[8 : 8 + n_pl], y[8 + n_pl : 8 + 2 * n_pl]
            s, sd = self.R * self.G * yy, self.R * self.G * yd
            e, ed = [], []
            for c in range(self.M):
                members = [i for i, ci in enumerate(self.planet_class) if ci == c]
                if np.ptp(pp[members]) > 0 or np.ptp(pd[members]) > 0:
                    raise ValueError("planets with equal backlash must start in equal states")
                e.append(s - pp[members[0]])
                ed.append(sd - pd[members[0]])
            w += e + ed
        if self.audit:
            w += [0.0, 0.0]
        return np.array(w)

    def project(self, w, mode):
        w = np.array(w, dtype=np.float64)
        if self.kinds[1] == FR and mode[1] == 0:
            w[7] = w[5]  # screw stuck: y' = z' - d' = 0
        if self.M:
            sd = self.R * self.G * (w[5] - w[7])
            for j in range(self.M):
                if self.kinds[5 + 2 * j] == FR and mode[5 + 2 * j] == 0:
                    w[8 + self.M + j] = sd * (1.0 + 1.0 / self.rho)  # w_rel,j = 0
        return w

    def evaluate(self, t, w, mode, outputs: bool = False):
        """(dw, switch values) in `mode`; with outputs=True also the `CHANNELS` values and
        the stored energy."""
        x_s, v_s, x_u, v_u, z, zd, d, dd = w[:8].tolist()
        q, qd = self.road(t)
        tire = self.Kt * (x_u - q)
        spring = self.K * (x_s - x_u)
        x_b, v_b = x_u + z, v_u + zd
        f_b = self.k * (x_s - x_b) + self.c * (v_s - v_b)
        a_s = (-spring - f_b) / self.m_s
        G = self.G
        yd = zd - dd
        omega = G * yd
        u_c = self.ks * d + self.cs * dd
        f_d = _dz(mode[0], u_c, self.a_c)
        cmd = -self.r * a_s / G  # commanded torque
        vals: list = [(u_c, self.a_c), None, None, None]
        if self.limits:
            wmax = self.w_r if mode[3] == 0 else (omega if mode[3] > 0 else -omega)
            lim = self.T_peak * self.w_r / wmax
            t_e = cmd if mode[2] == 0 else (lim if mode[2] > 0 else -lim)
            vals[2] = (cmd, lim)
            vals[3] = (omega, self.w_r)
        else:
            t_e = cmd
        f_a = G * t_e
        f_node, drive = (f_a, 0.0) if self.parallel else (0.0, f_a)
        a_b = (f_b - f_d + f_node) / self.m_n
        a_u = (spring + f_d - f_node - tire) / self.m_u
        zdd = a_b - a_u

        # rotating assembly: A = axial force on y except the screw friction and the
        # constraint torques of stuck planets
        A = f_d + drive
        S_F = 0.0  # sum of n_j F_j over stuck planets
        S_n = 0  # number of stuck planets
        planets = []
        if self.M:
            R, rho, RG = self.R, self.rho, self.R * G
            sd = RG * yd
            for j, (g, n) in enumerate(self.classes):
                e, ed = w[8 + j], w[8 + self.M + j]
                u = self.kr * e + self.cr * ed
                a = self.kr * g
                F = _dz(mode[4 + 2 * j], u, a)
                A -= RG * n * F
                wrel = -(rho * (sd - ed) + sd) / R
                pin = mode[5 + 2 * j]
                if pin != 0:
                    T = self.Tfpm * pin + self.Tfpv * wrel
                    A += G * n * T
                else:
                    T = 0.0  # set below
                    S_F += n * F
                    S_n += n
                planets.append([u, a, F, wrel, pin, T, e, ed, n])
        if mode[1] != 0:  # screw slipping
            t_f = self.Tc * mode[1] + self.Tv * omega
            if S_n:
                ydd = (A - G * t_f - (G * self.R / self.rho) * S_F) / (
                    self.b1 + S_n * self.m_pe * (self.R * G / self.rho) ** 2
                )
            else:
                ydd = (A - G * t_f) / self.b1
            vals[1] = (omega,)
        else:  # screw stuck: X = G T_f is the friction it needs
            ydd = 0.0
            X = A - (G * self.R / self.rho) * S_F if S_n else A
            t_f = X / G
            vals[1] = (X, G * self.Tc)
        dw = [v_s, a_s, v_u, a_u, zd, zdd, dd, zdd - ydd]
        if self.M:
            RG = self.R * G
            edd = []
            for pl in planets:
                u, a, F, wrel, pin, T, e, ed, n = pl
                if pin != 0:
                    pdd = (F + self.rho * T / self.R) / self.m_pe
                    vals += [(u, a), (wrel,)]
                else:
                    pdd = -RG * ydd / self.rho
                    pl[5] = T = (self.R / self.rho) * (self.m_pe * pdd - F)
                    vals += [(u, a), (T, self.Tfpm)]
                edd.append(RG * ydd - pdd)
            dw += [pl[7] for pl in planets] + edd
        if self.audit or outputs:
            motor_power = f_a * (zd if self.parallel else yd)
            p_in = -tire * qd + motor_power
            diss = self.c * (v_s - v_b) ** 2
            diss += (f_d - _dz_exact(self.ks * d, self.a_c)) * dd + t_f * omega
            for _u, a, F, wrel, _pin, T, e, ed, n in planets:
                diss += n * ((F - _dz_exact(self.kr * e, a)) * ed + T * wrel)
            if self.audit:
                dw += [p_in, diss]
        dw = np.array(dw)
        if not outputs:
            return dw, vals
        q_out = (a_s, tire, x_s - x_u, f_a, zd, motor_power, t_e, omega, qd, p_in, diss)
        # stored energy (J), with the exact clearance / backlash potentials
        ks, kr = self.ks, getattr(self, "kr", 0.0)
        energy = 0.5 * (self.m_s * v_s**2 + self.m_u * v_u**2 + self.m_n * v_b**2 + self.b1 * yd**2)
        energy += 0.5 * (self.K * (x_s - x_u) ** 2 + self.Kt * (x_u - q) ** 2 + self.k * (x_s - x_b) ** 2)
        energy += max(abs(ks * d) - self.a_c, 0.0) ** 2 / (2.0 * ks)
        if self.M:
            sd = self.R * G * yd
            for _u, a, _F, _wrel, _pin, _T, e, ed, n in planets:
                energy += n * (0.5 * self.m_pe * (sd - ed) ** 2 + max(abs(kr * e) - a, 0.0) ** 2 / (2.0 * kr))
        return dw, vals, q_out, energy

    def state_scales(self) -> np.ndarray:
        """Typical magnitudes of the state components (they set the absolute tolerances)."""
        s = [1e-2, 1e-1, 1e-2, 1e-1, 1e-2, 1e-1, 1e-6, 1e-3] + [1e-6] * self.M + [1e-2] * self.M
        return np.array(s + ([1.0, 1.0] if self.audit else []))


class ReferenceRun(NamedTuple):
    """Channels at the save times (each shape (n_times,)), the times, and statistics.

    `channels` has every name of `CHANNELS` (as `atid_jax.simulate.Run.channels`, so
    `atid_jax.metrics.per_seed_metrics` applies) plus ``stored_energy_J`` and, with
    ``audit=True``, ``input_energy_J`` and ``dissipated_energy_J`` (integrated from t = 0).
    """

    channels: dict[str, np.ndarray]
    t: np.ndarray
    stats: dict


def simulate_exact(
    model: str,
    p,
    road,
    t_save=None,
    *,
    duration_s: float | None = None,
    method: str = "Radau",
    rtol: float = 1e-7,
    atol_scale: float | None = None,
    max_step: float | None = None,
    audit: bool = False,
) -> ReferenceRun:
    """Exact non-smooth solution of `model` ("sf" | "pf") for one road; see the module doc.

    road: an `atid_jax.road.RoadSignal`, or the array of its samples (spacing
    ``p.road.sample_interval_s``). t_save: output times (default
    `atid_jax.simulate.save_times(p.solver)`, the samples the JAX engine saves). duration_s:
    default ``p.solver.duration_s``. method: a stiff `solve_ivp` method ("Radau", "BDF",
    "LSODA"). The absolute tolerance of each state component is ``atol_scale`` (default
    `rtol`) times its typical magnitude (`Suspension.state_scales`). max_step: default the road
    sample interval. The smoothing widths of `p` are not used; the equations are the resolved
    ones (``model.stiff_modes`` of `p` is ignored).
    """
    from .suspension import initial_state, resolved

    p = resolved(p)
    if hasattr(road, "samples_m"):
        rnp = RoadNP.from_signal(road)
    else:
        rnp = RoadNP(road, p.road.sample_interval_s)
    if t_save is None:
        from .simulate import save_times

        t_save = save_times(p.solver)
    t_end = float(duration_s if duration_s is not None else p.solver.duration_s)
    system = Suspension(model, p, rnp, audit=audit)
    atol = (rtol if atol_scale is None else atol_scale) * system.state_scales()
    w0 = system.from_model_state(initial_state(model, p, rnp(0.0)[0]))
    res = integrate_hybrid(
        system, w0, t_end, t_save, method=method, rtol=rtol, atol=atol,
        max_step=rnp.dt if max_step is None else max_step,
    )
    outs, energy = [], []
    for t, w, m in zip(res.t, res.w, res.modes, strict=True):
        _, _, q_out, e = system.evaluate(t, w, m, outputs=True)
        outs.append(q_out)
        energy.append(e)
    outs = np.array(outs)
    channels = {name: outs[:, i] for i, name in enumerate(CHANNELS)}
    channels["stored_energy_J"] = np.array(energy)
    if audit:
        channels["input_energy_J"] = res.w[:, -2]
        channels["dissipated_energy_J"] = res.w[:, -1]
    stats = dict(res.stats, model=model, method=method, rtol=rtol)
    return ReferenceRun(channels, res.t, stats)


def simulate_exact_seed(model: str, p, seed: int, **kwargs) -> ReferenceRun:
    """`simulate_exact` on the road of integer `seed`: the road `atid_jax.simulate` uses."""
    import jax

    from .road import generate

    dur = kwargs.get("duration_s") or p.solver.duration_s
    road = generate(jax.random.key(int(seed)), p.road, dur)
    return simulate_exact(model, p, road, **kwargs)


# --------------------------------------------------------------------------------------------
# a 1-DOF check problem
# --------------------------------------------------------------------------------------------


class CoulombOscillator(HybridSystem):
    """m x'' = F0 sin(W t) - k x - c x' - F_c sgn(x'), with true stick (state [x, x']).

    Stuck (x' = 0) while |F0 sin(W t) - k x| <= F_c; slip resumes in the direction of that
    force. Used by the tests against a hand-solved answer.
    """

    names = ("friction",)
    kinds = (FR,)

    def __init__(self, mass, coulomb, amplitude, omega, stiffness=0.0, damping=0.0):
        self.m, self.Fc, self.F0, self.W = float(mass), float(coulomb), float(amplitude), float(omega)
        self.kx, self.cx = float(stiffness), float(damping)
        self.switch_scales = ((max(abs(self.F0), self.Fc) / (self.m * self.W), self.Fc),)
        self.max_step = 2.0 * math.pi / self.W / 50.0

    def evaluate(self, t, w, mode):
        x, v = w.tolist()
        f = self.F0 * math.sin(self.W * t) - self.kx * x
        if mode[0] == 0:
            return np.array([0.0, 0.0]), [(f, self.Fc)]
        return np.array([v, (f - self.cx * v - self.Fc * mode[0]) / self.m]), [(v,)]

    def project(self, w, mode):
        w = np.array(w, dtype=np.float64)
        if mode[0] == 0:
            w[1] = 0.0
        return w


# --------------------------------------------------------------------------------------------
# comparison helpers: the smoothed JAX model with scaled widths, relative errors
# --------------------------------------------------------------------------------------------

WIDTH_FIELDS = (
    "screw_speed_width_rad_s",
    "planet_speed_width_rad_s",
    "contact_force_width_N",
    "mesh_force_width_N",
    "torque_limit_width_Nm",
)


def widths_of(p) -> np.ndarray:
    """The smoothing widths of `p`, in `WIDTH_FIELDS` order."""
    return np.array([_f(getattr(p.smoothing, n)) for n in WIDTH_FIELDS])


def make_smoothed_solver(model: str, p):
    """A compiled batch solve of the smoothed JAX model on the roads of given seeds.

    Returns ``solve_batch(widths, r_kg, seeds) -> atid_jax.simulate.Run`` where `widths` is
    (B, 5) in `WIDTH_FIELDS` order, `r_kg` (B,) and `seeds` (B,) integers: member b is
    `atid_jax.simulate.solve` with those widths and that control gain on the road of seed b
    (the road `atid_jax.simulate.monte_carlo` uses). One compilation serves every call with the
    same batch size; the widths and gains are traced, the rest of `p` is fixed.
    """
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from .road import generate
    from .simulate import solve

    def one(wid, r, seed):
        q = eqx.tree_at(lambda pp: [getattr(pp.smoothing, n) for n in WIDTH_FIELDS], p,
                        [wid[i] for i in range(len(WIDTH_FIELDS))])
        q = eqx.tree_at(lambda pp: pp.control.r_kg, q, r)
        road = generate(jax.random.key(seed), p.road, p.solver.duration_s)
        return solve(model, q, road)

    batch = jax.jit(jax.vmap(one))

    def solve_batch(widths, r_kg, seeds):
        return batch(jnp.asarray(widths, dtype=jnp.float64), jnp.asarray(r_kg, dtype=jnp.float64),
                     jnp.asarray(seeds, dtype=jnp.uint32))

    return solve_batch


def relative_error(value, reference) -> float:
    """|value - reference| / |reference| (nan when the reference is 0)."""
    value, reference = float(value), float(reference)
    return abs(value - reference) / abs(reference) if reference != 0.0 else float("nan")
