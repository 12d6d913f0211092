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
from .actuator import ball_screw, ball_screw_energy, internal_size, widths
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
    if model in ("sf", "pf"):
        return 6 + internal_size(model, p)
    raise ValueError(f"unknown model {model!r}; expected one of {', '.join(MODELS)}")


def initial_state(model: str, p: Params, road_m=0.0) -> Array:
    """At rest at static equilibrium on a road at elevation `road_m` (body, wheel and node
    lifted by it, springs unstretched, planets centred in their backlash)."""
    y = jnp.zeros(state_size(model, p))
    idx = [0, 2] if model == "linear" else [0, 2, 4]
    return y.at[jnp.asarray(idx)].set(road_m)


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
    G = 2.0 * math.pi / p.screw.lead_m

    if model == "linear":
        # massless node: 0 = F_b - b z'' + F_A  =>  z'' = (F_b + F_A) / b; the wheel feels F_b.
        zdd = (f_b + f_cmd) / tid.inertance_kg
        a_u = (spring + f_b - tire) / v.unsprung_mass_kg
        dy = jnp.stack([v_s, a_s, v_u, a_u, zd, zdd])
        power = f_cmd * zd
        return dy, Quantities(
            a_s, tire, x_s - x_u, f_cmd, zd, power, f_cmd / G, G * zd, qdot,
            road_power + power, damper_diss,
        )

    act = ball_screw(model, x_b - x_u, v_b - v_u, y[6:], f_cmd / G, p, widths(p, exact))
    f_node = act.active_force_N if p.motor.routing == "parallel" else 0.0  # on the nut terminal
    a_b = (f_b - act.nut_force_N + f_node) / p.screw.node_mass_kg
    a_u = (spring + act.nut_force_N - f_node - tire) / v.unsprung_mass_kg
    dy = jnp.concatenate([jnp.stack([v_s, a_s, v_u, a_u, v_b, a_b]), act.rate])
    zd = v_b - v_u
    return dy, Quantities(
        a_s, tire, x_s - x_u, act.active_force_N, zd, act.active_force_N * zd, act.motor_torque_Nm,
        act.motor_speed_rad_s, qdot, road_power + act.motor_power_W, damper_diss + act.dissipated_power_W,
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
    x_b, v_b = y[4], y[5]
    e += 0.5 * tid.tuned_spring_N_m * (x_s - x_b) ** 2 + 0.5 * p.screw.node_mass_kg * v_b**2
    return e + ball_screw_energy(model, x_b - x_u, y[6:], p)
