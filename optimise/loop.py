"""The optimisation loop: projected optax steps on the augmented Lagrangian, batched over weights.

One loop serves both modes: a single design (a batch of one weight vector) and the Pareto front
(a batch of K weight vectors, every member optimised in the same vectorised call of the
compiled objective+gradient, on the same roads).

Per iteration k, for every member:

1. evaluate L, dL/du and the assessment at u_k (one call of the compiled function);
2. if L, its gradient or the solve is not finite / failed, **refuse the step**: say so, keep
   the optimiser state, and retry half-way between the last accepted point and u_k
   (`max_refusals` in a row stop the run with an error);
3. otherwise record the iterate, keep it as the best if it satisfies every constraint target
   and beats the best so far, update the multipliers, take the optax step and project onto the
   box.

The state after each iteration is plain NumPy, written atomically every `checkpoint_every`
iterations; `--resume` restores it bit for bit, so an interrupted run ends exactly where an
uninterrupted one would.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from atid_jax.errors import SolverError

from . import checkpoint
from .optimality import active_normals, first_order
from .problem import Problem
from .quasi_newton import QuasiNewton
from .settings import CONSTRAINTS, OBJECTIVE_TERMS, OptimiserSpec

__all__ = ["make_optimiser", "run_loop", "record", "Interrupted", "INNER_TOLERANCE_FRACTION"]

# the L-BFGS driver solves each inner problem to this fraction of optimiser.convergence_tolerance,
# so that the reported optimum passes the first-order check with a margin
INNER_TOLERANCE_FRACTION = 0.5
# multipliers that move by less than this (absolute) after a solved inner problem: converged
_LAM_STILL = 1e-9


class Interrupted(Exception):
    """Raised by the `stop_after` hook (tests) after the state of iteration k was checkpointed."""


def make_optimiser(spec: OptimiserSpec, iterations: int) -> optax.GradientTransformation | QuasiNewton:
    """The optax transformation, with an exponential learning-rate decay to final_learning_rate,
    or for method "lbfgs" the projected L-BFGS driver (`optimise.quasi_newton`), its first
    step `learning_rate` and its inner problems solved to half the convergence tolerance."""
    if spec.method == "lbfgs":
        return QuasiNewton(spec.learning_rate, INNER_TOLERANCE_FRACTION * spec.convergence_tolerance)
    steps = max(iterations - 1, 1)
    lr = optax.exponential_decay(spec.learning_rate, steps, spec.final_learning_rate / spec.learning_rate)
    if spec.method == "adam":
        return optax.adam(lr, b1=spec.beta1, b2=spec.beta2, eps=spec.eps)
    if spec.method == "adabelief":
        return optax.adabelief(lr, b1=spec.beta1, b2=spec.beta2, eps=spec.eps)
    return optax.sgd(lr, momentum=spec.beta1 or None)


_UNITS = {
    "motor_peak_torque": "N·m", "motor_rms_torque": "N·m", "motor_speed": "rad/s", "motor_power": "W",
    "working_space": "m", "tire_load": "N", "flywheel_realisable": "kg·m²", "flywheel_mass": "kg",
    "preload_friction": "N·m", "linear_damping": "1",
}


def _limit(problem: Problem, name: str, der: dict) -> float:
    s = problem.s
    lim = s.constraints.limits
    return {
        "motor_peak_torque": lim["motor_peak_torque_Nm"], "motor_rms_torque": lim["motor_rms_torque_Nm"],
        "motor_speed": lim["motor_speed_rad_s"], "motor_power": lim["motor_power_W"],
        "working_space": lim["working_space_m"],
        "tire_load": der.get("static_tire_load_N", math.nan),
        "flywheel_realisable": s.flywheel.min_inertia_kgm2, "flywheel_mass": s.flywheel.mass_limit_kg,
        "preload_friction": der.get("min_static_friction_Nm", math.nan),
        "linear_damping": lim["min_damping_ratio"],
    }[name]


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def record(problem: Problem, aux: dict, i: int, w: np.ndarray) -> dict:
    """JSON-ready assessment of batch member i (design, objective, margins, metrics)."""
    pick = lambda v: np.asarray(v)[i]
    der = {k: float(pick(v)) for k, v in aux["derived"].items()}
    margins = pick(aux["margins"])
    values = pick(aux["values"])
    cons, cvals = {}, {}
    for j, name in enumerate(problem.constraints):
        cons[name] = _f(margins[j])
        cvals[name] = {
            "margin": _f(margins[j]), "target": float(problem.safety[j]), "value": _f(values[j]),
            "limit": _f(_limit(problem, name, der)), "unit": _UNITS[name], "rule": CONSTRAINTS[name][0],
        }
    terms = pick(aux["terms"])
    return {
        "design": problem.space.as_dict(pick(aux["x"])),
        "objective": _f(np.dot(terms, w)),
        "terms": {k: _f(t) for k, t in zip(OBJECTIVE_TERMS, terms, strict=True)},
        "constraints": cons,
        "constraint_details": cvals,
        "metrics": {k: _f(pick(v)) for k, v in {**aux["stats"], **aux["peaks"]}.items()},
        "derived": der,
        "ok": bool(pick(aux["ok"])),
    }


def _with_gradient(rec: dict, problem: Problem, u, grad, lam_plus, margins) -> dict:
    """`rec` with what the first-order check (`optimise.optimality`) needs: the iterate u, the
    gradient of the augmented Lagrangian there (the loop's own), the multiplier estimates
    lam+ = max(0, lam - rho (g - d)), the margins minus their targets, the relations' margins."""
    slack = np.asarray(margins) - problem.safety
    rel = [problem.constraints.index(c) for c in problem.analytic]
    rec.update(u=[float(v) for v in u], lagrangian_gradient_u=[float(v) for v in grad],
               multipliers=[float(v) for v in lam_plus], margins_minus_targets=[float(v) for v in slack],
               relation_margins=[float(np.asarray(margins)[j]) for j in rel])
    return rec


def _nan_aux(_last, K: int, problem: Problem) -> dict:
    """A stand-in assessment (all NaN, not ok) for a batch whose evaluation raised."""
    n, m = problem.space.size, len(problem.constraints)
    nan = lambda *shape: np.full(shape, np.nan)
    from .problem import PEAKS, STATS

    return {
        "objective": nan(K), "terms": nan(K, len(OBJECTIVE_TERMS)), "margins": nan(K, m),
        "values": nan(K, m), "stats": {k: nan(K) for k in STATS}, "peaks": {k: nan(K) for k in PEAKS},
        "derived": {}, "ok": np.zeros(K, dtype=bool), "x": nan(K, n), "penalty": nan(K),
    }


def first_order_record(problem: Problem, initial: dict | None, optimum: dict | None,
                       feasible: bool = True) -> dict | None:
    """`optimise.optimality.first_order` of `optimum` against `initial`, from the gradients
    the loop evaluated there (None when a record is missing)."""
    spec = problem.s.optimiser
    jac = (lambda u: problem.relations_at(u)[1]) if problem.analytic else None  # noqa: E731
    return first_order(initial, optimum, feasible, spec.convergence_tolerance, spec.active_margin, jac,
                       problem.constraints)


def first_order_passes(problem: Problem, initial: dict | None, optimum: dict | None) -> bool:
    """Does the feasible record `optimum` pass the first-order check?"""
    if optimum is None:
        return False
    check = first_order_record(problem, initial, optimum)
    return bool(check and check["converged"])


def _fresh_state(problem: Problem, weights: np.ndarray, opt) -> tuple[dict, Any]:
    K = weights.shape[0]
    u0 = np.tile(problem.space.u0(), (K, 1))
    m = len(problem.constraints)
    state = {
        "iteration": 0, "u": u0, "u_prev": u0.copy(), "lam": np.zeros((K, m)),
        "rho": float(problem.s.constraints.penalty), "refusals": np.zeros(K, dtype=np.int64),
        "best_u": u0.copy(), "best_objective": np.full(K, np.inf), "best_iteration": np.full(K, -1),
        "closest_u": u0.copy(), "closest_violation": np.full(K, np.inf),
        "closest_objective": np.full(K, np.inf), "weights": weights, "history": [],
        "records": {"initial": None, "best": [None] * K, "closest": [None] * K},
    }
    if isinstance(opt, QuasiNewton):
        return state, opt.init(u0)
    opt_state = jax.tree_util.tree_map(np.asarray, opt.init(jnp.asarray(u0)))
    return state, opt_state


def run_loop(
    problem: Problem,
    weights: np.ndarray,
    iterations: int,
    out_dir: Path,
    *,
    mode: str,
    resume: bool,
    log: Callable[[str], None] = print,
    progress: bool = True,
    stop_after: int | None = None,
) -> tuple[dict, dict]:
    """Run (or resume) the loop; returns (final state, timing)."""
    from tqdm.auto import tqdm

    s = problem.s
    opt = make_optimiser(s.optimiser, iterations)
    quasi_newton = isinstance(opt, QuasiNewton)
    ckpt = Path(out_dir) / checkpoint.CHECKPOINT_NAME
    digest = s.digest()
    state, opt_state = _fresh_state(problem, weights, opt)
    if resume and ckpt.exists():
        state, opt_state = checkpoint.load(ckpt, opt_state, digest, mode)
        if not np.array_equal(state["weights"], weights):
            raise SolverError(f"the checkpoint {ckpt} holds other weight vectors than this run")
        log(f"resuming from {ckpt} at iteration {state['iteration']} of {iterations}")
    elif resume:
        log(f"--resume: no checkpoint in {out_dir}; starting from the initial design")
    elif ckpt.exists():
        log(f"note: {ckpt} exists and is ignored (pass --resume to continue it); starting again")

    @jax.jit
    def update(grads, opt_state, u, ok):
        grads = jnp.where(ok[:, None], grads, 0.0)
        upd, new_state = opt.update(grads, opt_state, u)
        new_u = jnp.clip(u + upd, 0.0, 1.0)
        keep = lambda new, old: (
            jnp.where(ok.reshape((-1,) + (1,) * (new.ndim - 1)), new, old)
            if getattr(new, "ndim", 0) >= 1 and new.shape[0] == ok.shape[0] else new
        )
        return new_u, jax.tree_util.tree_map(keep, new_state, opt_state)

    def normals(_i: int, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The active constraint normals at u and their margins, as the first-order check sees them."""
        margins, jac = problem.relations_at(u) if problem.analytic else (np.zeros(0), None)
        return active_normals(u, margins, jac, s.optimiser.active_margin)[:2]

    K = weights.shape[0]
    W = jnp.asarray(weights)
    safety = problem.safety
    roads, base = problem.roads, problem.base
    timing = {"compile_s": 0.0, "iterations_s": 0.0}

    t0 = time.perf_counter()
    vg = problem.compiled_value_and_grad(state["u"], state["lam"], state["rho"], W)
    timing["compile_s"] = time.perf_counter() - t0
    log(f"compiled the objective + gradient ({K} design(s) x {len(s.seeds) if s.engine == 'time' else 1} "
        f"road(s), model {s.model!r}, engine {s.engine!r}) in {timing['compile_s']:.1f} s")

    bar = tqdm(total=iterations, initial=state["iteration"], desc=f"optimise[{mode}]", unit="it",
               disable=not progress, dynamic_ncols=True)
    t_it = time.perf_counter()
    try:
        while state["iteration"] < iterations:
            k = state["iteration"]
            raised = None
            try:
                (L, aux), grads = vg(jnp.asarray(state["u"]), jnp.asarray(state["lam"]),
                                     jnp.asarray(state["rho"], dtype=jnp.float64), W, roads, base)
                L, grads = np.asarray(L), np.asarray(grads)
                aux = jax.tree_util.tree_map(np.asarray, aux)
            except jax.errors.JaxRuntimeError as exc:
                # e.g. a linear solve inside the implicit solver's adjoint met a non-finite value:
                # the whole batch has no usable value or gradient
                raised = str(exc).strip().splitlines()[-1][:300] if str(exc).strip() else type(exc).__name__
                if k == 0:
                    raise SolverError(f"the initial design cannot be evaluated: the solve raised: {raised}") from None
                L = np.full(K, np.nan)
                grads = np.full_like(state["u"], np.nan)
                aux = _nan_aux(state["history"][-1] if state["history"] else None, K, problem)
            ok = aux["ok"] & np.isfinite(L) & np.all(np.isfinite(grads), axis=1)
            new = {key: (v.copy() if isinstance(v, np.ndarray) else v) for key, v in state.items()}
            new["history"] = list(state["history"])
            new["records"] = {"initial": state["records"]["initial"], "best": list(state["records"]["best"]),
                              "closest": list(state["records"]["closest"])}
            # multiplier estimates at u_k (the loop's update below; the first-order record)
            lam_plus = np.maximum(0.0, state["lam"] - state["rho"] * (aux["margins"] - safety[None, :]))
            if k == 0:
                new["records"]["initial"] = _with_gradient(record(problem, aux, 0, weights[0]), problem,
                                                           state["u"][0], grads[0], lam_plus[0],
                                                           aux["margins"][0])
                if not ok.all():
                    bad = record(problem, aux, int(np.argmin(ok)), weights[0])
                    raise SolverError(
                        "the initial design gives a non-finite objective or gradient, or a failed solve; "
                        f"nothing to backtrack to. Initial assessment: {bad['metrics']} "
                        f"(check the solver settings and the [design] init values)"
                    )
            margins = aux["margins"]
            feasible = np.all(margins >= safety[None, :] - s.constraints.feasibility_tolerance - 1e-12, axis=1) & ok
            viol = np.max(np.maximum(0.0, safety[None, :] - margins), axis=1, initial=0.0)
            objective = np.einsum("kt,kt->k", aux["terms"], weights)
            for i in range(K):
                if not ok[i]:
                    what = (f"the solve raised: {raised}" if raised else
                            "failed solve" if not aux["ok"][i] else
                            "non-finite objective" if not np.isfinite(L[i]) else "non-finite gradient")
                    new["refusals"][i] += 1
                    msg = (f"iteration {k}: step refused for design {i} ({what}); retrying half-way "
                           f"back to the last accepted design (refusal {new['refusals'][i]} of "
                           f"{s.optimiser.max_refusals} allowed in a row)")
                    (bar.write if progress else log)(msg)
                    if new["refusals"][i] > s.optimiser.max_refusals:
                        raise SolverError(
                            f"{msg}: too many refusals in a row; the design space may contain designs "
                            f"the solver cannot integrate (tighten the solver or the [design] boxes)"
                        )
                    new["u"][i] = state["u_prev"][i] + 0.5 * (state["u"][i] - state["u_prev"][i])
                    continue
                new["refusals"][i] = 0
                if (viol[i], objective[i]) < (state["closest_violation"][i], state["closest_objective"][i]):
                    new["closest_violation"][i] = viol[i]
                    new["closest_objective"][i] = objective[i]
                    new["closest_u"][i] = state["u"][i]
                    new["records"]["closest"][i] = _with_gradient(
                        record(problem, aux, i, weights[i]), problem, state["u"][i], grads[i], lam_plus[i],
                        margins[i])
                if feasible[i] and objective[i] < state["best_objective"][i]:
                    new["best_objective"][i] = objective[i]
                    new["best_iteration"][i] = k
                    new["best_u"][i] = state["u"][i]
                    new["records"]["best"][i] = _with_gradient(
                        record(problem, aux, i, weights[i]), problem, state["u"][i], grads[i], lam_plus[i],
                        margins[i])
                if not quasi_newton:  # every iteration; the L-BFGS driver once an inner problem is solved
                    new["lam"][i] = np.maximum(0.0, state["lam"][i] - state["rho"] * (margins[i] - safety))
                new["u_prev"][i] = state["u"][i]
            if quasi_newton:
                u_next, opt_next = opt.step(opt_state, np.asarray(state["u"]), L, grads, ok, normals)
                solved = [i for i in range(K) if opt_next["inner_done"][i]]
                moved = []
                for i in solved:
                    lam_i = np.maximum(0.0, state["lam"][i] - state["rho"] * (margins[i] - safety))
                    if np.max(np.abs(lam_i - state["lam"][i]), initial=0.0) > _LAM_STILL:
                        new["lam"][i] = lam_i
                        moved.append(i)
                opt_next = opt.reanchor(opt_next, moved)
                still = [i for i in solved if i not in moved]
                u_next, opt_next = opt.resume(opt_next, still, u_next)
                stalled = len(still) == K and all(opt_next["stalled"][i] for i in still)
                u_next = np.asarray(problem.project(jnp.asarray(u_next), base))
                for i in range(K):
                    new["u"][i] = u_next[i]
            else:
                stalled = False
                u_next, opt_next = update(jnp.asarray(grads), opt_state, jnp.asarray(state["u"]), jnp.asarray(ok))
                u_next = np.asarray(problem.project(u_next, base))
                opt_next = jax.tree_util.tree_map(np.asarray, opt_next)
                for i in range(K):
                    if ok[i]:
                        new["u"][i] = u_next[i]
            step = np.linalg.norm(new["u"] - state["u"], axis=1)
            gnorm = np.linalg.norm(np.where(ok[:, None], grads, np.nan), axis=1)
            # penalty growth: when the worst violation did not shrink by 10 %
            prev_viol = state["history"][-1]["max_violation"] if state["history"] else None
            if prev_viol is not None and s.constraints.penalty_growth > 1.0 and not quasi_newton:
                pv = np.asarray(prev_viol if isinstance(prev_viol, list) else [prev_viol], dtype=float)
                if np.any(viol > 0.9 * np.nan_to_num(pv, nan=np.inf)) and np.any(viol > 0):
                    new["rho"] = min(state["rho"] * s.constraints.penalty_growth, s.constraints.penalty_max)
            one = lambda a: (_f(a[0]) if K == 1 else [_f(v) for v in a])
            # a refused evaluation (failed solve, non-finite value, raised) leaves no number in the history
            objective = np.where(ok, objective, np.nan)
            L = np.where(ok, L, np.nan)
            margins = np.where(ok[:, None], margins, np.nan)
            viol = np.where(ok, viol, np.nan)
            x_eval = np.asarray(problem.space.to_physical(state["u"]))
            new["history"].append({
                "iteration": k,
                "objective": one(objective),
                "lagrangian": one(L),
                "gradient_norm": one(gnorm),
                "step": one(step),
                "max_violation": one(viol),
                "feasible": bool(feasible[0]) if K == 1 else [bool(v) for v in feasible],
                "refused": (not bool(ok[0])) if K == 1 else [not bool(v) for v in ok],
                "rho": state["rho"],
                "design": (problem.space.as_dict(x_eval[0]) if K == 1
                           else [problem.space.as_dict(x_eval[i]) for i in range(K)]),
                "margins": ({c: _f(margins[0][j]) for j, c in enumerate(problem.constraints)} if K == 1
                            else [{c: _f(margins[i][j]) for j, c in enumerate(problem.constraints)}
                                  for i in range(K)]),
            })
            new["iteration"] = k + 1
            state, opt_state = new, opt_next
            bar.update(1)
            j_now = np.min(np.where(ok, objective, np.inf))
            bar.set_postfix_str(
                f"J={j_now:.4f} viol={np.max(viol):.3g} best={np.min(state['best_objective']):.4f}"
            )
            done = state["iteration"]
            if done % s.optimiser.checkpoint_every == 0 or done == iterations:
                checkpoint.save(ckpt, state, opt_state, digest, mode)
            if quasi_newton and all(first_order_passes(problem, state["records"]["initial"], rec)
                                    for rec in state["records"]["best"]):
                checkpoint.save(ckpt, state, opt_state, digest, mode)
                log(f"converged after {done} evaluations: the optimum passes the first-order check")
                break
            if stalled:
                checkpoint.save(ckpt, state, opt_state, digest, mode)
                log(f"stopped after {done} evaluations: no decrease found from the last accepted design, whose "
                    f"multipliers no longer move (stationary to the resolution of the objective)")
                break
            if stop_after is not None and done >= stop_after and done < iterations:
                # simulates a crash: only the last periodic checkpoint survives
                raise Interrupted(f"stopped after iteration {done} (test hook)")
    except KeyboardInterrupt:
        checkpoint.save(ckpt, state, opt_state, digest, mode)
        bar.close()
        log(f"interrupted after iteration {state['iteration']}; state saved to {ckpt} "
            f"(continue with --resume)")
        raise
    finally:
        bar.close()
    timing["iterations_s"] = time.perf_counter() - t_it
    return state, timing
