"""The projected L-BFGS driver of the optimiser (`optimise.quasi_newton`) on problems whose
box-constrained minimum is known independently (solved from its KKT conditions, or by
construction)."""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from optimise.optimality import active_normals
from optimise.quasi_newton import QuasiNewton

MARGIN = 1e-2  # optimiser.active_margin's default


def _bounds_only(_i, u):
    return active_normals(u, np.zeros(0), None, MARGIN)[:2]


def _drive(f, u0, evaluations: int, tolerance: float):
    """Run the driver as `optimise.loop` does (one member, no constraints but the box): returns
    (the final anchor, evaluations used, whether its inner problem was solved)."""
    qn = QuasiNewton(first_step=0.1, inner_tolerance=tolerance)
    st = qn.init(np.asarray([u0], dtype=float))
    u = np.asarray([u0], dtype=float)
    for k in range(evaluations):
        val, grad = f(u[0])
        u, st = qn.step(st, u, np.array([val]), grad[None, :], np.array([True]), _bounds_only)
        if st["inner_done"][0]:
            if st["updates"][0] >= 20:  # the tolerance schedule has reached `tolerance` (0.1 x 0.3^20 < 1e-9)
                return st["anchor_u"][0], k + 1, True
            u, st = qn.resume(st, [0], u)
    return st["anchor_u"][0], evaluations, False


def test_the_box_constrained_minimum_of_a_quadratic_is_found():
    """n = 6, a random SPD Hessian with condition number 100, its unconstrained minimum outside
    the box in three coordinates. Reference: the KKT point of the active set SciPy's L-BFGS-B
    finds, solved exactly (free coordinates from A_ff (u_f - c_f) = -A_fa (u_a - c_a)), its
    multipliers checked for sign. The driver ends within 1e-7 of it."""
    rng = np.random.default_rng(7)
    q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    A = q @ np.diag(np.geomspace(1.0, 100.0, 6)) @ q.T
    c = np.array([1.4, -0.3, 0.5, 0.2, 1.1, 0.6])
    f = lambda u: (0.5 * (u - c) @ A @ (u - c), A @ (u - c))  # noqa: E731
    scipy = minimize(lambda u: f(u)[0], np.full(6, 0.5), jac=lambda u: f(u)[1], method="L-BFGS-B",
                     bounds=[(0.0, 1.0)] * 6).x
    fixed = (scipy <= 1e-9) | (scipy >= 1.0 - 1e-9)
    exact = np.round(scipy, 0) * fixed
    fr = ~fixed
    exact[fr] = c[fr] - np.linalg.solve(A[np.ix_(fr, fr)], A[np.ix_(fr, fixed)] @ (exact[fixed] - c[fixed]))
    g = f(exact)[1]
    assert np.all((exact >= 0) & (exact <= 1)) and fixed.sum() == 3
    assert np.all(np.where(exact[fixed] == 0.0, g[fixed] > 0, g[fixed] < 0))  # KKT: the bounds hold it
    u, used, solved = _drive(f, np.full(6, 0.5), 200, 1e-9)
    print(f"quadratic: {used} evaluations, |u - u_exact| = {np.max(np.abs(u - exact)):.2e}")  # pytest -s
    assert solved and np.max(np.abs(u - exact)) < 1e-7


def test_rosenbrock_in_the_box_reaches_its_minimum():
    """Rosenbrock's valley, x = 4 u - 2 in [-2, 2]^2, minimum at u = (0.75, 0.75)."""
    def f(u):
        x, y = 4.0 * u - 2.0
        val = (1.0 - x) ** 2 + 100.0 * (y - x * x) ** 2
        grad = np.array([-2.0 * (1.0 - x) - 400.0 * x * (y - x * x), 200.0 * (y - x * x)]) * 4.0
        return val, grad

    u, used, solved = _drive(f, np.array([0.2, 0.9]), 400, 1e-9)
    print(f"rosenbrock: {used} evaluations, u = {u}")  # pytest -s
    assert solved and np.max(np.abs(u - 0.75)) < 1e-5


def test_a_refused_evaluation_halves_the_step_along_the_same_direction():
    qn = QuasiNewton(first_step=0.2, inner_tolerance=1e-6)
    f = lambda u: (float(np.sum((u - 0.9) ** 2)), 2.0 * (u - 0.9))  # noqa: E731
    u0 = np.array([[0.3, 0.4]])
    st = qn.init(u0)
    val, grad = f(u0[0])
    trial, st = qn.step(st, u0, np.array([val]), grad[None, :], np.array([True]), _bounds_only)
    again, st = qn.step(st, trial, np.array([np.nan]), np.full((1, 2), np.nan), np.array([False]), _bounds_only)
    np.testing.assert_allclose(again - u0, 0.5 * (trial - u0), rtol=1e-12)
    assert np.allclose(st["anchor_u"], u0)  # the refused design is never an anchor
