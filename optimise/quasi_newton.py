r"""A projected L-BFGS step with a backtracking line search, one evaluation per loop iteration.

The objective of the optimiser is deterministic (common random roads) and smooth, in 5-9
normalised variables u in [0, 1]^n. A quasi-Newton direction reaches its optimum in far fewer
evaluations than Adam, which only scales the gradient. The loop (`optimise.loop`) evaluates the
augmented Lagrangian L(u) and its gradient at one design per iteration (the compiled
value-and-gradient, batched over the members of a Pareto front). This driver reads that result
and says where to evaluate next, so it is reverse communication: nothing here calls the model.

Per member:

* **anchor**: the last accepted design u_a, with L_a and g_a = grad L(u_a);
* **direction**: the active set at the anchor is that of the first-order check
  (`optimise.optimality`): the bounds and declared relations within `active_margin`, with the
  normals N. The projected gradient r = g_a - N^T mu (mu >= 0, non-negative least squares)
  splits off the normals that hold the design (mu > 0); P projects onto the null space of those,
  and the step c = -N_b^+ m_b moves the design onto them (m_b: their margins, u_i for a lower
  bound, 1 - u_i for an upper one). d = -P H P g_a, where H is the L-BFGS inverse Hessian of
  the last `MEMORY` pairs (s, y) (Nocedal & Wright, Algorithm 7.4, initial scaling
  gamma = s.y / y.y). When d is not a
  descent direction (g_a . d >= 0), the memory is dropped and d = -P g_a. The first direction
  and every one after a reset is scaled so that its largest component is `first_step` (a
  fraction of the box);
* **trial**: u_t = Pi(u_a + c + t d), with Pi the box clip followed by the loop's projection
  onto the declared relations, and t = 1, halved at each backtrack (the longest component of t d at
  most `MAX_STEP`);
* **acceptance** (Armijo): L(u_t) <= L_a + C1 g_a . (u_t - u_a). A failed or non-finite
  evaluation counts as a refusal and backtracks. Once accepted, the pair (s, y) = (u_t - u_a,
  g_t - g_a) enters the memory when its curvature s.y is positive. After `MAX_BACKTRACKS` the
  memory is dropped and the step restarts from steepest descent; when that direction too finds
  no decrease after `MAX_STALL_BACKTRACKS` more halvings, the anchor counts as stationary
  (`stalled`: solved to the resolution of the objective).

**Inner convergence**: once |r| at the anchor is at most the inner tolerance times its value at
the first anchor (the measure of the first-order check), the inner problem of the augmented
Lagrangian is solved. The loop then updates the multipliers and re-evaluates the anchor under
the new L; the memory is kept (the multipliers move the curvature little). The inner tolerance
starts loose, `FIRST_INNER_TOLERANCE`, and shrinks by `INNER_TOLERANCE_RATE` at every
multiplier update down to `inner_tolerance`, so that the multipliers are learned early
(Conn, Gould and Toint's schedule, as in LANCELOT). The loop stops once the reported optimum
passes the first-order check.

The state is a dict of NumPy arrays with a leading member axis. The loop checkpoints it like
an optax state, so `--resume` continues bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from .optimality import projected_gradient

__all__ = ["MEMORY", "C1", "MAX_BACKTRACKS", "MAX_STEP", "FIRST_INNER_TOLERANCE", "INNER_TOLERANCE_RATE",
           "QuasiNewton"]

MEMORY = 6  # (s, y) pairs kept: n <= 9 variables
C1 = 1e-4  # Armijo's sufficient-decrease constant (Nocedal & Wright §3.1)
MAX_BACKTRACKS = 6  # halvings of a step before the memory is dropped
MAX_STALL_BACKTRACKS = 10  # further halvings of a steepest-descent step before the anchor counts as stationary
MAX_STEP = 0.2  # longest component of a trial step (fraction of the box)
FIRST_INNER_TOLERANCE = 0.1  # relative |projected gradient| of the first inner problem
INNER_TOLERANCE_RATE = 0.3  # x the inner tolerance at each multiplier update
_CURVATURE = 1e-12  # a pair with s.y <= this x |s| |y| is not stored


def _null_space_projector(normals: np.ndarray, n: int) -> np.ndarray:
    """P = I - N^T (N N^T)^+ N: onto the directions along which the rows of N do not change."""
    if normals.shape[0] == 0:
        return np.eye(n)
    return np.eye(n) - normals.T @ np.linalg.pinv(normals @ normals.T) @ normals


def _two_loop(g: np.ndarray, S: np.ndarray, Y: np.ndarray, count: int) -> np.ndarray:
    """H g by the L-BFGS two-loop recursion over the `count` newest pairs (row 0 the newest)."""
    q = g.copy()
    alpha = np.zeros(count)
    rho = np.array([1.0 / float(Y[i] @ S[i]) for i in range(count)])
    for i in range(count):
        alpha[i] = rho[i] * float(S[i] @ q)
        q = q - alpha[i] * Y[i]
    r = q * (float(S[0] @ Y[0]) / float(Y[0] @ Y[0]))
    for i in reversed(range(count)):
        beta = rho[i] * float(Y[i] @ r)
        r = r + S[i] * (alpha[i] - beta)
    return r


class QuasiNewton:
    """The driver (module docstring). `first_step`: the largest component of a steepest-descent
    step (fraction of the box); `inner_tolerance`: relative |projected gradient| at which the
    inner problem counts as solved. `step` takes `normals(i, u) -> (N, margins)`, the active
    constraint normals of member i at u and their margins (the first-order check's,
    `optimality.active_normals`)."""

    def __init__(self, first_step: float, inner_tolerance: float):
        self.first_step = float(first_step)
        self.inner_tolerance = float(inner_tolerance)

    def init(self, u0) -> dict:
        u0 = np.asarray(u0, dtype=np.float64)
        K, n = u0.shape
        return {
            "anchor_u": u0.copy(), "anchor_L": np.full(K, np.nan), "anchor_g": np.zeros((K, n)),
            "direction": np.zeros((K, n)), "t": np.ones(K), "backtracks": np.zeros(K, dtype=np.int64),
            "S": np.zeros((K, MEMORY, n)), "Y": np.zeros((K, MEMORY, n)), "count": np.zeros(K, dtype=np.int64),
            "has_anchor": np.zeros(K, dtype=bool), "first_norm": np.full(K, np.nan),
            "inner_done": np.zeros(K, dtype=bool), "accepted": np.zeros(K, dtype=np.int64),
            "projector": np.tile(np.eye(n), (K, 1, 1)), "onto_face": np.zeros((K, n)),
            "updates": np.zeros(K, dtype=np.int64), "stalled": np.zeros(K, dtype=bool),
        }

    # ------------------------------------------------------------------------------ one member
    def _direction(self, st: dict, i: int) -> None:
        g, P = st["anchor_g"][i], st["projector"][i]
        pg = P @ g
        c = int(st["count"][i])
        d = -(P @ _two_loop(pg, st["S"][i], st["Y"][i], c)) if c else -pg
        if c and float(g @ d) >= 0.0:  # not a descent direction: start again from steepest descent
            st["count"][i] = 0
            d, c = -pg, 0
        big = float(np.max(np.abs(d), initial=0.0))
        if big > 0.0:
            d = d * ((self.first_step / big) if c == 0 else min(1.0, MAX_STEP / big))
        st["direction"][i] = d
        st["t"][i] = 1.0
        st["backtracks"][i] = 0

    def _trial(self, st: dict, i: int) -> np.ndarray:
        return np.clip(st["anchor_u"][i] + st["onto_face"][i] + st["t"][i] * st["direction"][i], 0.0, 1.0)

    def _set_anchor(self, st: dict, i: int, u, L, g, active: tuple[np.ndarray, np.ndarray]) -> None:
        st["anchor_u"][i], st["anchor_L"][i], st["anchor_g"][i] = u, L, g
        st["has_anchor"][i] = True
        normals, gaps = active
        r, mu = projected_gradient(g, normals)
        binding = mu > 0.0
        st["projector"][i] = _null_space_projector(normals[binding], u.size)
        n_b = normals[binding]
        st["onto_face"][i] = -(np.linalg.pinv(n_b) @ gaps[binding]) if n_b.shape[0] else 0.0
        norm = float(np.linalg.norm(r))
        if not np.isfinite(st["first_norm"][i]):
            st["first_norm"][i] = norm
        tol = max(self.inner_tolerance, FIRST_INNER_TOLERANCE * INNER_TOLERANCE_RATE ** int(st["updates"][i]))
        st["inner_done"][i] = norm <= tol * st["first_norm"][i]

    def step(self, st: dict, u_eval: np.ndarray, L: np.ndarray, g: np.ndarray, ok: np.ndarray,
             normals: Callable[[int, np.ndarray], tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, dict]:
        """(next designs to evaluate before projection (K, n), new state) after the evaluation
        (L, g, ok) at `u_eval`. A member whose inner problem is solved stays at its anchor
        (`inner_done`) until `reanchor` is called."""
        st = {k: np.array(v, copy=True) for k, v in st.items()}
        K = u_eval.shape[0]
        nxt = np.array(u_eval, dtype=np.float64, copy=True)
        for i in range(K):
            if not st["has_anchor"][i]:  # the first evaluation is the first anchor
                if not ok[i]:
                    continue
                self._set_anchor(st, i, u_eval[i], L[i], g[i], normals(i, u_eval[i]))
            elif ok[i] and L[i] <= st["anchor_L"][i] + C1 * float(st["anchor_g"][i] @ (u_eval[i] - st["anchor_u"][i])):
                s, y = u_eval[i] - st["anchor_u"][i], g[i] - st["anchor_g"][i]
                if float(s @ y) > _CURVATURE * np.linalg.norm(s) * np.linalg.norm(y):
                    st["S"][i] = np.roll(st["S"][i], 1, axis=0)
                    st["Y"][i] = np.roll(st["Y"][i], 1, axis=0)
                    st["S"][i][0], st["Y"][i][0] = s, y
                    st["count"][i] = min(int(st["count"][i]) + 1, MEMORY)
                self._set_anchor(st, i, u_eval[i], L[i], g[i], normals(i, u_eval[i]))
                st["accepted"][i] += 1
            else:  # insufficient decrease, or a refused evaluation: backtrack
                st["backtracks"][i] += 1
                if st["backtracks"][i] > MAX_BACKTRACKS and st["count"][i] > 0:
                    st["count"][i] = 0  # the quasi-Newton direction failed: steepest descent
                    self._direction(st, i)
                elif st["backtracks"][i] > MAX_BACKTRACKS + MAX_STALL_BACKTRACKS:
                    # steepest descent finds no decrease either: the anchor is stationary to
                    # the objective's resolution (its jitter from the adaptive steps)
                    st["inner_done"][i] = st["stalled"][i] = True
                    nxt[i] = st["anchor_u"][i]
                    continue
                else:
                    st["t"][i] *= 0.5
                nxt[i] = self._trial(st, i)
                continue
            if st["inner_done"][i]:
                nxt[i] = st["anchor_u"][i]
                continue
            self._direction(st, i)
            nxt[i] = self._trial(st, i)
        return nxt, st

    def resume(self, st: dict, members, u_next: np.ndarray) -> tuple[np.ndarray, dict]:
        """Members whose inner problem is solved but whose multipliers did not move (no
        constraint at or past its target): go on from the anchor with the next, tighter inner
        tolerance. Returns `u_next` with their trials and the new state."""
        st = {k: np.array(v, copy=True) for k, v in st.items()}
        u_next = np.array(u_next, copy=True)
        for i in members:
            if st["stalled"][i]:  # nothing to go on with: it stays at its anchor
                u_next[i] = st["anchor_u"][i]
                continue
            st["updates"][i] += 1
            st["inner_done"][i] = False
            self._direction(st, i)
            u_next[i] = self._trial(st, i)
        return u_next, st

    def reanchor(self, st: dict, members) -> dict:
        """After a multiplier update of `members`: L has changed, so the anchor is evaluated
        again (its L and gradient), with the next, tighter inner tolerance."""
        st = {k: np.array(v, copy=True) for k, v in st.items()}
        for i in members:
            st["has_anchor"][i] = False
            st["inner_done"][i] = st["stalled"][i] = False
            st["updates"][i] += 1
        return st
