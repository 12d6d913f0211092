"""Time-domain engine: diffrax solve of the quarter car, vmapped over road seeds and parameters.

One compiled program per (model, static config): `monte_carlo` jit-compiles once and is reused
for every call with the same model and static settings; parameter sweeps vmap over a batch of
`Params` leaves instead of recompiling per value.

Solver health: every solve runs with ``throw=False``; `check` turns a failed result code or a
non-finite output into a `SolverError` naming the model, the parameters and the simulated time.
"""

from __future__ import annotations

import functools
import math
import time
from typing import NamedTuple

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from . import road as road_mod
from .errors import SolverError
from .metrics import per_seed_metrics
from .params import Params, Solver
from .suspension import Quantities, evaluate, initial_state

__all__ = [
    "CHANNELS",
    "Run",
    "make_solver",
    "save_times",
    "solve",
    "roads_for_seeds",
    "monte_carlo",
    "check",
    "run_monte_carlo",
]

CHANNELS = Quantities._fields

_SOLVERS = {
    "tsit5": dfx.Tsit5,
    "dopri5": dfx.Dopri5,
    "dopri8": dfx.Dopri8,
    "kvaerno3": dfx.Kvaerno3,
    "kvaerno5": dfx.Kvaerno5,
    "kencarp4": dfx.KenCarp4,
}


def make_solver(s: Solver) -> tuple[dfx.AbstractSolver, dfx.PIDController]:
    """The diffrax solver and step-size controller named by the config."""
    solver = _SOLVERS[s.method]()
    return solver, dfx.PIDController(rtol=s.rtol, atol=s.atol)


def save_times(s: Solver) -> np.ndarray:
    """Output sample times after the transient, s."""
    n = int(math.floor((s.duration_s - s.transient_s) * s.save_rate_hz + 1e-9))
    return s.transient_s + np.arange(1, n + 1) / s.save_rate_hz


class Run(NamedTuple):
    """Saved channels (each (..., n_times)) and solver diagnostics for one batch of solves."""

    channels: dict[str, Array]
    result: Array  # diffrax RESULTS code per solve (0 = success)
    num_steps: Array


def solve(model: str, p: Params, road: road_mod.RoadSignal, exact: bool = False) -> Run:
    """One solve: road of one seed, one parameter set. Pure and jittable."""
    s = p.solver
    solver, controller = make_solver(s)
    ts = jnp.asarray(save_times(s))

    def field(t, y, args):
        return evaluate(model, t, y, p, road, exact)[0]

    def out(t, y, args):
        return evaluate(model, t, y, p, road, exact)[1]._asdict()

    sol = dfx.diffeqsolve(
        dfx.ODETerm(field),
        solver,
        t0=0.0,
        t1=s.duration_s,
        dt0=1e-4,
        y0=initial_state(model, p, road.elevation(0.0)),
        saveat=dfx.SaveAt(ts=ts, fn=out),
        stepsize_controller=controller,
        max_steps=s.max_steps,
        throw=False,
    )
    return Run(sol.ys, sol.result._value, sol.stats["num_steps"])


def roads_for_seeds(p: Params, seeds: Array) -> road_mod.RoadSignal:
    """A batch of roads, one per integer seed (reproducible bit for bit)."""
    dur = p.solver.duration_s
    return jax.vmap(lambda sd: road_mod.generate(jax.random.key(sd), p.road, dur))(seeds)


@functools.partial(jax.jit, static_argnames=("model", "exact"))
def monte_carlo(model: str, p: Params, seeds: Array, exact: bool = False) -> Run:
    """Solve every seed of `seeds` (vmapped). Compiled once per model and static config.

    `jax.jit` (not `eqx.filter_jit`) on purpose: every numeric leaf of `p`, Python floats
    included, is traced, so new parameter values reuse the compiled program."""
    roads = roads_for_seeds(p, seeds)
    return jax.vmap(lambda r: solve(model, p, r, exact))(roads)


def check(run: Run, model: str, p: Params, what: str = "") -> None:
    """Raise `SolverError` if any solve failed or produced non-finite output."""
    result = np.asarray(run.result)
    bad_code = result != 0
    finite = np.ones(result.shape, dtype=bool)
    first_bad_t = []
    ts = save_times(p.solver)
    for ch in run.channels.values():
        arr = np.asarray(ch)
        ok = np.isfinite(arr)
        finite &= ok.all(axis=-1)
    if bad_code.any() or not finite.all():
        idx = np.argwhere(bad_code | ~finite)[0]
        arr = np.asarray(run.channels["body_acc_m_s2"])[tuple(idx)]
        nonfinite = np.flatnonzero(~np.isfinite(arr))
        t_fail = float(ts[nonfinite[0]]) if nonfinite.size else float("nan")
        first_bad_t.append(t_fail)
        reason = {
            0: "non-finite state",
            1: "max_steps reached (solver.max_steps = %d)" % p.solver.max_steps,
        }.get(int(result[tuple(idx)]), f"diffrax result code {int(result[tuple(idx)])}")
        from .params import as_dict

        pars = as_dict(p)
        key = {k: pars[k] for k in ("screw", "gear", "control")}
        raise SolverError(
            f"solve failed for model {model!r}{' ' + what if what else ''} at batch index "
            f"{idx.tolist()}: {reason}, first bad output near t = {t_fail:.4g} s "
            f"(of {p.solver.duration_s:g} s); parameters: {key}. Try a tighter or different "
            f"solver (solver.method), larger solver.max_steps, or check the parameter values."
        )


class MonteCarloResult(NamedTuple):
    metrics: dict[str, np.ndarray]  # per seed
    run: Run
    seeds: np.ndarray
    compile_s: float
    run_s: float


_COMPILED: dict = {}


def _compiled_monte_carlo(model: str, p: Params, seeds: Array, exact: bool):
    """AOT-compiled `monte_carlo`, cached on everything that shapes the program (model,
    static config, leaf shapes and dtypes), so parameter values never trigger a recompile."""
    leaves, treedef = jax.tree_util.tree_flatten(p)
    key = (model, treedef, tuple(jnp.shape(x) for x in leaves),
           tuple(jnp.result_type(x) for x in leaves), seeds.shape, exact)
    if key not in _COMPILED:
        t0 = time.perf_counter()
        compiled = monte_carlo.lower(model, p, seeds, exact).compile()
        _COMPILED[key] = (compiled, time.perf_counter() - t0)
        return compiled, _COMPILED[key][1]
    return _COMPILED[key][0], 0.0


def run_monte_carlo(model: str, p: Params, seeds=None, exact: bool = False) -> MonteCarloResult:
    """Compile (timed; 0 when reused), run (timed), check health, compute per-seed metrics."""
    if seeds is None:
        seeds = np.arange(p.solver.first_seed, p.solver.first_seed + p.solver.seeds)
    seeds = jnp.asarray(seeds, dtype=jnp.uint32)
    compiled, compile_s = _compiled_monte_carlo(model, p, seeds, exact)
    t1 = time.perf_counter()
    run = compiled(p, seeds)  # static model and exact are baked into the executable
    jax.block_until_ready(run)
    t2 = time.perf_counter()
    check(run, model, p)
    m = {k: np.asarray(v) for k, v in per_seed_metrics(run.channels).items()}
    return MonteCarloResult(m, run, np.asarray(seeds), compile_s, t2 - t1)
