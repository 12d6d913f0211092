"""Cost per solver step against the simulated duration per seed, and against the save rate.

Probes the jump in cost per seed-second seen by `scaling.py` between 10 s and 20 s per seed: sf,
4 seeds, tsit5 (the config's solver), compiled once per shape, median of 3 calls after a warm
one; the steps are exactly proportional to the duration, so a change in wall time per step is a
change in the cost of one step. Writes benchmarks/results_duration_step_cost.json.

    python benchmarks/duration_step_cost.py        # ~4 min on 2 cores
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _util import HERE, compile_monte_carlo, fmt_table, median_time, write_json  # noqa: E402

from atid_jax.config import load_config  # noqa: E402

# (duration s, save Hz, solver.max_steps; None = the config's)
CASES = ((5.0, 500.0, None), (10.0, 500.0, None), (20.0, 500.0, None), (20.0, 500.0, 300_000),
         (20.0, 50.0, None), (40.0, 50.0, None))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--out", default=str(HERE / "results_duration_step_cost.json"))
    args = ap.parse_args(argv)
    seeds = jnp.arange(args.seeds, dtype=jnp.uint32)
    rows = []
    for dur, rate, max_steps in CASES:
        p = load_config(overrides=[f"solver.duration_s={dur}", "solver.transient_s=1.0",
                                   f"solver.save_rate_hz={rate}", 'solver.method="tsit5"']
                        + ([f"solver.max_steps={max_steps}"] if max_steps else []))
        compile_s, call = compile_monte_carlo("sf", p, seeds)
        t = median_time(call, repeats=3, warmup=1)
        steps = int(np.max(np.asarray(t.pop("result").num_steps)))
        wall = t["median_s"]
        rows.append({"duration_s": dur, "save_rate_hz": rate, "max_steps": p.solver.max_steps,
                     "seeds": args.seeds, "compile_s": compile_s,
                     "wall_median_s": wall, "cpu_median_s": t["cpu_median_s"], "steps": steps,
                     "us_per_step": wall / steps * 1e6, "ms_per_seed_s": wall / dur / args.seeds * 1e3})
        print(f"{dur:g} s at {rate:g} Hz, max_steps {p.solver.max_steps}: "
              f"{rows[-1]['us_per_step']:.2f} us per lockstep step", flush=True)
    print(fmt_table(rows, [("duration_s", "s / seed", "g"), ("save_rate_hz", "save Hz", "g"),
                           ("max_steps", "max_steps", "d"),
                           ("steps", "steps", "d"), ("wall_median_s", "wall s", ".3f"),
                           ("us_per_step", "us / step", ".2f"), ("ms_per_seed_s", "ms / seed-s", ".1f")]))
    write_json(args.out, {"settings": vars(args), "rows": rows})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
