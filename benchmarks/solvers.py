"""Solver choice, justified by measurement (docs/solver.md).

For the sf and pf models at the config's r (300 kg), a few road seeds x a few seconds, every
candidate diffrax solver at rtol 1e-4 / atol 1e-6 and rtol 1e-6 / atol 1e-8 is compared with a
tight reference (dopri8, rtol 1e-10, atol 1e-12) on

  * accuracy: relative error of every reported metric (atid_jax.metrics.METRICS) per seed,
    the max over seeds; and the RMS waveform error of the body acceleration;
  * cost: steps per seed (diffrax num_steps: accepted + rejected), compile time, and the wall
    time of the compiled Monte-Carlo call (median of --repeats after one warm call).

The reference's own error is estimated by a second reference at rtol 1e-9 / atol 1e-11.
Variants that the config cannot express yet (per-component atol, PI step-size coefficients)
are run by replacing `atid_jax.simulate.make_solver` while one program is traced (nothing is
changed on disk).

KenCarp4 (IMEX) is not run: it needs the vector field split into a stiff (implicit) and a
non-stiff (explicit) term (a MultiTerm), which `atid_jax.simulate.solve` does not build.

    python benchmarks/solvers.py                 # full table, writes benchmarks/solvers.json
    python benchmarks/solvers.py --quick         # 1 seed x 2 s, 1 repeat (smoke test)
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import diffrax as dfx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _util import HERE, compile_monte_carlo, fmt_table, median_time, timed, write_json  # noqa: E402

import atid_jax  # noqa: E402,F401  (float64 on)
from atid_jax import simulate  # noqa: E402
from atid_jax.config import load_config  # noqa: E402
from atid_jax.errors import SolverError  # noqa: E402
from atid_jax.metrics import METRICS, per_seed_metrics  # noqa: E402
from atid_jax.suspension import evaluate, initial_state  # noqa: E402

RMS_KEYS = ("rms_body_acc_m_s2", "rms_tire_load_N", "rms_suspension_travel_m", "rms_power_W")
PEAK_KEYS = tuple(k for k in METRICS if k.startswith("peak_"))

REFERENCE = ("dopri8", 1e-10, 1e-12)
REFERENCE_CHECK = ("dopri8", 1e-9, 1e-11)
TOLERANCES = ((1e-4, 1e-6), (1e-6, 1e-8))
METHODS = ("tsit5", "dopri5", "kvaerno3", "kvaerno5")


def params_for(args, method: str, rtol: float, atol: float):
    ov = [
        f'solver.method="{method}"',
        f"solver.rtol={rtol!r}",
        f"solver.atol={atol!r}",
        f"solver.duration_s={args.duration!r}",
        f"solver.transient_s={args.transient!r}",
        f"solver.max_steps={args.max_steps}",
    ] + list(args.set)
    return load_config(args.config, ov)


@contextlib.contextmanager
def patched_controller(atol_vector=None, pcoeff=0.0, icoeff=1.0):
    """Trace-time replacement of simulate.make_solver's controller (per-component atol, PI)."""
    orig = simulate.make_solver

    def make_solver(s):
        solver, _ = orig(s)
        atol = s.atol if atol_vector is None else jnp.asarray(atol_vector)
        return solver, dfx.PIDController(rtol=s.rtol, atol=atol, pcoeff=pcoeff, icoeff=icoeff)

    simulate.make_solver = make_solver
    try:
        yield
    finally:
        simulate.make_solver = orig


def compile_call(model, p, seeds, patch=None):
    """(compile seconds, zero-argument call returning a simulate.Run)."""
    if patch is None:
        return compile_monte_carlo(model, p, seeds)

    def body(p, sd):  # the body of simulate.monte_carlo, parameters traced as there
        roads = simulate.roads_for_seeds(p, sd)
        return jax.vmap(lambda r: simulate.solve(model, p, r))(roads)

    with patch:
        dt, compiled = timed(lambda: jax.jit(body).lower(p, seeds).compile())
    return dt, lambda: compiled(p, seeds)


def state_scales(model, p, seeds) -> np.ndarray:
    """RMS of each state component over a solve (for the per-component atol variant)."""
    s = p.solver
    solver, controller = simulate.make_solver(s)
    ts = jnp.asarray(simulate.save_times(s))

    def one(road):
        sol = dfx.diffeqsolve(
            dfx.ODETerm(lambda t, y, a: evaluate(model, t, y, p, road)[0]), solver, 0.0, s.duration_s,
            1e-4, initial_state(model, p), saveat=dfx.SaveAt(ts=ts), stepsize_controller=controller,
            max_steps=s.max_steps, throw=False,
        )
        return sol.ys

    ys = jax.jit(jax.vmap(one))(simulate.roads_for_seeds(p, seeds))
    return np.sqrt(np.mean(np.asarray(ys) ** 2, axis=(0, 1)))


def measure(model, p, seeds, repeats, patch=None, slow_s=math.inf):
    """Compile, one warm call, then the median of `repeats` calls (only the warm call when it
    took more than `slow_s` CPU seconds: the slow implicit cases would otherwise dominate)."""
    compile_s, call = compile_call(model, p, seeds, patch)
    warm = median_time(call, repeats=1)
    if warm["cpu_median_s"] > slow_s:
        t = warm
        t["note"] = f"warm call only (> {slow_s:g} CPU s)"
    else:
        t = median_time(call, repeats=repeats)
    run = t.pop("result")
    row = {"compile_s": compile_s, "wall_median_s": t["median_s"], "wall_times_s": t["times_s"],
           "cpu_median_s": t["cpu_median_s"], "cpu_times_s": t["cpu_times_s"],
           "warm_wall_s": warm["median_s"], "load_avg_1min": os.getloadavg()[0]}
    if "note" in t:
        row["note"] = t["note"]
    try:
        simulate.check(run, model, p)
        row["ok"] = True
    except SolverError as exc:
        row["ok"] = False
        row["error"] = str(exc)
    steps = np.asarray(run.num_steps)
    row["steps_per_seed"] = float(steps.mean())
    row["steps_max"] = int(steps.max())
    row["steps_per_sim_s"] = float(steps.mean()) / p.solver.duration_s
    metrics = {k: np.asarray(v) for k, v in per_seed_metrics(run.channels).items()}
    return row, metrics, np.asarray(run.channels["body_acc_m_s2"])


def errors(metrics, acc, ref_metrics, ref_acc) -> dict:
    out = {}
    rel = {k: np.abs(metrics[k] / ref_metrics[k] - 1.0) for k in METRICS}
    for k in METRICS:
        out[f"err_{k}"] = float(np.max(rel[k]))
    out["err_rms_max"] = float(max(np.max(rel[k]) for k in RMS_KEYS))
    out["err_peak_max"] = float(max(np.max(rel[k]) for k in PEAK_KEYS))
    wave = np.sqrt(np.mean((acc - ref_acc) ** 2, axis=-1)) / np.sqrt(np.mean(ref_acc**2, axis=-1))
    out["err_body_acc_waveform"] = float(np.max(wave))
    return out


def cases(args):
    out = []
    for rtol, atol in TOLERANCES:
        for m in args.methods:
            out.append({"method": m, "rtol": rtol, "atol": atol, "variant": "default"})
    if not args.no_variants:
        rtol, atol = 1e-6, 1e-8
        for m in ("tsit5", "kvaerno5"):
            if m in args.methods:
                out.append({"method": m, "rtol": rtol, "atol": atol, "variant": "atol_vector"})
        for rtol, atol in TOLERANCES:
            if "tsit5" in args.methods:
                out.append({"method": "tsit5", "rtol": rtol, "atol": atol, "variant": "PI(0.4,0.3)"})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=None)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.NAME=VALUE")
    ap.add_argument("--models", nargs="+", default=["sf", "pf"])
    ap.add_argument("--methods", nargs="+", default=list(METHODS))
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--transient", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--max-steps", type=int, default=4_000_000)
    ap.add_argument("--slow-s", type=float, default=20.0,
                    help="time only the warm call of a case whose warm call took more CPU seconds")
    ap.add_argument("--no-variants", action="store_true", help="skip the per-component atol / PI rows")
    ap.add_argument("--quick", action="store_true", help="1 seed x 2 s, 1 repeat")
    ap.add_argument("--out", default=str(HERE / "solvers.json"))
    args = ap.parse_args(argv)
    if args.quick:
        args.seeds, args.duration, args.transient, args.repeats = 1, 2.0, 0.5, 1

    seeds = jnp.arange(args.seeds, dtype=jnp.uint32)
    results = {"settings": {k: v for k, v in vars(args).items()}, "reference": REFERENCE, "rows": []}
    rows = results["rows"]
    for model in args.models:
        p_ref = params_for(args, *REFERENCE)
        print(f"[{model}] reference {REFERENCE} ...", flush=True)
        ref_row, ref_metrics, ref_acc = measure(model, p_ref, seeds, repeats=1)
        p_chk = params_for(args, *REFERENCE_CHECK)
        chk_row, chk_metrics, chk_acc = measure(model, p_chk, seeds, repeats=1)
        chk_row.update(errors(chk_metrics, chk_acc, ref_metrics, ref_acc))
        for r, (m, rt, at) in ((ref_row, REFERENCE), (chk_row, REFERENCE_CHECK)):
            r.update({"model": model, "method": m, "rtol": rt, "atol": at, "variant": "reference"})
            rows.append(r)
        results[f"reference_metrics_{model}"] = {k: v.tolist() for k, v in ref_metrics.items()}
        scales = None
        for case in cases(args):
            p = params_for(args, case["method"], case["rtol"], case["atol"])
            patch = None
            if case["variant"] == "atol_vector":
                if scales is None:
                    scales = state_scales(model, params_for(args, "tsit5", 1e-6, 1e-8), seeds)
                    results[f"state_rms_{model}"] = scales.tolist()
                # atol_i = rtol * typical size of component i (floor: the scalar atol)
                vec = np.maximum(case["rtol"] * scales, case["atol"])
                case["atol_vector"] = vec.tolist()
                patch = patched_controller(atol_vector=vec)
            elif case["variant"].startswith("PI"):
                patch = patched_controller(pcoeff=0.4, icoeff=0.3)
            print(f"[{model}] {case['method']} rtol={case['rtol']:g} atol={case['atol']:g} "
                  f"{case['variant']} ...", flush=True)
            row, met, acc = measure(model, p, seeds, args.repeats, patch, args.slow_s)
            row.update(case)
            row["model"] = model
            row.update(errors(met, acc, ref_metrics, ref_acc))
            rows.append(row)
            print(f"    steps/seed {row['steps_per_seed']:.0f}  wall {row['wall_median_s']:.2f} s  "
                  f"CPU {row['cpu_median_s']:.2f} s  compile {row['compile_s']:.1f} s  "
                  f"err_rms_max {row['err_rms_max']:.2e}", flush=True)
            write_json(args.out, results)

    cols = [
        ("model", "model", ""), ("method", "method", ""), ("variant", "variant", ""),
        ("rtol", "rtol", "g"), ("atol", "atol", "g"),
        ("err_rms_body_acc_m_s2", "err RMS a_s", ".1e"), ("err_rms_tire_load_N", "err RMS F_t", ".1e"),
        ("err_rms_suspension_travel_m", "err RMS travel", ".1e"), ("err_rms_power_W", "err RMS P", ".1e"),
        ("err_peak_max", "err peaks (max)", ".1e"), ("err_body_acc_waveform", "a_s waveform err", ".1e"),
        ("steps_per_seed", "steps/seed", ".0f"), ("wall_median_s", "wall s (median)", ".2f"),
        ("cpu_median_s", "CPU s (median)", ".2f"),
        ("compile_s", "compile s", ".1f"), ("ok", "ok", ""),
    ]
    print(f"\n{args.seeds} seeds x {args.duration:g} s (metrics after {args.transient:g} s), errors are the "
          f"max over seeds of |metric / reference - 1|, reference {REFERENCE}\n")
    print(fmt_table(rows, cols))
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
