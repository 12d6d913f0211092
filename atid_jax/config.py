"""Load and validate configs: TOML file + ``--set section.name=value`` overrides -> `Params`.

Every check reads its rule from the field metadata in `atid_jax.params`; an invalid value raises
`ConfigError` naming the file, the field, the value and what was expected.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from .errors import ConfigError
from .params import SECTIONS, Params, Rule, field_names, rule_of

__all__ = ["load_config", "parse_override", "from_dict", "default_config_path", "read_toml"]

_REPO_CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def default_config_path(name: str = "paper.toml") -> Path:
    """``configs/NAME`` in the working directory if present, else beside the package."""
    local = Path("configs") / name
    return local if local.exists() else _REPO_CONFIGS / name


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file, turning every failure into a `ConfigError` naming the file."""
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"config file not found: {path}")
    if path.is_dir():
        raise ConfigError(f"config path is a folder, expected a TOML file: {path}")
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot be read: {exc}") from None


def _check(where: str, rule: Rule, value: Any) -> Any:
    """Validate one value against its rule; return it in canonical Python type."""

    def fail() -> ConfigError:
        return ConfigError(f"{where} = {value!r}: expected {rule.expected()}")

    def number(v: Any) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise fail()
        v = float(v)
        if not math.isfinite(v):
            raise fail()
        if rule.low is not None and (v < rule.low or (rule.low_open and v == rule.low)):
            raise fail()
        if rule.high is not None and (v > rule.high or (rule.high_open and v == rule.high)):
            raise fail()
        return v

    if rule.kind == "float":
        return number(value)
    if rule.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise fail()
        number(value)
        return int(value)
    if rule.kind == "bool":
        if not isinstance(value, bool):
            raise fail()
        return value
    if rule.kind == "str":
        if not isinstance(value, str) or value not in rule.choices:
            raise fail()
        return value
    if rule.kind == "float_list":
        if not isinstance(value, list):
            raise fail()
        return tuple(number(v) for v in value)
    raise AssertionError(rule.kind)


def from_dict(raw: Mapping[str, Any], source: str = "config") -> Params:
    """Build `Params` from a nested mapping, rejecting unknown, missing and invalid values."""
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{source}: expected a table of sections")
    for sec in raw:
        if sec not in SECTIONS:
            raise ConfigError(
                f"{source}: unknown section [{sec}]; expected one of {', '.join(SECTIONS)}"
            )
    sections = {}
    for sec, cls in SECTIONS.items():
        table = raw.get(sec)
        if table is None:
            raise ConfigError(f"{source}: missing section [{sec}]")
        if not isinstance(table, Mapping):
            raise ConfigError(f"{source}: [{sec}] must be a table, got {table!r}")
        names = field_names(sec)
        for key in table:
            if key not in names:
                raise ConfigError(
                    f"{source}: unknown key {sec}.{key}; expected one of {', '.join(names)}"
                )
        values = {}
        for name in names:
            if name not in table:
                raise ConfigError(f"{source}: missing key {sec}.{name}")
            values[name] = _check(f"{source}: {sec}.{name}", rule_of(sec, name), table[name])
        sections[sec] = cls(**values)
    params = Params(**sections)
    _check_consistency(params, source)
    return params


def _check_consistency(p: Params, source: str) -> None:
    """Relations between fields that single-field rules cannot express."""
    g = p.gear
    if g.planet_teeth >= g.ring_teeth:
        raise ConfigError(
            f"{source}: gear.planet_teeth = {g.planet_teeth}: expected fewer than "
            f"gear.ring_teeth = {g.ring_teeth}"
        )
    if g.planet_backlash_m and len(g.planet_backlash_m) != g.planet_count:
        raise ConfigError(
            f"{source}: gear.planet_backlash_m has {len(g.planet_backlash_m)} values: expected "
            f"one per planet (gear.planet_count = {g.planet_count}) or an empty list"
        )
    s = p.solver
    if s.transient_s >= s.duration_s:
        raise ConfigError(
            f"{source}: solver.transient_s = {s.transient_s!r}: expected less than "
            f"solver.duration_s = {s.duration_s!r}"
        )
    if p.motor.peak_torque_Nm < p.motor.rated_torque_Nm:
        raise ConfigError(
            f"{source}: motor.peak_torque_Nm = {p.motor.peak_torque_Nm!r}: expected at least "
            f"motor.rated_torque_Nm = {p.motor.rated_torque_Nm!r}"
        )
    if s.save_rate_hz * p.road.sample_interval_s > 1.0 + 1e-12:
        raise ConfigError(
            f"{source}: solver.save_rate_hz = {s.save_rate_hz!r}: expected at most the road "
            f"sample rate 1 / road.sample_interval_s = {1.0 / p.road.sample_interval_s:g} Hz"
        )


def parse_override(text: str) -> tuple[str, str, Any]:
    """``"section.name=value"`` -> (section, name, value); the value is parsed as TOML."""
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected section.name=value")
    key, _, raw = text.partition("=")
    key = key.strip()
    if key.count(".") != 1:
        raise ConfigError(f"--set {text!r}: expected section.name=value, e.g. screw.lead_m=0.01")
    sec, name = key.split(".")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw  # a bare word: let the field's rule judge it (e.g. iso_class=C)
    return sec, name, value


def load_config(
    path: str | Path | None = None, overrides: Iterable[str] = ()
) -> Params:
    """Read a TOML config, apply ``--set`` overrides, validate, and return `Params`."""
    path = Path(path) if path is not None else default_config_path()
    raw = read_toml(path)
    for text in overrides:
        sec, name, value = parse_override(text)
        if sec not in SECTIONS:
            raise ConfigError(
                f"--set {text!r}: unknown section {sec!r}; expected one of {', '.join(SECTIONS)}"
            )
        if name not in field_names(sec):
            raise ConfigError(
                f"--set {text!r}: unknown key {sec}.{name}; "
                f"expected one of {', '.join(field_names(sec))}"
            )
        raw.setdefault(sec, {})[name] = value
    return from_dict(raw, source=str(path))
