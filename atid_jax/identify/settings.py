"""Settings of the identification loop (``configs/identify.toml``), checked on load.

Every setting has a default here; a TOML file may override any of them. A bad file, an unknown
key or an out-of-range value raises `ConfigError` naming the file, the key and what was expected.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

from ..config import read_toml
from ..errors import ConfigError

__all__ = ["Settings", "load_settings", "default_settings_path"]

_REPO_CONFIGS = Path(__file__).resolve().parents[2] / "configs"

ALL_EFFECTS = (
    "offset",
    "asymmetric_friction",
    "stribeck_friction",
    "load_dependent_friction",
    "position_periodic",
    "quadratic_damping",
    "series_compliance",
    "motor_lag",
    "temperature_drift",
    "dahl_friction",
    "friction_backlash",
)
# searched unless [search] candidates says otherwise: every effect but the two with a state along
# the record (pre-sliding, backlash), which are opt-in: a scan along every record each, the
# slowest candidates (docs/identification.md)
DEFAULT_CANDIDATES = tuple(e for e in ALL_EFFECTS if e not in ("dahl_friction", "friction_backlash"))


@dataclasses.dataclass(frozen=True)
class Settings:
    """All knobs of the loop (units in the names; see configs/identify.toml for the rationale)."""

    # [preprocess]
    cutoff_Hz: float = 50.0
    filter_order: int = 4
    trim_s: float = 0.2
    friction_width_fraction: float = 0.02
    # [search]
    candidates: tuple[str, ...] = DEFAULT_CANDIDATES
    max_effects: int = 4
    min_share: float = 0.05
    bic_threshold: float = 10.0
    noise_floor_factor: float = 1.15
    flexible_fallback: bool = True
    max_steps: int = 200
    # [road_impact]: the quarter car with the declared vs the calibrated actuator (sf, pf)
    road_impact: bool = True
    road_impact_seeds: int = 8
    road_impact_duration_s: float = 10.0
    # [fullband]: refine the final model with the bench simulator (sf, pf; identify/fullband.py)
    fullband_refine: bool = True


_SECTIONS = {
    "preprocess": ("cutoff_Hz", "filter_order", "trim_s", "friction_width_fraction"),
    "search": (
        "candidates",
        "max_effects",
        "min_share",
        "bic_threshold",
        "noise_floor_factor",
        "flexible_fallback",
        "max_steps",
    ),
    "road_impact": ("road_impact", "road_impact_seeds", "road_impact_duration_s"),
    "fullband": ("fullband_refine",),
}

# (kind, low, high) per key; bounds inclusive unless noted in `_OPEN`
_RULES: dict[str, tuple[str, float | None, float | None]] = {
    "cutoff_Hz": ("float", 0.0, None),
    "filter_order": ("int", 1, 8),
    "trim_s": ("float", 0.0, None),
    "friction_width_fraction": ("float", 0.0, 1.0),
    "candidates": ("names", None, None),
    "max_effects": ("int", 0, len(ALL_EFFECTS)),
    "min_share": ("float", 0.0, 1.0),
    "bic_threshold": ("float", 0.0, None),
    "noise_floor_factor": ("float", 1.0, None),
    "flexible_fallback": ("bool", None, None),
    "max_steps": ("int", 1, 100000),
    "road_impact": ("bool", None, None),
    "road_impact_seeds": ("int", 2, 10000),
    "road_impact_duration_s": ("float", 3.0, 3600.0),
    "fullband_refine": ("bool", None, None),
}
# cutoff_Hz = 0: the band is chosen from the data (identify/band.py)
_OPEN = {"friction_width_fraction"}


def default_settings_path() -> Path:
    """``configs/identify.toml`` in the working directory if present, else beside the package."""
    local = Path("configs") / "identify.toml"
    return local if local.exists() else _REPO_CONFIGS / "identify.toml"


def _check(where: str, key: str, value: Any) -> Any:
    kind, low, high = _RULES[key]
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: {key} = {value!r}: expected true or false")
        return value
    if kind == "names":
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"{where}: {key} = {value!r}: expected a list of effect names")
        for v in value:
            if v not in ALL_EFFECTS:
                raise ConfigError(
                    f"{where}: {key}: unknown effect {v!r}; expected names from {', '.join(ALL_EFFECTS)}"
                )
        return tuple(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: {key} = {value!r}: expected a number")
    if kind == "int" and not isinstance(value, int):
        raise ConfigError(f"{where}: {key} = {value!r}: expected an integer")
    v = float(value)
    open_ = key in _OPEN
    bad = not math.isfinite(v)
    if low is not None and (v < low or (open_ and v == low)):
        bad = True
    if high is not None and (v > high or (open_ and v == high)):
        bad = True
    if bad:
        rng = []
        if low is not None:
            rng.append(("> " if open_ else ">= ") + f"{low:g}")
        if high is not None:
            rng.append(("< " if open_ else "<= ") + f"{high:g}")
        raise ConfigError(f"{where}: {key} = {value!r}: expected a finite number {' and '.join(rng)}")
    return int(value) if kind == "int" else v


def load_settings(path: str | Path | None = None) -> Settings:
    """Read `path` (default: `default_settings_path()`, silently the defaults when absent)."""
    if path is None:
        path = default_settings_path()
        if not Path(path).exists():
            return Settings()
    raw = read_toml(path)
    values: dict[str, Any] = {}
    for sec, table in raw.items():
        if sec not in _SECTIONS:
            raise ConfigError(f"{path}: unknown section [{sec}]; expected one of {', '.join(_SECTIONS)}")
        if not isinstance(table, dict):
            raise ConfigError(f"{path}: [{sec}] must be a table")
        for key, value in table.items():
            if key not in _SECTIONS[sec]:
                raise ConfigError(
                    f"{path}: unknown key {sec}.{key}; expected one of {', '.join(_SECTIONS[sec])}"
                )
            values[key] = _check(f"{path}", f"{key}", value)
    return Settings(**values)
