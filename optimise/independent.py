"""An independent check of an optimum: SciPy's SLSQP with its own finite differences on the same
common-random-number problem, from the values alone (no derivative of the project's).

SciPy minimises J(u) over the normalised box u in [0, 1]^n subject to every enabled constraint
at its target, ``g_j(u) - d_j >= 0`` (the statistical margins at the safety margin d, the
declared relations at 0). J and the margins come from one compiled, value-only program of
`Problem.assess` on the optimisation roads. Its gradients are SciPy's forward differences
with the step `FD_STEP` in u: far above the objective's jitter from the adaptive steps (about
1e-8 of J at rtol 1e-7, docs/optimisation.md) and far below the scale on which J curves.

`compare` reports the two optima side by side: the relative objective difference and, per
variable, the distance in fractions of its box (the issue's bounds: 0.5 % and 2 %).
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import minimize

from .problem import Problem

__all__ = ["FD_STEP", "scipy_optimum", "compare"]

FD_STEP = 1e-4  # forward-difference step in u (a fraction of each box)


def scipy_optimum(problem: Problem, u0: np.ndarray | None = None, max_iterations: int = 100) -> dict:
    """SLSQP from `u0` (default: the initial design). Returns {"u", "objective", "margins",
    "success", "message", "evaluations", "wall_s"}."""
    w = jnp.asarray(problem.weights()[0])
    safety = np.asarray(problem.safety)
    start = problem.space.u0() if u0 is None else np.asarray(u0, dtype=float)

    def values(u):
        aux = problem.assess(u, w, problem.roads, problem.base)
        return jnp.concatenate([aux["objective"][None], aux["margins"]]), aux["ok"]

    program = jax.jit(values).lower(jnp.asarray(start)).compile()
    cache: dict[tuple, np.ndarray] = {}

    def at(u):
        key = tuple(np.round(np.asarray(u, dtype=float), 15))
        if key not in cache:
            v, ok = program(jnp.asarray(u, dtype=jnp.float64))
            if not bool(ok):
                raise RuntimeError(f"the value program failed at u = {list(u)}")
            cache[key] = np.asarray(v)
        return cache[key]

    t0 = time.perf_counter()
    constraints = [{"type": "ineq", "fun": lambda u: at(u)[1:] - safety}] if safety.size else []
    sol = minimize(lambda u: at(u)[0], start, method="SLSQP", bounds=[(0.0, 1.0)] * start.size,
                   constraints=constraints,
                   options={"eps": FD_STEP, "ftol": 1e-10, "maxiter": max_iterations})
    v = at(sol.x)
    return {"u": np.asarray(sol.x), "objective": float(v[0]), "margins": v[1:] - safety, "success": bool(sol.success),
            "message": str(sol.message), "evaluations": len(cache), "wall_s": time.perf_counter() - t0}


def compare(problem: Problem, optimum: dict, reference: dict) -> dict:
    """The optimiser's `optimum` (a result.json "optimum" record) against `reference` (from
    `scipy_optimum`): relative objective difference and per-variable box distance."""
    names = problem.space.names
    x = np.asarray([optimum["design"][n] for n in names], dtype=float)
    u = np.asarray(problem.space.to_unit(jnp.asarray(x)))
    return {
        "objective": optimum["objective"], "reference_objective": reference["objective"],
        "objective_difference": abs(optimum["objective"] - reference["objective"]) / abs(reference["objective"]),
        "box_distance": {n: float(abs(a - b)) for n, a, b in zip(names, u, reference["u"], strict=True)},
    }
