"""Cost of the gradient of a Monte-Carlo design objective (the optimiser's workload).

Objective (model sf, --seeds road seeds x --duration s, common random roads):

    J(u) = mean over seeds of  rms(body acc) / ref_a + rms(tyre load) / ref_t,   x = exp(u)

with ref_a, ref_t the seed-mean RMS of the starting design (so J(u0) = 2), differentiated with
respect to u = log x of 6 design variables (VARIABLES below: the screw's lead, Coulomb and
viscous friction, clearance, the TID damper c and the active gain r), each swapped into
`Params` with `eqx.tree_at`. The solve is `atid_jax.simulate.solve` itself; the diffrax
adjoint is chosen by wrapping `diffrax.diffeqsolve` while the program is traced.

Compared, each compiled ahead of time (compile time reported separately), then timed as the
median of --repeats calls after one warm call:

  * forward: J alone (the reference cost);
  * reverse: `jax.value_and_grad` with diffrax's RecursiveCheckpointAdjoint (the default),
    for each --checkpoints (None = diffrax's default, ~log(max_steps) checkpoints);
  * forward mode: `jax.jacfwd` (6 tangents pushed together) with diffrax.ForwardMode;
  * BacksolveAdjoint (continuous adjoint: solves the adjoint ODE backwards): diffrax refuses
    it with `SaveAt(fn=...)`, as `simulate.solve` saves. With --backsolve-states it is also run
    on a copy of the solve that saves the states and evaluates the outputs afterwards (parameters
    and road as diffrax `args`), next to the default adjoint on that same copy (with kvaerno5 the
    BacksolveAdjoint compile did not finish in 6.5 CPU minutes on 2 cores; try --method tsit5);
  * finite differences: central FD = 12 extra forward solves. For JAX that is 12 x forward
    by construction; for SciPy one forward solve of benchmarks/scipy_model.py (RK45 and
    LSODA, one seed, --scipy-duration s) is timed and scaled to seeds x duration x 13.

Peak memory of the (default) reverse-mode gradient versus simulated duration
(--memory-durations, --memory-seeds seeds, the same max_steps for every duration): one
subprocess per duration compiles it and reads XLA's `memory_analysis()` (the buffers the
program allocates: arguments, outputs, temporaries), and with --memory-run also runs it and
reports `resource.getrusage(RUSAGE_SELF).ru_maxrss` before and after the run.

    python benchmarks/gradients.py            # 16 seeds x 3 s + memory at 10, 20, 80 s x 2 seeds
                                              # (writes benchmarks/results_gradients.json)
    python benchmarks/gradients.py --quick    # 4 seeds x 1.5 s, 1 repeat, 3 variants, no memory sweep

Timings: wall medians and process CPU medians (all threads). On a shared, loaded machine the
wall time includes waiting for a core; the CPU-time ratios are then the better measure.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import json
import os
import resource
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import diffrax as dfx  # noqa: E402
import equinox as eqx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _util import HERE, fmt_table, median_time, timed, write_json  # noqa: E402

import atid_jax  # noqa: E402,F401  (float64 on)
from atid_jax import simulate  # noqa: E402
from atid_jax.config import load_config  # noqa: E402
from atid_jax.suspension import evaluate, initial_state  # noqa: E402

VARIABLES = (
    "screw.lead_m",
    "screw.static_friction_Nm",
    "screw.viscous_friction_Nms",
    "screw.clearance_m",
    "tid.tuned_damping_Ns_m",  # sf has no gear: the TID damper replaces gear.viscous_friction_Nms
    "control.r_kg",
)
MODEL = "sf"


def _get(name):
    sec, leaf = name.split(".")
    return lambda q: getattr(getattr(q, sec), leaf)


def params_for(args, duration: float, seeds: int | None = None):
    ov = [
        f'solver.method="{args.method}"', f"solver.rtol={args.rtol!r}", f"solver.atol={args.atol!r}",
        f"solver.duration_s={duration!r}", f"solver.transient_s={min(args.transient, duration / 2)!r}",
        f"solver.max_steps={args.max_steps}", f"solver.save_rate_hz={args.save_rate!r}",
    ] + list(args.set)
    return load_config(args.config, ov)


@contextlib.contextmanager
def adjoint(adj):
    """Every `diffrax.diffeqsolve` traced inside uses `adjoint=adj` (None: diffrax's default)."""
    if adj is None:
        yield
        return
    orig = dfx.diffeqsolve
    dfx.diffeqsolve = functools.partial(orig, adjoint=adj)
    try:
        yield
    finally:
        dfx.diffeqsolve = orig


def _rms(x):
    return jnp.sqrt(jnp.mean(x * x, axis=-1))


def make_objective(p, roads, refs, adjoint=None):
    """J(u) and the log-design u0 of `p`; `adjoint` goes to `simulate.solve` (None: diffrax's
    default, which the `adjoint` context manager below can still replace)."""
    where = lambda q: tuple(_get(n)(q) for n in VARIABLES)
    u0 = jnp.log(jnp.asarray([float(_get(n)(p)) for n in VARIABLES]))

    def per_seed(u):
        x = jnp.exp(u)
        q = eqx.tree_at(where, p, tuple(x[i] for i in range(len(VARIABLES))))
        run = jax.vmap(lambda r: simulate.solve(MODEL, q, r, adjoint=adjoint))(roads)
        return _rms(run.channels["body_acc_m_s2"]), _rms(run.channels["tire_load_N"]), run.result

    def J(u):
        a, t, _ = per_seed(u)
        return jnp.mean(a / refs[0] + t / refs[1])

    return J, per_seed, u0


def make_objective_states(p, roads, refs, adj):
    """J of `make_objective`, solved with the states saved (SaveAt(ts)) and the outputs evaluated
    afterwards, the parameters and the road passed as diffrax `args`: the form BacksolveAdjoint
    accepts (it refuses `SaveAt(fn=...)`, which `simulate.solve` uses, and a vmapped road closed
    over by the vector field leaks a tracer out of its custom VJP)."""
    where = lambda q: tuple(_get(n)(q) for n in VARIABLES)
    s = p.solver
    ts = jnp.asarray(simulate.save_times(s))

    def one(q, road):
        solver, controller = simulate.make_solver(s)
        term = dfx.ODETerm(lambda t, y, args: evaluate(MODEL, t, y, args[0], args[1])[0])
        sol = dfx.diffeqsolve(
            term, solver, t0=0.0, t1=s.duration_s, dt0=1e-4,
            y0=initial_state(MODEL, q, road.elevation(0.0)), args=(q, road), saveat=dfx.SaveAt(ts=ts),
            stepsize_controller=controller, max_steps=s.max_steps, throw=False, adjoint=adj,
        )
        out = jax.vmap(lambda t, y: evaluate(MODEL, t, y, q, road)[1])(ts, sol.ys)
        return _rms(out.body_acc_m_s2), _rms(out.tire_load_N)

    def J(u):
        x = jnp.exp(u)
        q = eqx.tree_at(where, p, tuple(x[i] for i in range(len(VARIABLES))))
        q = jax.tree_util.tree_map(jnp.asarray, q)  # every leaf an array: diffrax args
        a, t = jax.vmap(lambda r: one(q, r))(roads)
        return jnp.mean(a / refs[0] + t / refs[1])

    return J


def compile_case(fn, u0, adj=None):
    """(compile seconds, compiled) of jit(fn) at u0, traced with adjoint `adj`."""
    fresh = lambda u: fn(u)  # a new function object: JAX's trace cache must not reuse another adjoint's
    with adjoint(adj):
        return timed(lambda: jax.jit(fresh).lower(u0).compile())


def memory_stats(compiled) -> dict:
    try:
        m = compiled.memory_analysis()
    except Exception as exc:  # not every backend reports it
        return {"memory_analysis_error": str(exc)}
    if m is None:
        return {}
    keys = ("argument_size_in_bytes", "output_size_in_bytes", "temp_size_in_bytes",
            "alias_size_in_bytes", "generated_code_size_in_bytes")
    out = {k: int(getattr(m, k)) for k in keys if hasattr(m, k)}
    out["total_bytes"] = sum(out.get(k, 0) for k in keys[:3]) - out.get("alias_size_in_bytes", 0)
    return out


def setup(args, duration, n_seeds):
    p = params_for(args, duration)
    roads = simulate.roads_for_seeds(p, jnp.arange(n_seeds, dtype=jnp.uint32))
    return p, roads


# ----------------------------------------------------------------------------- memory worker
def memory_worker(args) -> int:
    """Runs in a subprocess: compile (and optionally run) the reverse-mode gradient at one duration."""
    d = args.memory_worker
    p, roads = setup(args, d, args.memory_seeds)
    refs = (1.0, 1.0)
    J, _, u0 = make_objective(p, roads, refs)
    out = {"duration_s": d, "seeds": args.memory_seeds, "max_steps": args.max_steps,
           "rss_start_kB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss}
    cf, fwd = compile_case(J, u0)
    out["forward"] = memory_stats(fwd)
    cs, vg = compile_case(jax.value_and_grad(J), u0)
    out["compile_s"] = cs
    out["grad"] = memory_stats(vg)
    out["rss_after_compile_kB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    if args.memory_run:
        t, (val, g) = timed(lambda: vg(u0))
        out["run_s"] = t
        out["value"] = float(val)
        out["grad_finite"] = bool(np.all(np.isfinite(np.asarray(g))))
        out["rss_after_run_kB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print("RESULT " + json.dumps(out), flush=True)
    return 0


def memory_sweep(args) -> list[dict]:
    rows = []
    for d in args.memory_durations:
        cmd = [sys.executable, __file__, "--memory-worker", repr(d), "--memory-seeds", str(args.memory_seeds),
               "--method", args.method, "--rtol", repr(args.rtol), "--atol", repr(args.atol),
               "--max-steps", str(args.max_steps), "--save-rate", repr(args.save_rate),
               "--transient", repr(args.transient)]
        cmd += ["--memory-run"] if args.memory_run else []
        if args.config:
            cmd += ["--config", args.config]
        for s in args.set:
            cmd += ["--set", s]
        print(f"[memory] {d:g} s x {args.memory_seeds} seeds (subprocess) ...", flush=True)
        proc = subprocess.run(cmd, capture_output=True, text=True)
        line = next((ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")), None)
        if proc.returncode != 0 or line is None:
            rows.append({"duration_s": d, "error": (proc.stderr or proc.stdout)[-2000:]})
            print(f"    failed: {(proc.stderr or proc.stdout)[-400:]}", flush=True)
            continue
        r = json.loads(line[len("RESULT "):])
        g, f = r.get("grad", {}), r.get("forward", {})
        flat = {
            "duration_s": d, "seeds": r["seeds"], "compile_s": r["compile_s"],
            "grad_temp_MB": g.get("temp_size_in_bytes", np.nan) / 1e6,
            "grad_total_MB": g.get("total_bytes", np.nan) / 1e6,
            "forward_temp_MB": f.get("temp_size_in_bytes", np.nan) / 1e6,
            "rss_after_compile_MB": r["rss_after_compile_kB"] / 1e3,
            "rss_after_run_MB": r.get("rss_after_run_kB", np.nan) / 1e3 if "rss_after_run_kB" in r else None,
            "run_s": r.get("run_s"), "raw": r,
        }
        rows.append(flat)
        print(f"    grad temp {flat['grad_temp_MB']:.1f} MB, forward temp {flat['forward_temp_MB']:.1f} MB, "
              f"maxrss {flat['rss_after_compile_MB']:.0f} MB after compile", flush=True)
    return rows


# ----------------------------------------------------------------------------- SciPy FD estimate
def scipy_fd(args, n_seeds, duration):
    try:
        from scipy_model import numpy_roads, solve_scipy
    except Exception as exc:  # the baseline is someone else's module: optional
        return [{"engine": "scipy", "error": f"benchmarks/scipy_model.py unavailable: {exc}"}]
    out = []
    d = args.scipy_duration
    p = params_for(args, d)
    road = numpy_roads(p, [0])[0]
    for method in args.scipy_methods:
        r = solve_scipy(MODEL, p, road, method)
        per_sim_s = r.wall_s / d
        cpu_per_sim_s = r.cpu_s / d
        out.append({
            "engine": f"scipy {method}", "sim_s": d, "wall_s": r.wall_s, "cpu_s": r.cpu_s, "nfev": r.nfev,
            "success": r.success, "wall_per_sim_s": per_sim_s,
            # central FD of 6 variables: 1 + 12 forward solves of every seed
            "fd_gradient_est_s": 13 * n_seeds * duration * per_sim_s,
            "fd_gradient_est_cpu_s": 13 * n_seeds * duration * cpu_per_sim_s,
        })
        print(f"    scipy {method}: {d:g} s in {r.wall_s:.2f} s (nfev {r.nfev}) -> central-FD gradient of "
              f"{n_seeds} x {duration:g} s ~ {out[-1]['fd_gradient_est_s']:.0f} s", flush=True)
    return out


# ----------------------------------------------------------------------------- main benchmark
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=None)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.NAME=VALUE")
    ap.add_argument("--method", default="kvaerno5", help="diffrax solver (default: the optimiser's)")
    ap.add_argument("--rtol", type=float, default=1e-4)
    ap.add_argument("--atol", type=float, default=1e-6)
    ap.add_argument("--save-rate", type=float, default=200.0)
    ap.add_argument("--max-steps", type=int, default=400_000)
    ap.add_argument("--seeds", type=int, default=16)
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--transient", type=float, default=0.5)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--checkpoints", nargs="+", default=["none", "32"],
                    help="RecursiveCheckpointAdjoint checkpoints ('none' = diffrax default)")
    ap.add_argument("--no-forward-mode", action="store_true")
    ap.add_argument("--backsolve", action=argparse.BooleanOptionalAction, default=None,
                    help="include BacksolveAdjoint (default: yes, no with --quick)")
    ap.add_argument("--backsolve-states", action="store_true",
                    help="also run BacksolveAdjoint on a copy of the solve that saves the states "
                         "(slow: with kvaerno5 its compile ran > 6 CPU min without finishing)")
    ap.add_argument("--scipy-methods", nargs="+", default=["RK45", "LSODA"])
    ap.add_argument("--scipy-duration", type=float, default=0.5)
    ap.add_argument("--memory-durations", nargs="*", type=float, default=[10.0, 20.0, 80.0])
    ap.add_argument("--memory-seeds", type=int, default=2)
    ap.add_argument("--memory-run", action="store_true",
                    help="also run the gradient (ru_maxrss after the run)")
    ap.add_argument("--memory-worker", type=float, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--quick", action="store_true",
                    help="4 seeds x 1.5 s, 1 repeat, default checkpoints, no BacksolveAdjoint, "
                         "SciPy 0.2 s RK45, no memory sweep")
    ap.add_argument("--out", default=str(HERE / "results_gradients.json"))
    args = ap.parse_args(argv)
    if args.memory_worker is not None:
        return memory_worker(args)
    if args.quick:
        args.seeds, args.duration, args.transient, args.repeats = 4, 1.5, 0.5, 1
        args.checkpoints, args.scipy_methods, args.scipy_duration = ["none"], ["RK45"], 0.2
        args.memory_durations = []
        args.backsolve = False if args.backsolve is None else args.backsolve

    p, roads = setup(args, args.duration, args.seeds)
    results = {"settings": vars(args), "variables": VARIABLES, "rows": [], "memory": [], "fd": []}
    rows = results["rows"]

    # references: the starting design's seed-mean RMS, so that J(u0) = 2
    _, per_seed0, u0 = make_objective(p, roads, (1.0, 1.0))
    cs, per_seed_c = compile_case(per_seed0, u0)
    a0, t0, res0 = per_seed_c(u0)
    if np.any(np.asarray(res0) != 0):
        raise SystemExit(f"forward solve failed (diffrax result codes {np.asarray(res0).tolist()})")
    refs = (float(jnp.mean(a0)), float(jnp.mean(t0)))
    J, _, u0 = make_objective(p, roads, refs)
    print(f"sf, {args.seeds} seeds x {args.duration:g} s, {args.method} rtol {args.rtol:g}, "
          f"6 design variables; refs {refs}", flush=True)

    def measure(name, fn, adj=None, kind="grad", **extra):
        print(f"[{name}] compiling ...", flush=True)
        row = {"case": name, "kind": kind, **extra}
        try:
            c_s, comp = compile_case(fn, u0, adj)
            t = median_time(lambda: comp(u0), repeats=args.repeats, warmup=1)
        except Exception as exc:
            row.update({"ok": False, "error": f"{type(exc).__name__}: {str(exc)[:500]}"})
            print(f"    failed: {row['error'][:300]}", flush=True)
            rows.append(row)
            return row
        out = t.pop("result")
        row.update({"ok": True, "compile_s": c_s, "wall_median_s": t["median_s"],
                    "wall_times_s": t["times_s"], "cpu_median_s": t["cpu_median_s"],
                    "load_avg_1min": os.getloadavg()[0]})
        row.update({f"mem_{k}": v for k, v in memory_stats(comp).items()})
        if kind == "forward":
            row["value"] = float(out)
        else:
            val, g = out
            row["value"] = float(val)
            row["grad"] = np.asarray(g).tolist()
            row["grad_finite"] = bool(np.all(np.isfinite(np.asarray(g))))
        print(f"    compile {c_s:.1f} s, wall {t['median_s']:.2f} s (CPU {t['cpu_median_s']:.2f} s)",
              flush=True)
        rows.append(row)
        return row

    fwd = measure("forward J", J, kind="forward")
    vg = jax.value_and_grad(J)
    for c in args.checkpoints:
        n = None if c.lower() == "none" else int(c)
        measure(f"reverse, RecursiveCheckpoint({n if n else 'default'})", vg,
                None if n is None else dfx.RecursiveCheckpointAdjoint(checkpoints=n), checkpoints=n)
    if not args.no_forward_mode:
        def jf(u):  # value and the 6-column Jacobian in one forward pass (6 tangents, vmapped JVP)
            jac, val = jax.jacfwd(lambda v: (lambda j: (j, j))(J(v)), has_aux=True)(u)
            return val, jac
        measure("forward mode, jacfwd (6 tangents)", jf, dfx.ForwardMode())
    if args.backsolve is not False:
        # as simulate.solve does it (SaveAt(fn=...)): refused by diffrax, recorded as such
        measure("reverse, BacksolveAdjoint", vg, dfx.BacksolveAdjoint())
    if args.backsolve_states:
        # states saved, outputs evaluated afterwards, parameters as diffrax args
        measure("reverse, BacksolveAdjoint (states saved)",
                jax.value_and_grad(make_objective_states(p, roads, refs, dfx.BacksolveAdjoint())))
        measure("reverse, RecursiveCheckpoint(default) (states saved)",
                jax.value_and_grad(make_objective_states(p, roads, refs, dfx.RecursiveCheckpointAdjoint())))

    # ratios and agreement with the default reverse mode
    base = next((r for r in rows if r.get("ok") and r["kind"] == "grad"), None)
    for r in rows:
        if r.get("ok") and fwd.get("ok"):
            r["ratio_vs_forward"] = r["wall_median_s"] / fwd["wall_median_s"]
            r["cpu_ratio_vs_forward"] = r["cpu_median_s"] / fwd["cpu_median_s"]
        if r.get("ok") and r["kind"] == "grad" and base is not None:
            g, g0 = np.asarray(r["grad"]), np.asarray(base["grad"])
            r["grad_rel_diff_vs_default"] = float(np.max(np.abs(g - g0)) / np.max(np.abs(g0)))
    if fwd.get("ok"):
        rows.append({"case": "central FD in JAX (12 extra forward)", "kind": "fd", "ok": True,
                     "wall_median_s": 13 * fwd["wall_median_s"], "ratio_vs_forward": 13.0,
                     "note": "estimate: 1 + 12 forward calls"})
    write_json(args.out, results)

    print("[scipy] one forward solve, for the finite-difference estimate ...", flush=True)
    results["fd"] = scipy_fd(args, args.seeds, args.duration)
    for f in results["fd"]:
        if "fd_gradient_est_s" in f and fwd.get("ok"):
            f["ratio_vs_jax_forward"] = f["fd_gradient_est_s"] / fwd["wall_median_s"]
            best = min((r for r in rows if r.get("ok") and r["kind"] == "grad"),
                       key=lambda r: r["wall_median_s"], default=None)
            if best is not None:
                f["ratio_vs_best_jax_gradient"] = f["fd_gradient_est_s"] / best["wall_median_s"]
    write_json(args.out, results)

    if args.memory_durations:
        results["memory"] = memory_sweep(args)
        write_json(args.out, results)

    ok = [r for r in rows if r.get("ok") and r["kind"] == "grad"]
    if ok:  # by process CPU time: on a loaded machine the wall time is mostly waiting for a core
        best = min(ok, key=lambda r: r["cpu_median_s"])
        ratio = best.get("cpu_ratio_vs_forward")
        results["chosen"] = {"case": best["case"], "cpu_ratio_vs_forward": ratio,
                             "wall_ratio_vs_forward": best.get("ratio_vs_forward"), "target_ratio": 4.0,
                             "meets_target": ratio is not None and ratio <= 4.0}
    write_json(args.out, results)

    print(f"\nsf, {args.seeds} seeds x {args.duration:g} s, {args.method} rtol {args.rtol:g} "
          f"atol {args.atol:g}, "
          f"gradient w.r.t. log of {', '.join(VARIABLES)}; load avg {os.getloadavg()}\n")
    print(fmt_table(rows, [
        ("case", "case", ""), ("compile_s", "compile s", ".1f"), ("wall_median_s", "wall s (median)", ".3f"),
        ("cpu_median_s", "CPU s", ".3f"), ("ratio_vs_forward", "x forward (wall)", ".2f"),
        ("cpu_ratio_vs_forward", "x forward (CPU)", ".2f"),
        ("grad_rel_diff_vs_default", "grad diff vs default", ".1e"),
        ("mem_temp_size_in_bytes", "XLA temp bytes", ".3g"), ("ok", "ok", ""),
    ]))
    if results["fd"]:
        print("\n" + fmt_table(results["fd"], [
            ("engine", "baseline", ""), ("sim_s", "timed sim s", "g"),
            ("wall_per_sim_s", "wall s / sim s", ".3g"),
            ("fd_gradient_est_s", "central-FD gradient est. s", ".0f"),
            ("ratio_vs_jax_forward", "x JAX forward", ".0f"),
            ("ratio_vs_best_jax_gradient", "x best JAX gradient", ".0f"), ("error", "error", "")]))
    if results["memory"]:
        print("\n" + fmt_table(results["memory"], [
            ("duration_s", "duration s", "g"), ("seeds", "seeds", "d"),
            ("grad_temp_MB", "grad XLA temp MB", ".1f"), ("grad_total_MB", "grad XLA total MB", ".1f"),
            ("forward_temp_MB", "forward XLA temp MB", ".1f"),
            ("rss_after_compile_MB", "maxrss compiled MB", ".0f"),
            ("rss_after_run_MB", "maxrss run MB", ".0f"), ("run_s", "run s", ".1f"), ("error", "error", "")]))
    if "chosen" in results:
        c = results["chosen"]
        print(f"\nchosen (least CPU): {c['case']} ({c['cpu_ratio_vs_forward']:.2f} x forward in CPU time, "
              f"{c['wall_ratio_vs_forward']:.2f} x in wall time; target <= 4)")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
