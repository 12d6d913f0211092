"""Speed benchmark: JAX Monte-Carlo of sf and pf vs the same model in NumPy + SciPy (docs/performance.md).

JAX: `atid_jax.simulate.monte_carlo` (vmapped diffrax) on --seeds road seeds x --duration s
(default 64 x 20 s) for each model; compile time (lower + compile) separately, then one warm
call and the median of --repeats steady-state calls.

SciPy baseline: benchmarks/scipy_model.py (the same smoothed model, same roads, same rtol /
atol, same saved channels) with `scipy.integrate.solve_ivp`, RK45 and LSODA. SciPy is slow, so
it runs a few seeds (--scipy-seeds) x a shorter duration (--scipy-duration, per model), one
seed at a time (solve_ivp has no batching); each solve starts from rest like the JAX one.

Throughput = seed-seconds simulated per wall second (JAX: seeds x duration / median wall; SciPy:
median over its seeds of duration / wall). Steps per simulated second are printed for both, to
show that the comparison is of the cost per step, not of different step counts.

Also measured (for the arithmetic floor): XLA's flop count of one right-hand-side evaluation,
and the rate of RHS evaluations when vmapped over a large batch of states (no solver loop).

    python benchmarks/montecarlo.py            # full run, writes benchmarks/results_montecarlo.json
    python benchmarks/montecarlo.py --quick    # ~2 min unloaded: 8 seeds x 2 s, SciPy 1 seed x 0.3 / 0.15 s
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _util import HERE, compile_monte_carlo, fmt_table, median_time, timed, write_json  # noqa: E402
from scipy_model import NumpyModel, numpy_roads, solve_scipy  # noqa: E402

import atid_jax  # noqa: E402,F401  (float64 on)
from atid_jax import simulate  # noqa: E402
from atid_jax.config import load_config  # noqa: E402
from atid_jax.suspension import evaluate, state_size  # noqa: E402

# stages = right-hand-side evaluations per step (FSAL counted once); implicit: per Newton iteration
RHS_PER_STEP = {"tsit5": 6, "dopri5": 6, "dopri8": 13}


def load(args, model_overrides=()):
    ov = list(args.set) + list(model_overrides)
    if args.method:
        ov.append(f'solver.method="{args.method}"')
    return load_config(args.config, ov)


def bench_jax(args, model):
    ov = [f"solver.duration_s={args.duration!r}"]
    if args.duration <= 2.0:  # the config's 2 s transient needs a longer run
        ov.append(f"solver.transient_s={args.duration / 4!r}")
    p = load(args, ov)
    seeds = jnp.arange(args.seeds, dtype=jnp.uint32)
    compile_s, call = compile_monte_carlo(model, p, seeds)
    first_s, run = timed(call)
    t = median_time(call, repeats=args.repeats)
    run = t.pop("result")
    simulate.check(run, model, p)
    steps = np.asarray(run.num_steps)
    seed_s = args.seeds * p.solver.duration_s
    return {
        "engine": "jax", "model": model, "method": p.solver.method, "rtol": p.solver.rtol,
        "atol": p.solver.atol, "seeds": args.seeds, "duration_s": p.solver.duration_s,
        "compile_s": compile_s, "first_call_s": first_s, "wall_median_s": t["median_s"],
        "wall_times_s": t["times_s"], "throughput_seed_s_per_s": seed_s / t["median_s"],
        "cpu_median_s": t["cpu_median_s"], "throughput_cpu_seed_s_per_cpu_s": seed_s / t["cpu_median_s"],
        "steps_per_seed": float(steps.mean()), "steps_max": int(steps.max()),
        "steps_per_sim_s": float(steps.mean()) / p.solver.duration_s,
        "wall_per_step_us": t["median_s"] / float(steps.max()) * 1e6,
        "load_avg_1min": os.getloadavg()[0],
    }


def bench_scipy(args, model, method, duration):
    p = load(args, [f"solver.duration_s={duration!r}", f"solver.transient_s={min(0.5, duration / 2)!r}"])
    seeds = list(range(args.scipy_seeds))
    roads = numpy_roads(p, seeds)
    per = []
    for sd, road in zip(seeds, roads, strict=True):
        r = solve_scipy(model, p, road, method)
        per.append({"seed": sd, "wall_s": r.wall_s, "cpu_s": r.cpu_s, "nfev": r.nfev, "njev": r.njev,
                    "nlu": r.nlu, "success": r.success})
        print(f"    scipy {method} {model} seed {sd}: {r.wall_s:.1f} s, nfev {r.nfev}, njev {r.njev}",
              flush=True)
    walls = np.array([q["wall_s"] for q in per])
    cpus = np.array([q["cpu_s"] for q in per])
    nfev = np.array([q["nfev"] for q in per], dtype=float)
    row = {
        "engine": f"scipy {method}", "model": model, "method": method, "rtol": p.solver.rtol,
        "atol": p.solver.atol, "seeds": len(seeds), "duration_s": duration,
        "wall_median_s": float(np.median(walls)), "wall_times_s": walls.tolist(),
        "throughput_seed_s_per_s": float(np.median(duration / walls)),
        "cpu_median_s": float(np.median(cpus)),
        "throughput_cpu_seed_s_per_cpu_s": float(np.median(duration / cpus)),
        "nfev_per_sim_s": float(np.median(nfev)) / duration,
        "wall_per_rhs_us": float(np.median(walls / nfev)) * 1e6,
        "per_seed": per, "ok": all(q["success"] for q in per),
        "load_avg_1min": os.getloadavg()[0],
    }
    if method == "RK45":  # 6 evaluations per attempted step (+2 for the initial step choice)
        row["steps_per_sim_s"] = float(np.median((nfev - 2) / 6)) / duration
    return row


def rhs_cost(args, model, batch=4096):
    """XLA flops of one RHS evaluation and the batched RHS rate (evaluations per second)."""
    p = load(args, ["solver.duration_s=2.0", "solver.transient_s=0.5"])
    roads = simulate.roads_for_seeds(p, jnp.arange(1, dtype=jnp.uint32))
    road = jax.tree_util.tree_map(lambda a: a[0], roads)
    n = state_size(model, p)
    f1 = jax.jit(lambda t, y: evaluate(model, t, y, p, road)[0])
    t0, y0 = jnp.asarray(0.7), jnp.full((n,), 1e-3)
    cost = f1.lower(t0, y0).compile().cost_analysis()
    if isinstance(cost, list):  # older jax returns a list of dicts
        cost = cost[0]
    cost = cost or {}
    rng = np.random.default_rng(0)
    ts = jnp.asarray(rng.uniform(0, 2, batch))
    ys = jnp.asarray(rng.normal(size=(batch, n)) * 1e-3)
    fb = jax.jit(jax.vmap(lambda t, y: evaluate(model, t, y, p, road)[0]))
    jax.block_until_ready(fb(ts, ys))
    tb = median_time(lambda: fb(ts, ys), repeats=5)
    nm = NumpyModel(model, p)
    nroad = numpy_roads(p, [0])[0]
    yn = np.asarray(y0)
    reps = 2000
    tn = median_time(lambda: [nm.rhs(0.7, yn, nroad) for _ in range(reps)], repeats=3)
    return {
        "model": model,
        "xla_flops_per_rhs": float(cost.get("flops", float("nan"))),
        "xla_transcendentals_per_rhs": float(cost.get("transcendentals", float("nan"))),
        # CPU time (robust on a loaded machine); wall time alongside
        "jax_batched_rhs_per_cpu_s": batch / tb["cpu_median_s"],
        "jax_batched_rhs_ns": tb["cpu_median_s"] / batch * 1e9,
        "jax_batched_rhs_wall_ns": tb["median_s"] / batch * 1e9,
        "numpy_rhs_us": tn["cpu_median_s"] / reps * 1e6,
        "numpy_rhs_wall_us": tn["median_s"] / reps * 1e6,
    }


def gemm_gflops(nsize=1024):
    """Rough machine rate: NumPy float64 matmul GFLOP per CPU second (all BLAS threads)."""
    a = np.random.default_rng(0).normal(size=(nsize, nsize))
    a @ a
    t = median_time(lambda: a @ a, repeats=5)
    return 2.0 * nsize**3 / t["cpu_median_s"] / 1e9


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=None)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.NAME=VALUE")
    ap.add_argument("--method", default=None, help="JAX/diffrax solver (default: the config's)")
    ap.add_argument("--models", nargs="+", default=["sf", "pf"])
    ap.add_argument("--seeds", type=int, default=64)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scipy-methods", nargs="*", default=["RK45", "LSODA"],
                    help="SciPy methods (none: JAX only)")
    ap.add_argument("--scipy-seeds", type=int, default=2)
    ap.add_argument("--scipy-duration-sf", type=float, default=2.0)
    ap.add_argument("--scipy-duration-pf", type=float, default=1.0)
    ap.add_argument("--no-floor", action="store_true", help="skip the RHS-cost / floor measurements")
    ap.add_argument("--only-floor", action="store_true",
                    help="redo only the floor part, on the JAX rows already in --out")
    ap.add_argument("--quick", action="store_true", help="~2 min: 8 x 2 s JAX, 1 x 0.3 / 0.15 s SciPy")
    ap.add_argument("--out", default=str(HERE / "results_montecarlo.json"))
    args = ap.parse_args(argv)
    if args.quick:
        args.seeds, args.duration, args.repeats = 8, 2.0, 2
        args.scipy_seeds, args.scipy_duration_sf, args.scipy_duration_pf = 1, 0.3, 0.15

    if args.only_floor:  # recompute the floor part from the JAX rows of an existing file
        results = json.loads(Path(args.out).read_text())["results"]
        results["rhs_cost"] = []
        models = []
    else:
        results = {"settings": vars(args), "rows": [], "ratios": [], "rhs_cost": []}
        models = args.models
    rows = results["rows"]
    for model in models:
        print(f"[{model}] JAX {args.seeds} seeds x {args.duration:g} s ...", flush=True)
        jrow = bench_jax(args, model)
        rows.append(jrow)
        print(f"    compile {jrow['compile_s']:.1f} s, wall {jrow['wall_median_s']:.2f} s, "
              f"{jrow['throughput_seed_s_per_s']:.1f} seed-s/s", flush=True)
        dur = args.scipy_duration_sf if model == "sf" else args.scipy_duration_pf
        for method in args.scipy_methods:
            print(f"[{model}] SciPy {method} {args.scipy_seeds} seeds x {dur:g} s ...", flush=True)
            srow = bench_scipy(args, model, method, dur)
            rows.append(srow)
            results["ratios"].append({
                "model": model, "jax_method": jrow["method"], "scipy_method": method,
                "throughput_ratio": jrow["throughput_seed_s_per_s"] / srow["throughput_seed_s_per_s"],
                "cpu_throughput_ratio": jrow["throughput_cpu_seed_s_per_cpu_s"]
                / srow["throughput_cpu_seed_s_per_cpu_s"],
            })
        write_json(args.out, results)

    if not args.no_floor:
        results["gemm_gflops"] = gemm_gflops()
        for model in args.models if not args.only_floor else sorted({r["model"] for r in rows}):
            results["rhs_cost"].append(rhs_cost(args, model))
        for c in results["rhs_cost"]:
            j = next(r for r in rows if r["engine"] == "jax" and r["model"] == c["model"])
            k = RHS_PER_STEP.get(j["method"])
            if k is None:
                continue
            evals = k * j["steps_per_seed"] * j["seeds"]
            c["jax_rhs_evals_total"] = evals
            c["floor_flops_s"] = evals * c["xla_flops_per_rhs"] / (results["gemm_gflops"] * 1e9)
            c["floor_batched_rhs_s"] = evals / c["jax_batched_rhs_per_cpu_s"]
            c["jax_wall_median_s"] = j["wall_median_s"]
            c["jax_cpu_median_s"] = j.get("cpu_median_s")
            cpu = j.get("cpu_median_s", math.nan)
            c["jax_cpu_ns_per_seed_step"] = cpu / j["steps_max"] / j["seeds"] * 1e9
            c["flops_per_seed_step"] = k * c["xla_flops_per_rhs"]
        write_json(args.out, results)

    cols = [
        ("model", "model", ""), ("engine", "engine", ""), ("method", "method", ""),
        ("seeds", "seeds", "d"), ("duration_s", "s/seed", "g"), ("compile_s", "compile s", ".1f"),
        ("wall_median_s", "wall s (median)", ".2f"), ("steps_per_sim_s", "steps / sim s", ".0f"),
        ("throughput_seed_s_per_s", "seed-s / wall-s", ".3g"),
        ("throughput_cpu_seed_s_per_cpu_s", "seed-s / CPU-s", ".3g"),
    ]
    print("\n" + fmt_table(rows, cols))
    print("\n" + fmt_table(results["ratios"], [
        ("model", "model", ""), ("jax_method", "JAX", ""), ("scipy_method", "SciPy", ""),
        ("throughput_ratio", "throughput ratio JAX / SciPy (wall)", ".0f"),
        ("cpu_throughput_ratio", "ratio (CPU time)", ".0f")]))
    if results["rhs_cost"]:
        print(f"\nNumPy 1024^2 matmul: {results.get('gemm_gflops', float('nan')):.1f} GFLOP per CPU-s")
        print(fmt_table(results["rhs_cost"], [
            ("model", "model", ""), ("xla_flops_per_rhs", "flops / RHS", ".0f"),
            ("xla_transcendentals_per_rhs", "transc. / RHS", ".0f"),
            ("jax_batched_rhs_ns", "batched RHS CPU ns", ".0f"), ("numpy_rhs_us", "NumPy RHS CPU us", ".1f"),
            ("flops_per_seed_step", "flops / seed-step", ".0f"),
            ("jax_cpu_ns_per_seed_step", "JAX CPU ns / seed-step", ".0f"),
            ("floor_flops_s", "floor (flops) s", ".3f"),
            ("floor_batched_rhs_s", "floor (batched RHS) s", ".2f"),
            ("jax_cpu_median_s", "JAX CPU s", ".1f"), ("jax_wall_median_s", "JAX wall s", ".1f")]))
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
