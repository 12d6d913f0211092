"""Are the gradients through the solve right? JAX (reverse and forward mode) vs central FD.

The benchmark objective of `gradients.py` (sf, 6 log-design variables, common random roads) is
differentiated with diffrax's default reverse mode and with forward mode (`jax.jacfwd` with
`diffrax.ForwardMode`), for an explicit (tsit5) and an implicit (kvaerno5) solver at the same
tolerance, and compared with central finite differences at two step sizes (their agreement
bounds the FD error). Writes benchmarks/results_gradient_check.json.

Why it matters: diffrax differentiates the discrete solve with its step sizes frozen. An
explicit solver whose steps sit on the stability limit of a stiff mode stays bounded only
through the step-size controller's feedback; the frozen-step tangent has none, and grows along
the stiff mode at every step slightly outside the stability region. The implicit (L-stable)
solver has no such limit.

    python benchmarks/gradient_check.py              # 4 seeds x 3 s, rtol 1e-6 (~5 min on 2 cores)
    python benchmarks/gradient_check.py --quick      # 2 seeds x 1 s
"""

from __future__ import annotations

import argparse
import sys
import types
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import diffrax as dfx  # noqa: E402
import gradients as g  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _util import HERE, fmt_table, write_json  # noqa: E402

from atid_jax import simulate  # noqa: E402

FD_STEPS = (1e-3, 1e-4)  # in u = log x


def check(method: str, args) -> dict:
    ns = types.SimpleNamespace(method=method, rtol=args.rtol, atol=args.atol, transient=0.5,
                               max_steps=args.max_steps, save_rate=200.0, set=[], config=None)
    p = g.params_for(ns, args.duration)
    roads = simulate.roads_for_seeds(p, jnp.arange(args.seeds, dtype=jnp.uint32))
    J, _, u0 = g.make_objective(p, roads, (1.0, 300.0))
    J_fwd, _, _ = g.make_objective(p, roads, (1.0, 300.0), adjoint=dfx.ForwardMode())
    Jc = jax.jit(J)
    rev = np.asarray(jax.jit(jax.grad(J))(u0))
    fwd = np.asarray(jax.jit(jax.jacfwd(J_fwd))(u0))
    fd = {}
    for h in FD_STEPS:
        col = []
        for i in range(u0.size):
            e = jnp.zeros_like(u0).at[i].set(h)
            col.append((float(Jc(u0 + e)) - float(Jc(u0 - e))) / (2 * h))
        fd[h] = np.asarray(col)
    a, b = fd[FD_STEPS[0]], fd[FD_STEPS[-1]]
    return {"method": method, "variables": list(g.VARIABLES), "reverse": rev, "forward": fwd,
            "fd": {str(h): v for h, v in fd.items()},
            "fd_spread": float(np.max(np.abs(a - b)) / np.max(np.abs(b)))}


def score(rows: list[dict]) -> dict:
    """Compare every AD gradient with the cleanest FD gradient of all methods (the same objective:
    the methods' solutions differ by their solver errors, <= 2e-7 relative at rtol 1e-6).

    An implicit solver's FD is noisy (its step sequence changes with the perturbation: an error
    ~ rtol / h), an explicit solver's much less (its steps are set by stability), so the FD of
    the method with the smallest spread between its two step sizes is the reference."""
    best = min(rows, key=lambda r: r["fd_spread"])
    ref = np.asarray(best["fd"][str(FD_STEPS[0])])
    scale = float(np.max(np.abs(ref)))
    for r in rows:
        r["reverse_error"] = float(np.max(np.abs(np.asarray(r["reverse"]) - ref)) / scale)
        r["forward_error"] = float(np.max(np.abs(np.asarray(r["forward"]) - ref)) / scale)
    return {"method": best["method"], "h": FD_STEPS[0], "fd_spread": best["fd_spread"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", nargs="+", default=["tsit5", "kvaerno5"])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--rtol", type=float, default=1e-6)
    ap.add_argument("--atol", type=float, default=1e-8)
    ap.add_argument("--max-steps", type=int, default=400_000)
    ap.add_argument("--quick", action="store_true", help="2 seeds x 1 s")
    ap.add_argument("--out", default=str(HERE / "results_gradient_check.json"))
    args = ap.parse_args(argv)
    if args.quick:
        args.seeds, args.duration = 2, 1.0
    rows = [check(m, args) for m in args.methods]
    ref = score(rows)
    print(f"sf, {args.seeds} seeds x {args.duration:g} s, rtol {args.rtol:g}: max |g - g_FD| / max |g_FD|, "
          f"g_FD = central FD of {ref['method']} with h = {ref['h']:g} (spread vs h = {FD_STEPS[-1]:g}: "
          f"{ref['fd_spread']:.1e}); FD spread = max |FD(h={FD_STEPS[0]:g}) - FD(h={FD_STEPS[-1]:g})| / max |g|")
    print(fmt_table(rows, [("method", "method", ""), ("reverse_error", "reverse mode", ".1e"),
                           ("forward_error", "forward mode", ".1e"), ("fd_spread", "FD spread", ".1e")]))
    write_json(args.out, {"settings": vars(args), "reference": ref, "rows": rows})
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
