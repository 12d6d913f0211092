"""The optimisation config: one TOML file (and optional overlays), validated into a frozen `Settings`.

Layout (see configs/optimise.toml for every key with its rationale)::

    [optimise]        model, engine, base config, seeds (optimisation and validation), out dir
    [vehicle] ...     partial overrides of the base model config (same keys as configs/paper.toml)
    [design]          "section.field" = { low, high, scale = "log" | "linear", init, enabled }
    [objective]       weights of the normalised cost terms
    [constraints]     method, safety margins, which constraints, their limits
    [relations.*]     the declared physical couplings (flywheel sizing, screw preload)
    [optimiser]       optax method, learning rate and schedule, iterations, checkpoints
    [pareto]          weight vectors of the vectorised Pareto run

Later files (``--config`` repeated) are overlays: any subset of the model sections, which
override the model config after the first file's own, and of the optimiser's tables, merged key
by key (`atid_jax.config.merge_overlay`), later files winning; ``--set`` applies last.

Every error is a `ConfigError` naming the file, the key, the value and what was expected.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from atid_jax.config import check_field, from_dict, merge_overlay, read_toml
from atid_jax.errors import ConfigError, ConfigWarning
from atid_jax.params import SECTIONS, Params, rule_of
from atid_jax.simulate import EXPLICIT_METHODS

__all__ = [
    "Variable",
    "Flywheel",
    "Preload",
    "ConstraintsSpec",
    "OptimiserSpec",
    "ParetoSpec",
    "Settings",
    "load_settings",
    "CONSTRAINTS",
    "OBJECTIVE_TERMS",
]

# objective term -> (metric normalised, what it measures)
OBJECTIVE_TERMS = {
    "body_acc": "RMS body acceleration / passive-TID reference (ride comfort)",
    "tire_load": "RMS dynamic tyre load / passive-TID reference (road holding)",
    "power": "RMS actuator power / rated motor power (energy)",
}

# constraint name -> (description, statistical: estimated from the random road)
CONSTRAINTS: dict[str, tuple[str, bool]] = {
    "motor_peak_torque": ("peak_sigma x RMS commanded motor torque <= motor peak torque", True),
    "motor_rms_torque": ("RMS delivered motor torque <= rated torque (thermal)", True),
    "motor_speed": ("peak_sigma x RMS motor speed <= rated speed", True),
    "motor_power": ("RMS actuator (mechanical) power <= rated motor power", True),
    "working_space": ("peak_sigma x RMS suspension travel <= working space", True),
    "tire_load": ("peak_sigma x RMS dynamic tyre load <= static tyre load (wheel stays on the road)", True),
    "flywheel_realisable": ("flywheel inertia J_fly = b (P / 2 pi)^2 - J_screw - J_motor >= minimum", False),
    "flywheel_mass": ("flywheel mass <= mass limit (packaging, unsprung mass)", False),
    "preload_friction": ("screw Coulomb torque >= preload-coupled minimum T_c,min(clearance, lead)", False),
    "linear_damping": ("least modal damping ratio of the linear part (ideal inerter, same k, c, b, r) "
                       ">= min_damping_ratio", False),
}

_OPT_KEYS = {
    "base", "model", "engine", "out", "seeds", "first_seed", "validation_seeds",
    "validation_first_seed", "validation_duration_s",
}
_NON_MODEL = {"optimise", "design", "objective", "constraints", "relations", "optimiser", "pareto"}


@dataclasses.dataclass(frozen=True)
class Variable:
    """One design variable: the `Params` leaf `section.field`, its box and its scale."""

    name: str  # "section.field"
    low: float
    high: float
    scale: str  # "log" or "linear"
    init: float  # physical units

    @property
    def section(self) -> str:
        return self.name.split(".")[0]

    @property
    def field(self) -> str:
        return self.name.split(".")[1]

    def to_unit(self, x: float) -> float:
        """Physical value -> normalised coordinate in [0, 1]."""
        if self.scale == "log":
            return math.log(x / self.low) / math.log(self.high / self.low)
        return (x - self.low) / (self.high - self.low)


@dataclasses.dataclass(frozen=True)
class Flywheel:
    """Flywheel sizing: keeping the inertance b at lead P needs J_total = b (P / 2 pi)^2."""

    shape_factor: float  # J = shape_factor * m * R^2 (solid disc 0.5, thin ring 1.0)
    radius_m: float
    min_inertia_kgm2: float
    mass_limit_kg: float
    on_unsprung_mass: bool  # the flywheel turns in the housing on the wheel: its mass is unsprung


@dataclasses.dataclass(frozen=True)
class Preload:
    """Screw-nut preload coupling (more preload: less clearance, more Coulomb torque).

    Preload F needed to reduce the free play eps0 to the clearance eps:
        F(eps) = F_eps ln(eps0 / eps)                     (eps <= eps0; residual play ~ exp(-F / F_eps))
    Preload drag torque (NSK / THK catalogue form):
        T_p = k_p F P / (2 pi),   k_p = k0 / sqrt(tan beta),   tan beta = P / (pi d0)
    Minimum Coulomb torque:  T_c,min(eps, P) = T_c0 + T_p.
    """

    free_play_m: float  # eps0
    play_decay_N: float  # F_eps
    base_friction_Nm: float  # T_c0
    screw_diameter_m: float  # d0
    torque_coefficient: float  # k0


@dataclasses.dataclass(frozen=True)
class ConstraintsSpec:
    method: str  # "augmented_lagrangian"
    enabled: tuple[str, ...]
    peak_sigma: float
    safety_margin: float  # applied to the statistical constraints
    limits: dict  # name -> limit value (physical units)
    penalty: float  # rho of the augmented Lagrangian
    penalty_growth: float
    penalty_max: float


GRADIENT_MODES = ("forward", "reverse")  # how the objective is differentiated (docs/optimisation.md)
# Largest solver rtol at which each gradient mode of an explicit method is within 1 % of central
# differences at every checked design (benchmarks/gradient_check.py: forward through the engine
# 0.8 % at 1e-7; reverse through diffrax 3.6 % at 1e-7 with a saturating motor, 0.3 % at 1e-8).
GRADIENT_RTOL = {"forward": 1e-7, "reverse": 1e-8}


@dataclasses.dataclass(frozen=True)
class OptimiserSpec:
    method: str  # optax optimiser name
    learning_rate: float  # in normalised coordinates (fraction of each box per step)
    beta1: float  # first-moment decay (momentum)
    beta2: float  # second-moment decay
    eps: float  # Adam's epsilon, in units of the normalised gradient: |dL/du| << eps gives no step
    final_learning_rate: float  # exponential decay to this value at the last iteration
    iterations: int
    checkpoint_every: int
    max_refusals: int
    gradient: str = "forward"  # "forward" (jacfwd, diffrax ForwardMode) or "reverse" (value_and_grad)


@dataclasses.dataclass(frozen=True)
class ParetoSpec:
    weights: tuple[tuple[float, ...], ...]  # one weight vector per front point (OBJECTIVE_TERMS order)
    axes: tuple[str, str]  # the two objective terms on the front's axes
    iterations: int


@dataclasses.dataclass(frozen=True)
class Settings:
    path: str  # the first config file (the optimisation settings)
    raw: dict  # the config as read: the first file, its overlays merged in, then --set (the result record)
    params: Params  # base model parameters (paper design + the file's model overrides)
    model: str
    engine: str  # "time" (diffrax Monte-Carlo) or "exact" (linear model, Lyapunov H2)
    out: str
    variables: tuple[Variable, ...]
    weights: tuple[float, ...]  # in OBJECTIVE_TERMS order
    constraints: ConstraintsSpec
    flywheel: Flywheel
    preload: Preload
    optimiser: OptimiserSpec
    pareto: ParetoSpec
    seeds: tuple[int, ...]
    validation_seeds: tuple[int, ...]
    validation_params: Params  # as params, with the validation duration
    overlays: tuple[str, ...] = ()  # the later config files, in order (merged into `raw`)

    @property
    def files(self) -> tuple[str, ...]:
        """Every config file, the first then the overlays."""
        return (self.path, *self.overlays)

    def digest(self) -> str:
        """Hash of everything that determines the optimisation path (checked on --resume): the
        merged config, so a resumed run must have the same overlays (their content) as the first."""
        raw = copy.deepcopy(self.raw)
        raw.get("optimise", {}).pop("out", None)
        text = json.dumps(raw, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


class _Source(str):
    """The config's name in messages (the files joined by " + "), with `origins`: "table.key"
    -> the file that set it, where there are overlays (`merge_overlay`)."""

    origins: dict[str, str]

    def __new__(cls, text: str, origins: dict[str, str] | None = None):
        self = super().__new__(cls, text)
        self.origins = origins or {}
        return self


def _where(src: str, key: str) -> str:
    """The file that set `key` ("table.key"), else `src`."""
    return getattr(src, "origins", {}).get(key, src)


def _fail(src: str, key: str, value: Any, expected: str) -> ConfigError:
    return ConfigError(f"{_where(src, key)}: {key} = {value!r}: expected {expected}")


def _num(src, key, value, low=None, high=None, low_open=False, integer=False) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if integer:
        ok = ok and isinstance(value, int)
    if ok:
        v = float(value)
        ok = math.isfinite(v)
        if ok and low is not None:
            ok = v > low if low_open else v >= low
        if ok and high is not None:
            ok = v <= high
    if not ok:
        parts = ["an integer" if integer else "a finite number"]
        if low is not None:
            parts.append(("> " if low_open else ">= ") + f"{low:g}")
        if high is not None:
            parts.append(f"<= {high:g}")
        raise _fail(src, key, value, " ".join(parts))
    return int(value) if integer else float(value)


def _table(src, raw, key) -> dict:
    t = raw.get(key, {})
    if not isinstance(t, dict):
        raise _fail(src, f"[{key}]", t, "a table")
    return t


def _keys(src, table: dict, where: str, allowed) -> None:
    for k in table:
        if k not in allowed:
            raise ConfigError(
                f"{_where(src, f'{where}.{k}')}: unknown key {where}.{k}; expected one of "
                f"{', '.join(sorted(allowed))}"
            )


def _check_sections(src: str, raw: dict) -> None:
    """Every table of `raw` is a model section or one of the optimiser's, and is a table."""
    for sec, table in raw.items():
        if sec not in SECTIONS and sec not in _NON_MODEL:
            raise ConfigError(
                f"{src}: unknown section [{sec}]; expected a model section "
                f"({', '.join(SECTIONS)}) or one of {', '.join(sorted(_NON_MODEL))}"
            )
        if not isinstance(table, dict):
            raise _fail(src, f"[{sec}]", table, "a table")


def _merge_model(src: str, base: dict, raw: dict) -> dict:
    """The base model config with the model sections of `raw` merged in key by key."""
    _check_sections(src, raw)
    model = {sec: table for sec, table in raw.items() if sec not in _NON_MODEL}
    return merge_overlay(base, model, src)[0]


def _variables(src: str, raw: dict, params: Params, model: str) -> tuple[Variable, ...]:
    table = _table(src, raw, "design")
    out = []
    for name, spec in table.items():
        where = f"design.{name}"
        if not isinstance(spec, dict):
            raise _fail(src, where, spec, "a table { low, high, scale, init, enabled }")
        _keys(src, spec, where, {"low", "high", "scale", "init", "enabled"})
        at = _where(src, where)  # the file that set this variable
        enabled = spec.get("enabled", True)
        if not isinstance(enabled, bool):
            raise _fail(src, where + ".enabled", enabled, "true or false")
        if name.count(".") != 1:
            raise ConfigError(
                f"{at}: [design] key {name!r}: expected \"section.field\", e.g. \"screw.lead_m\""
            )
        sec, fld = check_field(*name.split("."), f"{at}: [design] {name!r}")
        rule = rule_of(sec, fld)
        if _is_static(sec, fld):
            raise ConfigError(f"{at}: [design] {name!r} is not a numeric (differentiable) parameter")
        if not enabled:
            continue
        if name.startswith("gear.") and model != "pf":
            raise ConfigError(
                f"{at}: design variable {name!r} has no effect in model {model!r} (only the planetary "
                f"flywheel 'pf' has a gear); set enabled = false or optimise.model = \"pf\""
            )
        if sec in ("screw",) and model == "linear" and fld != "lead_m":
            raise ConfigError(f"{at}: design variable {name!r} has no effect in the linear model")
        scale = spec.get("scale", "log")
        if scale not in ("log", "linear"):
            raise _fail(src, where + ".scale", scale, "'log' or 'linear'")
        log = scale == "log"
        low = _num(src, where + ".low", spec.get("low"), 0.0 if log else None, low_open=log)
        high = _num(src, where + ".high", spec.get("high"))
        if not high > low:
            raise _fail(src, where + ".high", high, f"> low = {low:g}")
        if rule.low is not None and low < rule.low:
            raise _fail(src, where + ".low", low, f"a value allowed for {name} ({rule.expected()})")
        init = spec.get("init", float(getattr(getattr(params, sec), fld)))
        init = _num(src, where + ".init", init)
        if not low <= init <= high:
            raise _fail(src, where + ".init", init, f"inside [low, high] = [{low:g}, {high:g}]")
        out.append(Variable(name, low, high, scale, init))
    if not out:
        raise ConfigError(f"{src}: [design] enables no variable")
    return tuple(out)


def _is_static(sec: str, fld: str) -> bool:
    """True for a field that is not a differentiable pytree leaf (static, or not a float)."""
    f = {f.name: f for f in dataclasses.fields(SECTIONS[sec])}[fld]
    return bool(f.metadata.get("static", False)) or f.metadata["rule"].kind != "float"


def _seeds(src, key, n, first) -> tuple[int, ...]:
    n = _num(src, f"optimise.{key}", n, 1, integer=True)
    first = _num(src, f"optimise.{key.replace('seeds', 'first_seed')}", first, 0, integer=True)
    return tuple(range(first, first + n))


def _read_overlaid(paths: list[Path]) -> tuple[dict, dict[str, str]]:
    """The first file with each later one merged in (`merge_overlay`), and, where there are
    overlays, the origins of every key (the first file's keys included)."""
    raw = read_toml(paths[0])
    if len(paths) == 1:
        return raw, {}
    _check_sections(str(paths[0]), raw)
    raw, origins = merge_overlay({}, raw, str(paths[0]))
    for overlay_path in paths[1:]:
        overlay, src = read_toml(overlay_path), str(overlay_path)
        _check_sections(src, overlay)
        for sec, table in overlay.items():
            if sec in SECTIONS:  # the optimiser's tables are checked key by key below (`_keys`)
                for name in table:
                    check_field(sec, name, src)
        raw, origins = merge_overlay(raw, overlay, src, origins)
    return raw, origins


def load_settings(path: str | Path | Sequence[str | Path], overrides: dict | None = None) -> Settings:
    """Read and validate an optimisation config: one file, or the settings file then overlays
    (later files winning key by key). `overrides`: {"table.key": value} (tests, CLI), applied last."""
    paths = [Path(path)] if isinstance(path, (str, Path)) else [Path(p) for p in path]
    if not paths:
        raise ConfigError("no optimisation config given")
    path = paths[0]
    raw, origins = _read_overlaid(paths)
    for key, value in (overrides or {}).items():
        parts = key.split(".")
        t = raw
        for p_ in parts[:-1]:
            t = t.setdefault(p_, {})
        t[parts[-1]] = value
        for k in [k for k in origins if k == key or k.startswith(key + ".")]:
            del origins[k]  # set by --set: messages name the config (as without overlays)
    src = _Source(" + ".join(str(p) for p in paths), origins)
    opt = _table(src, raw, "optimise")
    _keys(src, opt, "optimise", _OPT_KEYS)
    base_name = opt.get("base", "paper.toml")
    base_dir = Path(origins.get("optimise.base", path)).parent  # relative to the file that names it
    base_path = (base_dir / base_name) if not Path(base_name).is_absolute() else Path(base_name)
    base = read_toml(base_path)
    merged = _merge_model(src, base, raw)
    params = from_dict(merged, source=f"{src} (over {base_path})", origins=origins)

    model = opt.get("model", "sf")
    if model not in ("linear", "sf", "pf"):
        raise _fail(src, "optimise.model", model, "'linear', 'sf' or 'pf'")
    engine = opt.get("engine", "exact" if model == "linear" else "time")
    if engine not in ("time", "exact"):
        raise _fail(src, "optimise.engine", engine, "'time' or 'exact'")
    if engine == "exact" and model != "linear":
        raise ConfigError(f"{src}: optimise.engine = 'exact' needs optimise.model = 'linear' (got {model!r})")
    out = opt.get("out", "runs/" + path.stem)
    if not isinstance(out, str) or not out:
        raise _fail(src, "optimise.out", out, "a folder path")

    seeds = _seeds(src, "seeds", opt.get("seeds", params.solver.seeds),
                   opt.get("first_seed", params.solver.first_seed))
    vseeds = _seeds(src, "validation_seeds", opt.get("validation_seeds", len(seeds)),
                    opt.get("validation_first_seed", 1_000_000))
    if set(seeds) & set(vseeds):
        raise ConfigError(
            f"{src}: the validation seeds {vseeds[0]}..{vseeds[-1]} overlap the optimisation seeds "
            f"{seeds[0]}..{seeds[-1]}: validation must use roads never seen by the optimiser"
        )
    vdur = opt.get("validation_duration_s", params.solver.duration_s)
    vdur = _num(src, "optimise.validation_duration_s", vdur, params.solver.transient_s, low_open=True)
    vmerged = copy.deepcopy(merged)
    vmerged["solver"]["duration_s"] = vdur
    vparams = from_dict(vmerged, source=f"{src} (validation)", origins=origins)

    if engine == "time" and params.solver.method in EXPLICIT_METHODS and params.model.stiff_modes == "resolved":
        warnings.warn(ConfigWarning(
            f"{src}: solver.method = {params.solver.method!r} is explicit with model.stiff_modes = "
            "'resolved': its gradients are exact for the discrete solve only while its steps are set by "
            "accuracy; on the stability limit of the resolved contact/mesh modes the frozen-step tangent "
            "grows without bound (benchmarks/gradient_check.py); use model.stiff_modes = 'reduced' (the "
            "default) or an implicit method such as 'kvaerno5'"
        ), stacklevel=2)

    variables = _variables(src, raw, params, model)

    obj = _table(src, raw, "objective")
    _keys(src, obj, "objective", set(OBJECTIVE_TERMS))
    weights = tuple(_num(src, f"objective.{k}", obj.get(k, 0.0), 0.0) for k in OBJECTIVE_TERMS)
    if sum(weights) <= 0:
        raise ConfigError(f"{src}: [objective] weights are all zero; give at least one positive weight")

    constraints = _constraints(src, raw, params)
    rel = _table(src, raw, "relations")
    _keys(src, rel, "relations", {"flywheel", "preload"})
    flywheel = _flywheel(src, _table(src, rel, "flywheel"))
    preload = _preload(src, _table(src, rel, "preload"))
    optimiser = _optimiser(src, _table(src, raw, "optimiser"))
    if engine == "time" and optimiser.gradient == "forward" and params.solver.method not in EXPLICIT_METHODS:
        # the lockstep engine's implicit step solves its stages with a custom-VJP root finder,
        # which has no forward-mode derivative
        raise ConfigError(
            f"{src}: optimiser.gradient = 'forward' needs an explicit solver.method (one of "
            f"{', '.join(repr(m) for m in EXPLICIT_METHODS)}), got {params.solver.method!r}; for an implicit "
            "method set optimiser.gradient = 'reverse'"
        )
    limit = GRADIENT_RTOL[optimiser.gradient]
    if engine == "time" and params.solver.method in EXPLICIT_METHODS and params.solver.rtol > limit:
        warnings.warn(ConfigWarning(
            f"{src}: solver.rtol = {params.solver.rtol:g} with optimiser.gradient = {optimiser.gradient!r}: "
            f"the tangent of an explicit solve is not error-controlled, and this mode's gradients are "
            f"within 1 % of central differences only at rtol <= {limit:g} (benchmarks/gradient_check.py)"
        ), stacklevel=2)
    pareto = _pareto(src, _table(src, raw, "pareto"), optimiser)
    return Settings(
        str(path), raw, params, model, engine, out, variables, weights, constraints, flywheel, preload,
        optimiser, pareto, seeds, vseeds, vparams, tuple(str(p) for p in paths[1:]),
    )


def _constraints(src, raw, params: Params) -> ConstraintsSpec:
    t = _table(src, raw, "constraints")
    _keys(src, t, "constraints", {"method", "enabled", "peak_sigma", "safety_margin", "limits", "penalty",
                                  "penalty_growth", "penalty_max"})
    method = t.get("method", "augmented_lagrangian")
    if method != "augmented_lagrangian":
        raise _fail(src, "constraints.method", method, "'augmented_lagrangian'")
    enabled = t.get("enabled", list(CONSTRAINTS))
    if not isinstance(enabled, list) or any(e not in CONSTRAINTS for e in enabled):
        raise _fail(src, "constraints.enabled", enabled, "a list of: " + ", ".join(CONSTRAINTS))
    limits_raw = t.get("limits", {})
    m = params.motor
    defaults = {
        "motor_peak_torque_Nm": float(m.peak_torque_Nm),
        "motor_rms_torque_Nm": float(m.rated_torque_Nm),
        "motor_speed_rad_s": float(m.rated_speed_rpm) * 2 * math.pi / 60,
        "motor_power_W": 400.0,
        "working_space_m": 0.05,
        "min_damping_ratio": 0.1,
    }
    _keys(src, limits_raw, "constraints.limits", set(defaults))
    limits = {k: _num(src, f"constraints.limits.{k}", limits_raw.get(k, v), 0.0, low_open=True)
              for k, v in defaults.items()}
    return ConstraintsSpec(
        method,
        tuple(dict.fromkeys(enabled)),
        _num(src, "constraints.peak_sigma", t.get("peak_sigma", 3.0), 0.0, low_open=True),
        _num(src, "constraints.safety_margin", t.get("safety_margin", 0.05), 0.0, 0.5),
        limits,
        _num(src, "constraints.penalty", t.get("penalty", 20.0), 0.0, low_open=True),
        _num(src, "constraints.penalty_growth", t.get("penalty_growth", 1.0), 1.0),
        _num(src, "constraints.penalty_max", t.get("penalty_max", 1e4), 0.0, low_open=True),
    )


def _flywheel(src, t) -> Flywheel:
    _keys(src, t, "relations.flywheel",
          {"shape_factor", "radius_m", "min_inertia_kgm2", "mass_limit_kg", "on_unsprung_mass"})
    on = t.get("on_unsprung_mass", True)
    if not isinstance(on, bool):
        raise _fail(src, "relations.flywheel.on_unsprung_mass", on, "true or false")
    return Flywheel(
        _num(src, "relations.flywheel.shape_factor", t.get("shape_factor", 0.5), 0.0, 1.0, low_open=True),
        _num(src, "relations.flywheel.radius_m", t.get("radius_m", 0.04), 0.0, low_open=True),
        _num(src, "relations.flywheel.min_inertia_kgm2", t.get("min_inertia_kgm2", 1e-5), 0.0),
        _num(src, "relations.flywheel.mass_limit_kg", t.get("mass_limit_kg", 2.5), 0.0, low_open=True),
        on,
    )


def _preload(src, t) -> Preload:
    w = "relations.preload"
    _keys(src, t, w, {"free_play_m", "play_decay_N", "base_friction_Nm", "screw_diameter_m",
                      "torque_coefficient"})
    return Preload(
        _num(src, w + ".free_play_m", t.get("free_play_m", 2e-5), 0.0, low_open=True),
        _num(src, w + ".play_decay_N", t.get("play_decay_N", 150.0), 0.0, low_open=True),
        _num(src, w + ".base_friction_Nm", t.get("base_friction_Nm", 0.05), 0.0),
        _num(src, w + ".screw_diameter_m", t.get("screw_diameter_m", 0.016), 0.0, low_open=True),
        _num(src, w + ".torque_coefficient", t.get("torque_coefficient", 0.05), 0.0),
    )


def _optimiser(src, t) -> OptimiserSpec:
    w = "optimiser"
    _keys(src, t, w, {"method", "learning_rate", "final_learning_rate", "iterations", "checkpoint_every",
                      "max_refusals", "beta1", "beta2", "eps", "gradient"})
    method = t.get("method", "adam")
    if method not in ("adam", "adabelief", "sgd"):
        raise _fail(src, w + ".method", method, "'adam', 'adabelief' or 'sgd'")
    gradient = t.get("gradient", "forward")  # measured 3.3x faster per iteration (docs/optimisation.md)
    if gradient not in GRADIENT_MODES:
        raise _fail(src, w + ".gradient", gradient, " or ".join(repr(g) for g in GRADIENT_MODES))
    lr = _num(src, w + ".learning_rate", t.get("learning_rate", 0.05), 0.0, 1.0, low_open=True)
    return OptimiserSpec(
        method,
        lr,
        _num(src, w + ".beta1", t.get("beta1", 0.5), 0.0, 0.999),
        _num(src, w + ".beta2", t.get("beta2", 0.8), 0.0, 0.9999),
        _num(src, w + ".eps", t.get("eps", 1e-3), 0.0, low_open=True),
        _num(src, w + ".final_learning_rate", t.get("final_learning_rate", lr), 0.0, lr, low_open=True),
        _num(src, w + ".iterations", t.get("iterations", 30), 1, integer=True),
        _num(src, w + ".checkpoint_every", t.get("checkpoint_every", 2), 1, integer=True),
        _num(src, w + ".max_refusals", t.get("max_refusals", 5), 0, integer=True),
        gradient,
    )


def _pareto(src, t, opt: OptimiserSpec) -> ParetoSpec:
    w = "pareto"
    _keys(src, t, w, {"weights", "axes", "iterations"})
    weights = t.get("weights", [[1.0, 0.0, 0.0], [0.75, 0.25, 0.0], [0.5, 0.5, 0.0], [0.25, 0.75, 0.0],
                                [0.0, 1.0, 0.0]])
    n = len(OBJECTIVE_TERMS)
    ok = isinstance(weights, list) and len(weights) >= 2 and all(
        isinstance(v, list) and len(v) == n and all(isinstance(x, (int, float)) and x >= 0 for x in v)
        and sum(v) > 0 for v in weights
    )
    if not ok:
        raise _fail(src, w + ".weights", weights,
                    f"a list of >= 2 weight vectors of {n} non-negative numbers "
                    f"({', '.join(OBJECTIVE_TERMS)})")
    axes = t.get("axes", ["body_acc", "tire_load"])
    if not (isinstance(axes, list) and len(axes) == 2 and all(a in OBJECTIVE_TERMS for a in axes)):
        raise _fail(src, w + ".axes", axes, "two of " + ", ".join(OBJECTIVE_TERMS))
    its = _num(src, w + ".iterations", t.get("iterations", opt.iterations), 1, integer=True)
    return ParetoSpec(tuple(tuple(float(x) for x in v) for v in weights), (axes[0], axes[1]), its)
