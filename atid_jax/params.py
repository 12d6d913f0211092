"""Parameter pytrees: one `equinox.Module` per config section, SI units in every name.

Numeric fields are pytree leaves, so any of them can be replaced by a traced array and
`vmap`-ed or differentiated (``eqx.tree_at``). Integers, strings and switches that change the
shape or the structure of the model (tooth counts, planet count, routing, solver name) are
static fields: changing one recompiles, on purpose.

Each field carries its validation rule in ``metadata`` (see `Rule`); `atid_jax.config` reads
these rules, so the schema lives in one place: here.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import equinox as eqx

__all__ = [
    "Rule",
    "transmission_rad_m",
    "Vehicle",
    "TID",
    "Control",
    "Screw",
    "Motor",
    "Gear",
    "Road",
    "Smoothing",
    "Model",
    "Solver",
    "Params",
    "ISO_8608_CLASSES",
    "SECTIONS",
]

# ISO 8608 geometric-mean displacement PSD G_q(n0) at n0 = 0.1 1/m, in m^3.
ISO_8608_CLASSES: dict[str, float] = {
    c: 16e-6 * 4.0**i for i, c in enumerate("ABCDEFGH")
}


@dataclasses.dataclass(frozen=True)
class Rule:
    """How a config value is checked.

    kind: "float", "int", "str", "bool" or "float_list".
    low/high: hard bounds (sign and physical range); ``low_open``/``high_open`` make them strict.
    choices: allowed strings.
    typical: (lo, hi), the range of a real quarter car / actuator, in `unit`. A nonzero value
    outside it is accepted with a `ConfigWarning`, unless it is more than
    `config.UNIT_FACTOR` (10) times outside, which is refused as a probable unit slip
    (grams or tonnes for kg, mm for m, N/mm for N/m: a factor of 1000). docs/errors.md.
    """

    kind: str = "float"
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] = ()
    typical: tuple[float, float] | None = None
    unit: str = ""

    def expected(self) -> str:
        """A human description of what the rule accepts."""
        if self.kind == "str":
            return "one of " + ", ".join(repr(c) for c in self.choices)
        if self.kind == "bool":
            return "true or false"
        noun = {"float": "a finite number", "int": "an integer",
                "float_list": "a list of finite numbers"}[self.kind]
        fmt = (lambda x: str(int(x))) if self.kind == "int" else (lambda x: f"{x:g}")
        parts = []
        if self.low is not None:
            parts.append(("> " if self.low_open else ">= ") + fmt(self.low))
        if self.high is not None:
            parts.append(("< " if self.high_open else "<= ") + fmt(self.high))
        return noun + (" " + " and ".join(parts) if parts else "")


def transmission_rad_m(lead_m):
    """G = 2 pi / P (rad/m): the screw's rotation per metre of nut travel, for a lead P in m.
    The one definition of the transmission (`Screw.transmission_rad_m` reads it)."""
    return 2.0 * math.pi / lead_m


def _num(low=None, high=None, *, low_open=False, high_open=False, static=False, typical=None, unit=""):
    rule = Rule("float", low, high, low_open, high_open, typical=typical, unit=unit)
    return eqx.field(static=static, metadata={"rule": rule})


def positive(high=None, **kw):
    return _num(0.0, high, low_open=True, **kw)


def nonneg(high=None, **kw):
    return _num(0.0, high, **kw)


def _static(rule: Rule):
    return eqx.field(static=True, metadata={"rule": rule})


class Vehicle(eqx.Module):
    """Quarter car (MODEL.md §1)."""

    sprung_mass_kg: float = positive(typical=(50.0, 2000.0), unit="kg")
    unsprung_mass_kg: float = positive(typical=(5.0, 500.0), unit="kg")
    spring_N_m: float = positive(typical=(2e3, 1e6), unit="N/m")
    tire_stiffness_N_m: float = positive(typical=(2e4, 5e6), unit="N/m")


class TID(eqx.Module):
    """Tuned inerter damper branch: body -(k || c)- node -(inerter b)- wheel."""

    tuned_spring_N_m: float = nonneg(typical=(1e2, 1e6), unit="N/m")
    tuned_damping_Ns_m: float = nonneg(typical=(10.0, 1e5), unit="N·s/m")
    inertance_kg: float = positive(typical=(1.0, 1e4), unit="kg")


class Control(eqx.Module):
    """Active compensation F_A = -r * body acceleration (r >= 0; r = 0 is the passive TID)."""

    r_kg: float = nonneg()


class Screw(eqx.Module):
    """Ball screw and screw-nut contact (MODEL.md §2.1-2.2)."""

    lead_m: float = positive(0.1, typical=(1e-3, 0.05), unit="m")
    inertia_kgm2: float = nonneg(typical=(1e-7, 1e-2), unit="kg·m²")
    static_friction_Nm: float = nonneg(50.0, unit="N·m")
    viscous_friction_Nms: float = nonneg(10.0, unit="N·m·s/rad")
    clearance_m: float = nonneg(0.01, unit="m")
    axial_stiffness_N_m: float = positive(typical=(1e6, 1e11), unit="N/m")
    axial_damping_Ns_m: float = nonneg()
    node_mass_kg: float = positive(typical=(1e-3, 20.0), unit="kg")

    @property
    def transmission_rad_m(self):
        """G = 2 pi / P: screw rotation per metre of nut travel."""
        return transmission_rad_m(self.lead_m)


class Motor(eqx.Module):
    """PMSM on the screw (MODEL.md §2.5)."""

    rotor_inertia_kgm2: float = nonneg(typical=(1e-7, 1e-2), unit="kg·m²")
    rated_torque_Nm: float = positive(typical=(0.01, 100.0), unit="N·m")
    peak_torque_Nm: float = positive(typical=(0.01, 300.0), unit="N·m")
    rated_speed_rpm: float = positive(1e5, typical=(100.0, 3e4), unit="rpm")
    torque_constant_Nm_A: float = positive(typical=(0.01, 10.0), unit="N·m/A")
    limits_enabled: bool = _static(Rule("bool"))
    routing: str = _static(Rule("str", choices=("parallel", "screw")))

    @property
    def rated_speed_rad_s(self):
        return self.rated_speed_rpm * 2.0 * math.pi / 60.0


class Gear(eqx.Module):
    """Planetary flywheel: ring fixed, carrier on the screw, N planets (MODEL.md §2.3)."""

    ring_teeth: int = _static(Rule("int", 2, 1000))
    planet_teeth: int = _static(Rule("int", 1, 1000))
    planet_count: int = _static(Rule("int", 1, 16))
    module_m: float = positive(0.05, typical=(2e-4, 0.01), unit="m")
    pressure_angle_deg: float = _num(0.0, 45.0, low_open=True, high_open=True)
    planet_rotation_mass_kg: float = positive()
    planet_revolution_mass_kg: float = nonneg()
    carrier_rotation_mass_kg: float = nonneg()
    static_friction_Nm: float = nonneg(10.0, unit="N·m")
    viscous_friction_Nms: float = nonneg(1.0, unit="N·m·s/rad")
    backlash_m: float = nonneg(0.01, unit="m")
    planet_backlash_m: tuple = eqx.field(
        static=True, metadata={"rule": Rule("float_list", 0.0, 0.01, unit="m")}
    )
    mesh_stiffness_N_m: float = positive(typical=(1e6, 1e11), unit="N/m")
    mesh_damping_ratio: float = nonneg(2.0)


class Road(eqx.Module):
    """ISO 8608 random road (MODEL.md §4)."""

    iso_class: str = _static(Rule("str", choices=tuple(ISO_8608_CLASSES)))
    speed_kmh: float = positive(300.0, unit="km/h")
    reference_spatial_frequency_per_m: float = positive()
    low_cutoff_per_m: float = nonneg()
    sample_interval_s: float = _num(0.0, 0.01, low_open=True, static=True)

    @property
    def speed_m_s(self):
        return self.speed_kmh / 3.6

    @property
    def displacement_psd_m3(self) -> float:
        """G_q(n0) of the class, m^3."""
        return ISO_8608_CLASSES[self.iso_class]


class Smoothing(eqx.Module):
    """Widths of the smoothed sgn, dead-zone and saturation (MODEL.md §2.4)."""

    screw_speed_width_rad_s: float = positive()
    planet_speed_width_rad_s: float = positive()
    contact_force_width_N: float = positive()
    mesh_force_width_N: float = positive()
    torque_limit_width_Nm: float = positive()
    stick_slip_width_Nm: float = positive(typical=(1e-5, 1.0), unit="N·m")  # reduced model's stick-slip screw friction


STIFF_MODES = ("reduced", "resolved")


class Model(eqx.Module):
    """How the stiff modes that no metric needs are treated (docs/solver.md, `atid_jax.suspension`).

    ``"resolved"``: the equations of MODEL.md as written (node mass on the screw-nut contact,
    planets on their mesh stiffness, tanh friction) — the reference. ``"reduced"``: the same
    physics without the stiff modes: a quasi-static node carrying its inertia to first order,
    stick-slip friction whose stuck phase relaxes in `stick_relaxation_s`, and the planet-on-mesh
    mode placed at most at `mesh_mode_hz`.
    """

    stiff_modes: str = _static(Rule("str", choices=STIFF_MODES))
    stick_relaxation_s: float = positive(0.1, typical=(1e-5, 1e-2), unit="s")
    mesh_mode_hz: float = positive(typical=(100.0, 1e5), unit="Hz")


SOLVER_METHODS = ("kvaerno3", "kvaerno5", "tsit5", "dopri5", "dopri8")


class Solver(eqx.Module):
    """Integration and Monte-Carlo settings. All static: they shape the compiled program."""

    method: str = _static(Rule("str", choices=SOLVER_METHODS))
    rtol: float = _num(0.0, 1.0, low_open=True, high_open=True, static=True)
    atol: float = _num(0.0, 1.0, low_open=True, high_open=True, static=True)
    max_steps: int = _static(Rule("int", 1, 10**9))
    duration_s: float = _num(0.0, 3600.0, low_open=True, static=True, unit="s")
    transient_s: float = _num(0.0, static=True)
    save_rate_hz: float = _num(0.0, 1e5, low_open=True, static=True)
    seeds: int = _static(Rule("int", 1, 10000))
    first_seed: int = _static(Rule("int", 0, 2**32 - 1))  # seeds are uint32


class Params(eqx.Module):
    """Every parameter of a run, one field per config section."""

    vehicle: Vehicle
    tid: TID
    control: Control
    screw: Screw
    motor: Motor
    gear: Gear
    road: Road
    smoothing: Smoothing
    model: Model
    solver: Solver


SECTIONS: dict[str, type[eqx.Module]] = {
    f.name: f.type if isinstance(f.type, type) else globals()[f.type]
    for f in dataclasses.fields(Params)
}


def rule_of(section: str, name: str) -> Rule:
    """The validation rule of `section.name` (KeyError if there is no such field)."""
    for f in dataclasses.fields(SECTIONS[section]):
        if f.name == name:
            return f.metadata["rule"]
    raise KeyError(f"{section}.{name}")


def field_names(section: str) -> list[str]:
    return [f.name for f in dataclasses.fields(SECTIONS[section])]


def as_dict(params: Params) -> dict[str, dict[str, Any]]:
    """Plain nested dict of every value (for result files and reproducibility records)."""
    out: dict[str, dict[str, Any]] = {}
    for sec in SECTIONS:
        mod = getattr(params, sec)
        vals = {}
        for name in field_names(sec):
            v = getattr(mod, name)
            try:
                v = float(v) if not isinstance(v, (bool, int, str, tuple, list)) else v
            except TypeError:  # a batched (vmapped) leaf
                v = [float(x) for x in v]
            vals[name] = list(v) if isinstance(v, tuple) else v
        out[sec] = vals
    return out
