"""Arguments and helpers shared by the subcommands."""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

from ..config import default_config_path, load_config
from ..errors import ConfigError
from ..params import Params
from ..suspension import MODELS


def add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default=None, help="TOML config (default: configs/paper.toml)")
    p.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="SECTION.NAME=VALUE",
        help="override one config value, e.g. --set screw.lead_m=0.012 (repeatable)",
    )


def add_run_args(p: argparse.ArgumentParser, models=MODELS) -> None:
    p.add_argument("--model", default="linear", choices=models, help="actuator model (default: linear)")
    p.add_argument("--r", type=float, default=None, help="compensation coefficient r, kg (control.r_kg)")
    p.add_argument("--seeds", type=int, default=None, help="number of road seeds (solver.seeds)")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds per seed (solver.duration_s)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of a table")


def positive_int(name: str, value) -> int:
    if value is None:
        return None
    if value < 1:
        raise ConfigError(f"{name} = {value}: expected an integer >= 1")
    return value


def params_from_args(args: argparse.Namespace) -> Params:
    """Config file + --set + the dedicated flags (flags win), validated."""
    overrides = list(args.overrides)
    if getattr(args, "r", None) is not None:
        overrides.append(f"control.r_kg={args.r!r}")
    if getattr(args, "seeds", None) is not None:
        positive_int("--seeds", args.seeds)
        overrides.append(f"solver.seeds={args.seeds}")
    if getattr(args, "duration", None) is not None:
        if not (math.isfinite(args.duration) and args.duration > 0):
            raise ConfigError(f"--duration = {args.duration}: expected a positive number of seconds")
        overrides.append(f"solver.duration_s={args.duration!r}")
    path = args.config if args.config is not None else default_config_path()
    return load_config(path, overrides)


def write_json_atomic(path: str | Path, obj: Any) -> None:
    """Write JSON to `path` atomically (temp file in the same folder, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(obj, fh, indent=2, sort_keys=False)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def format_table(rows: list[tuple[str, ...]], header: tuple[str, ...]) -> str:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    line = lambda r: "  ".join(str(c).ljust(w) for c, w in zip(r, widths, strict=True))
    return "\n".join([line(header), line(tuple("-" * w for w in widths)), *map(line, rows)])
