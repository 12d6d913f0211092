"""How the Monte-Carlo cost grows with the number of seeds and with the simulated duration.

Model sf, the config's solver (override with --method / --set). For each point the compiled
`atid_jax.simulate.monte_carlo` (compiled ahead of time, compile time reported apart) is timed
as the median of --repeats calls after one warm call:

  * seeds: --seeds-list (default 1, 4, 16, 64) at --seeds-duration s;
  * duration: --durations (default 2.5, 5, 10, 20 s) at --duration-seeds seeds.

A least-squares line  wall = a + b n  is fitted to each series (n = seeds or simulated seconds),
with R^2, and the cost per seed-second of every point is reported: linear scaling means a
constant cost per seed-second (a vmapped batch may be cheaper per seed than one seed, until the
vector units are full; the vmapped loop runs as many steps as the slowest seed needs, so the
steps of the slowest seed are reported too). Writes benchmarks/results_scaling.json and
benchmarks/scaling.png.

    python benchmarks/scaling.py            # full run
    python benchmarks/scaling.py --quick    # seeds 1, 4, 16 x 1 s; durations 0.5, 1, 2 s x 4 seeds; 1 repeat
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _util import HERE, compile_monte_carlo, fmt_table, median_time, write_json  # noqa: E402

import atid_jax  # noqa: E402,F401  (float64 on)
from atid_jax import simulate  # noqa: E402
from atid_jax.config import load_config  # noqa: E402

MODEL = "sf"


def params_for(args, duration: float):
    ov = [f"solver.duration_s={duration!r}", f"solver.transient_s={min(args.transient, duration / 2)!r}"]
    if args.method:
        ov.append(f'solver.method="{args.method}"')
    return load_config(args.config, ov + list(args.set))


def point(args, series: str, n_seeds: int, duration: float) -> dict:
    p = params_for(args, duration)
    seeds = jnp.arange(n_seeds, dtype=jnp.uint32)
    compile_s, call = compile_monte_carlo(MODEL, p, seeds)
    t = median_time(call, repeats=args.repeats, warmup=1)
    run = t.pop("result")
    simulate.check(run, MODEL, p)
    steps = np.asarray(run.num_steps)
    seed_s = n_seeds * duration
    row = {
        "series": series, "seeds": n_seeds, "duration_s": duration, "method": p.solver.method,
        "rtol": p.solver.rtol, "atol": p.solver.atol, "compile_s": compile_s,
        "wall_median_s": t["median_s"], "wall_times_s": t["times_s"], "cpu_median_s": t["cpu_median_s"],
        "wall_per_seed_s": t["median_s"] / seed_s, "cpu_per_seed_s": t["cpu_median_s"] / seed_s,
        "steps_mean": float(steps.mean()), "steps_max": int(steps.max()),
        "wall_per_step_max_us": t["median_s"] / float(steps.max()) * 1e6,
        "load_avg_1min": os.getloadavg()[0],
    }
    print(f"    {series}: {n_seeds} seeds x {duration:g} s: compile {compile_s:.1f} s, wall "
          f"{row['wall_median_s']:.3f} s, CPU {row['cpu_median_s']:.3f} s, "
          f"{row['wall_per_seed_s'] * 1e3:.1f} ms / seed-s, load {row['load_avg_1min']:.1f}", flush=True)
    return row


def fit(xs, ys) -> dict:
    """Least-squares  y = a + b x, with R^2."""
    x, y = np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)
    if x.size < 2:
        return {}
    b, a = np.polyfit(x, y, 1)
    pred = a + b * x
    ss = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum((y - pred) ** 2)) / ss if ss > 0 else 1.0
    # log-log slope: 1 = linear
    slope = float(np.polyfit(np.log(x), np.log(y), 1)[0]) if np.all(x > 0) and np.all(y > 0) else None
    return {"intercept_s": float(a), "slope_s_per_unit": float(b), "r2": r2, "loglog_slope": slope}


def plot(rows, fits, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, series, key, label in ((axes[0], "seeds", "seeds", "seeds"),
                                   (axes[1], "duration", "duration_s", "simulated duration, s")):
        rs = [r for r in rows if r["series"] == series]
        if not rs:
            ax.set_visible(False)
            continue
        x = np.array([r[key] for r in rs], dtype=float)
        ax.plot(x, [r["wall_median_s"] for r in rs], "o", label="wall (median)")
        ax.plot(x, [r["cpu_median_s"] for r in rs], "s", mfc="none", label="process CPU")
        f = fits.get(series, {})
        if f:
            xx = np.linspace(0, x.max() * 1.05, 50)
            ax.plot(xx, f["intercept_s"] + f["slope_s_per_unit"] * xx, "-", lw=1,
                    label=f"fit {f['intercept_s']:.2g} + {f['slope_s_per_unit']:.3g} n  (R² {f['r2']:.3f})")
        fc = fits.get(series + "_cpu", {})
        if fc:
            xx = np.linspace(0, x.max() * 1.05, 50)
            ax.plot(xx, fc["intercept_s"] + fc["slope_s_per_unit"] * xx, "--", lw=1,
                    label=f"CPU fit {fc['intercept_s']:.2g} + {fc['slope_s_per_unit']:.3g} n  "
                          f"(R² {fc['r2']:.3f})")
        other = rs[0]["duration_s"] if series == "seeds" else rs[0]["seeds"]
        ax.set_title(f"sf, {rs[0]['method']}: " + (f"{other:g} s per seed" if series == "seeds"
                                                   else f"{other} seeds"))
        ax.set_xlabel(label)
        ax.set_ylabel("s")
        ax.set_xlim(left=0)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=None)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.NAME=VALUE")
    ap.add_argument("--method", default=None, help="diffrax solver (default: the config's)")
    ap.add_argument("--seeds-list", nargs="+", type=int, default=[1, 4, 16, 64])
    ap.add_argument("--seeds-duration", type=float, default=2.5)
    ap.add_argument("--durations", nargs="+", type=float, default=[2.5, 5.0, 10.0, 20.0])
    ap.add_argument("--duration-seeds", type=int, default=4)
    ap.add_argument("--transient", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true",
                    help="seeds 1, 4, 16 x 1 s; durations 0.5, 1, 2 s x 4 seeds; 1 repeat")
    ap.add_argument("--out", default=str(HERE / "results_scaling.json"))
    ap.add_argument("--plot", default=str(HERE / "scaling.png"))
    args = ap.parse_args(argv)
    if args.quick:
        args.seeds_list, args.seeds_duration = [1, 4, 16], 1.0
        args.durations, args.duration_seeds, args.transient, args.repeats = [0.5, 1.0, 2.0], 4, 0.25, 1

    results = {"settings": vars(args), "rows": [], "fits": {}}
    rows = results["rows"]
    print(f"[seeds] {args.seeds_list} x {args.seeds_duration:g} s", flush=True)
    for n in args.seeds_list:
        rows.append(point(args, "seeds", n, args.seeds_duration))
        write_json(args.out, results)
    print(f"[duration] {args.durations} s x {args.duration_seeds} seeds", flush=True)
    for d in args.durations:
        rows.append(point(args, "duration", args.duration_seeds, d))
        write_json(args.out, results)
    for series, key in (("seeds", "seeds"), ("duration", "duration_s")):
        rs = [r for r in rows if r["series"] == series]
        results["fits"][series] = fit([r[key] for r in rs], [r["wall_median_s"] for r in rs])
        results["fits"][series + "_cpu"] = fit([r[key] for r in rs], [r["cpu_median_s"] for r in rs])
    write_json(args.out, results)
    plot(rows, results["fits"], Path(args.plot))

    print(f"\nsf Monte-Carlo scaling; load avg {tuple(round(x, 1) for x in os.getloadavg())} "
          f"on {os.cpu_count()} cores\n")
    print(fmt_table(rows, [
        ("series", "series", ""), ("seeds", "seeds", "d"), ("duration_s", "s / seed", "g"),
        ("compile_s", "compile s", ".1f"), ("wall_median_s", "wall s", ".3f"),
        ("cpu_median_s", "CPU s", ".3f"),
        ("wall_per_seed_s", "wall s / seed-s", ".4f"), ("cpu_per_seed_s", "CPU s / seed-s", ".4f"),
        ("steps_max", "steps (slowest seed)", "d"), ("load_avg_1min", "load 1 min", ".1f"),
    ]))
    frows = [{"series": k, **v} for k, v in results["fits"].items() if v]
    print("\n" + fmt_table(frows, [
        ("series", "fit (wall = a + b n)", ""), ("intercept_s", "a, s", ".3g"),
        ("slope_s_per_unit", "b, s per seed / per sim s", ".3g"), ("r2", "R^2", ".4f"),
        ("loglog_slope", "log-log slope", ".2f"),
    ]))
    print(f"\nwrote {args.out} and {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
