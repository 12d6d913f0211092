"""First-order optimality (KKT) residual of a reported optimum, from the loop's own gradient.

The loop minimises, in the normalised coordinates u in [0, 1]^n, the augmented Lagrangian

    L_A(u) = J(u) + sum_j [max(0, lam_j - rho (g_j(u) - d_j))^2 - lam_j^2] / (2 rho)

(margins g_j, targets d_j). Its gradient, which the loop evaluates at every iterate, is

    grad L_A = grad J - sum_j lam+_j grad g_j,      lam+_j = max(0, lam_j - rho (g_j - d_j)),

i.e. the gradient of the Lagrangian with the first-order multiplier estimates lam+ (Bertsekas).
The remaining first-order conditions are those of the box and of the declared relations, which
the loop enforces by projection and which therefore carry no multiplier in L_A. With the active
set A (a bound or a declared relation whose margin, u_i or 1 - u_i for a bound, is
<= `active_margin`), whose
constraint normals a_k (e_i for u_i >= 0, -e_i for u_i <= 1, grad g_j for a relation) are the
rows of N, the **projected gradient** is

    r = grad L_A - N^T mu,      mu = argmin_{mu >= 0} |grad L_A - N^T mu|    (non-negative least squares)

With only bounds active this is grad L_A with the components that point out of an active bound
removed. KKT stationarity holds when r = 0; complementarity when every lam+_j (g_j - d_j) and
mu_k (margin_k) is 0. Everything is dimensionless (u is a fraction of each box, margins fractions of
their limits, J ~ 1). `converged`: the reported optimum is feasible, |r| / |r_0| (r_0: the same
at the initial design) <= tolerance and the largest |complementarity| <= tolerance.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.optimize import nnls

__all__ = ["active_normals", "projected_gradient", "first_order"]


def active_normals(u: np.ndarray, relation_margins: np.ndarray, relation_jacobian: np.ndarray | None,
                   active_margin: float) -> tuple[np.ndarray, np.ndarray, int]:
    """(N (a, n), margins (a,), number of bound rows) of the active constraints at u: the bounds,
    whose margins are u_i (lower) and 1 - u_i (upper) in the normalised coordinates, then the
    declared relations, each active when its margin is <= active_margin (rows: e_i, -e_i,
    d g_j / d u)."""
    u = np.asarray(u, dtype=float)
    n = u.size
    eye = np.eye(n)
    lower, upper = np.flatnonzero(u <= active_margin), np.flatnonzero(1.0 - u <= active_margin)
    rows = [eye[i] for i in lower] + [-eye[i] for i in upper]
    gaps = [float(u[i]) for i in lower] + [float(1.0 - u[i]) for i in upper]
    rel = np.asarray(relation_margins, dtype=float)
    for j in np.flatnonzero(rel <= active_margin):
        rows.append(np.asarray(relation_jacobian)[j])
        gaps.append(float(rel[j]))
    return np.array(rows, dtype=float).reshape(-1, n), np.array(gaps, dtype=float), len(lower) + len(upper)


def projected_gradient(grad: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(r, mu): r = grad - N^T mu with mu >= 0 minimising |r| (`scipy.optimize.nnls`)."""
    grad = np.asarray(grad, dtype=float)
    if normals.shape[0] == 0:
        return grad.copy(), np.zeros(0)
    mu, _ = nnls(normals.T, grad)
    return grad - normals.T @ mu, mu


def _residual(rec: dict, relation_jacobian: Callable[[np.ndarray], np.ndarray] | None,
              active_margin: float) -> dict:
    """Projected gradient and complementarity of one recorded iterate (see `first_order`)."""
    u = np.asarray(rec["u"], dtype=float)
    grad = np.asarray(rec["lagrangian_gradient_u"], dtype=float)
    g_rel = np.asarray(rec["relation_margins"], dtype=float)
    # the Jacobian of the declared relations only where one of them is active
    jac = relation_jacobian(u) if relation_jacobian is not None and np.any(g_rel <= active_margin) else None
    if jac is None:
        g_rel = g_rel[g_rel > active_margin]
    normals, gaps, n_bounds = active_normals(u, g_rel, jac, active_margin)
    r, mu = projected_gradient(grad, normals)
    lam = np.asarray(rec["multipliers"], dtype=float)
    slack = np.asarray(rec["margins_minus_targets"], dtype=float)
    comp = np.concatenate([lam * slack, mu * gaps])
    return {"norm": float(np.linalg.norm(r)), "vector": r.tolist(), "lam": lam.tolist(),
            "mu_relations": mu[n_bounds:].tolist(),
            "complementarity": float(np.max(np.abs(comp), initial=0.0)),
            "active_bounds": int(n_bounds), "active_relations": int(normals.shape[0] - n_bounds)}


def first_order(initial: dict | None, optimum: dict | None, feasible: bool, tolerance: float,
                active_margin: float, relation_jacobian: Callable[[np.ndarray], np.ndarray] | None = None,
                names: tuple[str, ...] = ()) -> dict | None:
    """The first-order optimality record of `optimum` (a loop record that carries its gradient,
    multipliers and margins), relative to `initial`; None when a record carries no gradient (a
    checkpoint of an older version).

    relation_jacobian(u) -> d g / d u (relations x n) of the declared relations (None: there are
    none); names: the constraint names, in the order of the multipliers."""
    if not all(r and r.get("lagrangian_gradient_u") is not None for r in (initial, optimum)):
        return None
    at_opt = _residual(optimum, relation_jacobian, active_margin)
    at_init = _residual(initial, relation_jacobian, active_margin)
    rel = at_opt["norm"] / at_init["norm"] if at_init["norm"] > 0 else float("inf")
    converged = bool(feasible and rel <= tolerance and at_opt["complementarity"] <= tolerance)
    return {
        "projected_gradient_norm": at_opt["norm"],
        "initial_projected_gradient_norm": at_init["norm"],
        "relative_projected_gradient": rel,
        "projected_gradient": at_opt["vector"],
        "complementarity": at_opt["complementarity"],
        "multipliers": dict(zip(names, at_opt["lam"], strict=False)),
        "active_bounds": at_opt["active_bounds"],
        "active_relations": at_opt["active_relations"],
        "relation_multipliers": at_opt["mu_relations"],
        "tolerance": tolerance,
        "active_margin": active_margin,
        "converged": converged,
    }
