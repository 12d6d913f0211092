"""The quarter-car assembly with a pluggable actuator (MODEL.md §1-2).

The suspension (body, wheel, main spring, tyre, tuned branch k || c, the control law) is the
same for every actuator; the actuator between the node and the wheel is one of

    "linear"  ideal inerter b, massless node                     (MODEL.md §1, linear model)
    "sf"      ball screw + single flywheel: node mass, screw-nut contact with clearance,
              screw friction, rotating inertance b, PMSM            (MODEL.md §2.1-2.3, 2.5)
    "pf"      as "sf" with the planetary flywheel: carrier + N planets on backlash meshes
              with pin friction                                    (MODEL.md §2.3)

State vector (flat, float64), indices in `layout(model, params)`:

    common  [x_s, v_s, x_u, v_u]
    linear  + [z, z']                 z = x_b - x_u (inerter stroke)
    sf      + [x_b, v_b, y, y']       y = screw rotation as axial travel (theta = G y)
    pf      + [x_b, v_b, y, y', p_1..p_N, p_1'..p_N']

Conventions: displacements upward from static equilibrium, m; F_b = k (x_s - x_b) +
c (v_s - v_b) pulls the node toward the body; the active force F_A (on the node, upward +; its
reaction on the wheel) is commanded as F_A = -r * a_s.

`evaluate` returns the state derivative and every physical quantity of interest (forces,
powers, motor torque and speed) from one place, so the vector field, the outputs and the
power-balance audit cannot drift apart.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
from jax import Array

from . import elements as el
from .params import Params
from .road import RoadSignal

__all__ = ["MODELS", "Quantities", "state_size", "evaluate", "stored_energy", "initial_state"]

MODELS = ("linear", "sf", "pf")


class Quantities(NamedTuple):
    """Physical quantities at one instant (SI units)."""

    body_acc_m_s2: Array
    tire_load_N: Array  # dynamic tyre load K_t (x_u - q)
    suspension_travel_m: Array  # x_s - x_u
    active_force_N: Array  # axial equivalent of the delivered motor torque, G T_e
    actuator_speed_m_s: Array  # v_b - v_u (node relative to housing)
    actuator_power_W: Array  # F_A (v_b - v_u), MODEL.md §5
    motor_torque_Nm: Array
    motor_speed_rad_s: Array
    road_velocity_m_s: Array
    input_power_W: Array  # road + motor power into the system
    dissipated_power_W: Array  # every damper and friction


def state_size(model: str, p: Params) -> int:
    if model == "linear":
        return 6
    if model == "sf":
        return 8
    if model == "pf":
        return 8 + 2 * p.gear.planet_count
    raise ValueError(f"unknown model {model!r}; expected one of {', '.join(MODELS)}")


def initial_state(model: str, p: Params) -> Array:
    """At rest at static equilibrium (planets centred in their backlash)."""
    return jnp.zeros(state_size(model, p))


class _Widths(NamedTuple):
    screw: float | None
    planet: float | None
    contact: float | None
    mesh: float | None
    torque: float | None


def _widths(p: Params, exact: bool) -> _Widths:
    if exact:
        return _Widths(None, None, None, None, None)
    s = p.smoothing
    return _Widths(
        s.screw_speed_width_rad_s,
        s.planet_speed_width_rad_s,
        s.contact_force_width_N,
        s.mesh_force_width_N,
        s.torque_limit_width_Nm,
    )


def evaluate(
    model: str, t, y: Array, p: Params, road: RoadSignal, exact: bool = False
) -> tuple[Array, Quantities]:
    """State derivative dy/dt and the `Quantities` at (t, y).

    exact=True uses the exact sgn / dead-zone / clip (for event-driven references only).
    """
    v, tid = p.vehicle, p.tid
    x_s, v_s, x_u, v_u = y[0], y[1], y[2], y[3]
    q = road.elevation(t)
    qdot = road.velocity(t)
    tire = v.tire_stiffness_N_m * (x_u - q)
    spring = v.spring_N_m * (x_s - x_u)

    if model == "linear":
        z, zd = y[4], y[5]
        x_b, v_b = x_u + z, v_u + zd
    else:
        x_b, v_b = y[4], y[5]
    f_b = el.spring_damper_force(x_s - x_b, v_s - v_b, tid.tuned_spring_N_m, tid.tuned_damping_Ns_m)
    a_s = (-spring - f_b) / v.sprung_mass_kg
    f_cmd = -p.control.r_kg * a_s  # active compensation (MODEL.md §1)
    damper_diss = tid.tuned_damping_Ns_m * (v_s - v_b) ** 2
    road_power = -tire * qdot

    if model == "linear":
        # massless node: 0 = F_b - b z'' + F_A  =>  z'' = (F_b + F_A) / b; the wheel feels F_b.
        zdd = (f_b + f_cmd) / tid.inertance_kg
        a_u = (spring + f_b - tire) / v.unsprung_mass_kg
        dy = jnp.stack([v_s, a_s, v_u, a_u, zd, zdd])
        G = 2.0 * math.pi / p.screw.lead_m
        power = f_cmd * zd
        return dy, Quantities(
            a_s, tire, x_s - x_u, f_cmd, zd, power, f_cmd / G, G * zd, qdot,
            road_power + power, damper_diss,
        )

    w = _widths(p, exact)
    sc = p.screw
    G = 2.0 * math.pi / sc.lead_m
    yy, yd = y[6], y[7]
    z, zd = x_b - x_u, v_b - v_u
    omega = G * yd

    # screw-nut contact with clearance, screw friction, motor
    f_d = el.clearance_force(z - yy, zd - yd, sc.axial_stiffness_N_m, sc.axial_damping_Ns_m, sc.clearance_m, w.contact)
    t_f = el.coulomb_viscous_torque(omega, sc.static_friction_Nm, sc.viscous_friction_Nms, w.screw)
    t_e = el.motor_torque(f_cmd / G, omega, p.motor, w.torque)
    f_a = G * t_e
    parallel = p.motor.routing == "parallel"
    f_node = f_a if parallel else 0.0  # active force on the node terminal
    rotor_drive = 0.0 if parallel else f_a  # axial equivalent of T_e on the rotor

    a_b = (f_b - f_d + f_node) / sc.node_mass_kg
    a_u = (spring + f_d - f_node - tire) / v.unsprung_mass_kg
    rot_force = f_d - G * t_f + rotor_drive  # axial generalised force on y

    motor_power = f_a * (zd if parallel else yd)
    contact_diss = (f_d - el.clearance_elastic_force(z - yy, sc.axial_stiffness_N_m, sc.clearance_m, w.contact)) * (zd - yd)
    diss = damper_diss + contact_diss + t_f * omega

    if model == "sf":
        ydd = rot_force / tid.inertance_kg
        dy = jnp.stack([v_s, a_s, v_u, a_u, v_b, a_b, yd, ydd])
    else:
        geom = el.PlanetaryGeometry.from_params(p)
        n = geom.planet_count
        pp, pd = y[8 : 8 + n], y[8 + n : 8 + 2 * n]
        s_c, s_cd = geom.radius_m * G * yy, geom.radius_m * G * yd
        k_r, c_r, g_r = p.gear.mesh_stiffness_N_m, geom.mesh_damping_Ns_m(p), geom.backlash_m(p)
        f_p = el.mesh_force(s_c - pp, s_cd - pd, k_r, c_r, g_r, w.mesh)
        t_fp, w_rel, q_p, q_s = el.planet_friction(geom, s_cd, pd, p, w.planet)
        ydd = (rot_force - geom.radius_m * G * jnp.sum(f_p - q_s)) / geom.carrier_inertance_kg
        pdd = (f_p + q_p) / geom.planet_mass_kg
        dy = jnp.concatenate([jnp.stack([v_s, a_s, v_u, a_u, v_b, a_b, yd, ydd]), pd, pdd])
        mesh_diss = (f_p - el.mesh_elastic_force(s_c - pp, k_r, g_r, w.mesh)) * (s_cd - pd)
        diss = diss + jnp.sum(mesh_diss) + jnp.sum(t_fp * w_rel)

    return dy, Quantities(
        a_s, tire, x_s - x_u, f_a, zd, f_a * zd, t_e, omega, qdot, road_power + motor_power, diss
    )


def stored_energy(model: str, t, y: Array, p: Params, road: RoadSignal) -> Array:
    """Kinetic + potential energy (J), written independently of `evaluate`'s equations."""
    v, tid = p.vehicle, p.tid
    x_s, v_s, x_u, v_u = y[0], y[1], y[2], y[3]
    q = road.elevation(t)
    e = 0.5 * (v.sprung_mass_kg * v_s**2 + v.unsprung_mass_kg * v_u**2)
    e += 0.5 * v.spring_N_m * (x_s - x_u) ** 2 + 0.5 * v.tire_stiffness_N_m * (x_u - q) ** 2
    if model == "linear":
        x_b = x_u + y[4]
        e += 0.5 * tid.inertance_kg * y[5] ** 2
        return e + 0.5 * tid.tuned_spring_N_m * (x_s - x_b) ** 2
    x_b, v_b, yy, yd = y[4], y[5], y[6], y[7]
    sc, sm = p.screw, p.smoothing
    G = 2.0 * math.pi / sc.lead_m
    e += 0.5 * tid.tuned_spring_N_m * (x_s - x_b) ** 2 + 0.5 * sc.node_mass_kg * v_b**2
    e += el.clearance_potential(x_b - x_u - yy, sc.axial_stiffness_N_m, sc.clearance_m, sm.contact_force_width_N)
    if model == "sf":
        return e + 0.5 * tid.inertance_kg * yd**2
    geom = el.PlanetaryGeometry.from_params(p)
    n = geom.planet_count
    pp, pd = y[8 : 8 + n], y[8 + n : 8 + 2 * n]
    e += 0.5 * geom.carrier_inertance_kg * yd**2 + 0.5 * geom.planet_mass_kg * jnp.sum(pd**2)
    rel = geom.radius_m * G * yy - pp
    return e + jnp.sum(el.mesh_potential(rel, p.gear.mesh_stiffness_N_m, geom.backlash_m(p), sm.mesh_force_width_N))
