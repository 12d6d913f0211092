"""What one engine program costs to build: its size, trace, lowering and XLA compile, against its run.

The test suite's time is mostly XLA compiles (`suite_profile.py`), and a compile's time is set
by the program's size. This measures, for the Monte-Carlo program of each model (paper config,
2 seeds x 2 s, no time series), the jaxpr equations of the whole program and of one
vector-field evaluation (`suspension.evaluate`, which the engine's unrolled Runge-Kutta step
calls once per stage), then the seconds to trace, lower, compile and run it. Each setting of
XLA_FLAGS runs in its own process (XLA reads the flags once), side by side in one run, so a
flag that shortens compiles can be weighed against what it does to the run and the numbers.

    python benchmarks/compile_cost.py                      # the default flags, sf and pf
    python benchmarks/compile_cost.py --flag= --flag=--xla_backend_optimization_level=1
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

from _util import HERE, fmt_table, write_json

OVERRIDES = ["solver.seeds=2", "solver.duration_s=2.0", "solver.transient_s=0.5"]


def _equations(jaxpr) -> int:
    from jax._src import core

    return sum(1 + sum(_equations(sub) for sub in core.jaxprs_in_params(e.params)) for e in jaxpr.eqns)


def measure(model: str) -> dict:
    """One model's program, in this process (its XLA_FLAGS)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import atid_jax  # noqa: F401  (float64)
    from atid_jax import simulate, suspension
    from atid_jax.config import load_config
    from atid_jax.road import RoadSignal

    jax.config.update("jax_enable_compilation_cache", False)  # a compile, not a cache read
    p = load_config(overrides=OVERRIDES)
    seeds = jnp.arange(p.solver.seeds, dtype=jnp.uint32)
    y = suspension.initial_state(model, p, 0.0)
    road = RoadSignal(jnp.zeros(64), 1e-3, jnp.int32(0))
    vf = jax.make_jaxpr(lambda y: suspension.evaluate(model, 0.1, y, p, road, False)[0])(y)
    jax.clear_caches()  # the vector field's trace must not serve the program's
    t0 = time.perf_counter()
    traced = simulate.monte_carlo.trace(model, p, seeds, False, ())
    t1 = time.perf_counter()
    lowered = traced.lower()
    t2 = time.perf_counter()
    compiled = lowered.compile()
    t3 = time.perf_counter()
    jax.block_until_ready(compiled(p, seeds))  # warm
    t4 = time.perf_counter()
    run = jax.block_until_ready(compiled(p, seeds))
    t5 = time.perf_counter()
    return {
        "model": model, "program_equations": _equations(traced.jaxpr.jaxpr),
        "vector_field_equations": _equations(vf.jaxpr), "trace_s": t1 - t0, "lower_s": t2 - t1,
        "compile_s": t3 - t2, "run_s": t5 - t4, "first_run_s": t4 - t3,
        "steps": np.asarray(run.num_steps).tolist(),
        "rms_body_acc_m_s2": np.sqrt(np.asarray(run.mean_square["body_acc_m_s2"])).tolist(),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", nargs="+", default=["sf", "pf"], choices=["linear", "sf", "pf"])
    ap.add_argument("--flag", action="append", dest="flags",
                    help="an XLA_FLAGS setting to compare (repeat; --flag= for none), each in its own "
                         "process; default: this environment's XLA_FLAGS")
    ap.add_argument("--out", default=str(HERE / "results_compile_cost.json"))
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:  # one model under this process's XLA_FLAGS
        print(json.dumps(measure(args.child)))
        return 0
    rows = []
    for flags in args.flags or [os.environ.get("XLA_FLAGS", "")]:
        for model in args.models:
            env = dict(os.environ, XLA_FLAGS=flags)
            proc = subprocess.run([sys.executable, __file__, "--child", model], env=env,
                                  capture_output=True, text=True)
            if proc.returncode != 0:
                print(proc.stderr, file=sys.stderr)
                return proc.returncode
            rows.append({"xla_flags": flags or "(none)", **json.loads(proc.stdout.strip().splitlines()[-1])})
    base: dict[str, dict] = {}
    for r in rows:
        base.setdefault(r["model"], r)
        r["same_numbers"] = r["steps"] == base[r["model"]]["steps"] and (
            r["rms_body_acc_m_s2"] == base[r["model"]]["rms_body_acc_m_s2"])
    print(fmt_table(rows, [("xla_flags", "XLA_FLAGS", ""), ("model", "model", ""),
                           ("program_equations", "program eqns", "d"), ("vector_field_equations", "vf eqns", "d"),
                           ("trace_s", "trace s", ".2f"), ("lower_s", "lower s", ".2f"),
                           ("compile_s", "compile s", ".2f"), ("run_s", "run s", ".3f"),
                           ("same_numbers", "same steps and RMS as the first", "")]))
    print(f"\nwrote {write_json(args.out, {'overrides': OVERRIDES, 'rows': rows})}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
