"""Figures of an optimisation run (matplotlib `Figure` objects, no pyplot state)."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

__all__ = ["convergence", "trajectories", "frequency", "margins", "pareto"]

_SHORT = {
    "screw.lead_m": "lead P (mm)",
    "screw.static_friction_Nm": "screw Coulomb torque T_c (N·m)",
    "screw.viscous_friction_Nms": "screw viscous T_v (N·m·s/rad)",
    "screw.clearance_m": "clearance ε (m)",
    "gear.viscous_friction_Nms": "gear viscous T_fpv (N·m·s/rad)",
    "control.r_kg": "compensation r (kg)",
    "tid.tuned_spring_N_m": "tuned spring k (N/m)",
    "tid.tuned_damping_Ns_m": "tuned damper c (N·s/m)",
    "tid.inertance_kg": "inertance b (kg)",
}
_SCALE = {"screw.lead_m": 1e3}


def _series(history, key):
    return np.array([np.nan if h[key] is None else h[key] for h in history], dtype=float)


def convergence(history: list[dict], best_iteration: int) -> Figure:
    fig = Figure(figsize=(7.5, 5.2), layout="constrained")
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    it = _series(history, "iteration")
    ax1.plot(it, _series(history, "objective"), "o-", ms=3, label="objective J")
    ax1.plot(it, _series(history, "lagrangian"), "s--", ms=3, alpha=0.7, label="augmented Lagrangian")
    if best_iteration >= 0:
        j = [h["objective"] for h in history if h["iteration"] == best_iteration]
        if j:
            ax1.plot([best_iteration], j, "*", ms=14, color="tab:red", label="reported optimum")
    ax1.set_ylabel("cost (normalised)")
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=8)
    v = _series(history, "max_violation")
    ax2.semilogy(it, np.where(v > 0, v, np.nan), "o-", ms=3, color="tab:red",
                 label="worst violation of a target")
    ax2.semilogy(it, _series(history, "gradient_norm"), "^-", ms=3, color="tab:gray",
                 label="‖∇L‖ (normalised u)")
    ax2.semilogy(it, np.where(_series(history, "step") > 0, _series(history, "step"), np.nan), "v-", ms=3,
                 color="tab:green", label="step ‖Δu‖")
    ax2.set_xlabel("iteration")
    ax2.grid(alpha=0.3, which="both")
    ax2.legend(fontsize=8)
    fig.suptitle("Convergence")
    return fig


def trajectories(history: list[dict], variables) -> Figure:
    n = len(variables)
    cols = 3 if n > 4 else 2
    rows = int(np.ceil(n / cols))
    fig = Figure(figsize=(4.0 * cols, 2.6 * rows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    it = _series(history, "iteration")
    for ax, v in zip(axes, variables, strict=False):
        f = _SCALE.get(v.name, 1.0)
        y = np.array([h["design"][v.name] for h in history]) * f
        ax.plot(it, y, "o-", ms=3)
        ax.axhline(v.low * f, color="k", ls=":", lw=1)
        ax.axhline(v.high * f, color="k", ls=":", lw=1)
        if v.scale == "log":
            ax.set_yscale("log")
        ax.set_title(_SHORT.get(v.name, v.name), fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[n:]:
        ax.set_visible(False)
    for ax in axes[max(0, n - cols):n]:
        ax.set_xlabel("iteration")
    fig.suptitle("Design variables (dotted: box bounds)")
    return fig


def frequency(curves: dict) -> Figure:
    """curves: label -> {"h1": H1Estimate or None, "exact": (f, {key: gain}) or None, "color": c}."""
    fig = Figure(figsize=(10, 4), layout="constrained")
    axes = fig.subplots(1, 2)
    titles = {"body_acc_m_s2": ("body acceleration", "gain (m/s²)/(m/s)"),
              "tire_load_N": ("dynamic tyre load", "gain N/(m/s)")}
    for ax, key in zip(axes, titles, strict=True):
        for label, c in curves.items():
            est, ex, color = c.get("h1"), c.get("exact"), c.get("color")
            if est is not None:
                ax.plot(est.f_hz, est.gain[key], "-", color=color, label=f"{label}: H1 (fresh roads)")
                lo, hi = np.maximum(est.lower[key], 0.0), est.upper[key]
                if np.all(np.isfinite(lo)):
                    ax.fill_between(est.f_hz, lo, hi, color=color, alpha=0.15, lw=0)
            if ex is not None:
                ax.plot(ex[0], ex[1][key], "--", color=color, lw=1, label=f"{label}: linear part (exact)")
        ax.set_xscale("log")
        ax.set_xlim(0.1, 20)
        ax.set_title(titles[key][0], fontsize=10)
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel(titles[key][1])
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=7)
    fig.suptitle("Amplitude-frequency characteristics before and after (gain from road velocity)")
    return fig


def margins(initial: dict, optimum: dict, targets: dict) -> Figure:
    names = list(optimum)
    fig = Figure(figsize=(8, 0.45 * len(names) + 1.5), layout="constrained")
    ax = fig.subplots()
    y = np.arange(len(names))
    clip = lambda d: [np.nan if d[n] is None else max(min(d[n], 1.5), -1.0) for n in names]
    ax.barh(y + 0.2, clip(initial), 0.4, label="initial (paper design)", color="tab:gray")
    ax.barh(y - 0.2, clip(optimum), 0.4, label="optimum", color="tab:blue")
    for i, n in enumerate(names):
        if targets.get(n, 0) > 0:
            ax.plot([targets[n]] * 2, [i - 0.45, i + 0.45], "r-", lw=1)
    ax.axvline(0.0, color="k", lw=1)
    ax.set_yticks(y, names, fontsize=8)
    ax.set_xlabel("margin (1 - value / limit; >= 0 satisfied; red: safety target)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="x")
    return fig


def pareto(points: list[dict], paper: dict, passive: dict | None, axes: tuple[str, str],
           labels: tuple[str, str], extra: list[dict] | None = None, paper_extra: dict | None = None) -> Figure:
    """points: [{"x", "y", "w"}] optima on the optimisation roads, in weight order; extra: the
    same designs on fresh roads; paper / paper_extra: the paper's design on both road sets;
    passive: the exact passive-TID reference (1, 1 by construction)."""
    fig = Figure(figsize=(6.5, 5), layout="constrained")
    ax = fig.subplots()
    xs = np.array([p["x"] for p in points])
    ys = np.array([p["y"] for p in points])
    ax.plot(xs, ys, "o-", color="tab:blue", label="optima (optimisation roads), in weight order")
    for p in points:
        ax.annotate(p["w"], (p["x"], p["y"]), textcoords="offset points", xytext=(4, 4), fontsize=7)
    if extra:
        ex = np.array([p["x"] for p in extra])
        ey = np.array([p["y"] for p in extra])
        ax.plot(ex, ey, "o:", color="tab:cyan", mfc="none", label="same designs, fresh roads")
    ax.plot([paper["x"]], [paper["y"]], "*", ms=15, color="tab:red",
            label="paper design (Tables 1-2, r = 300 kg)")
    if paper_extra is not None:
        ax.plot([paper_extra["x"]], [paper_extra["y"]], "*", ms=15, mfc="none", color="tab:red",
                label="paper design, fresh roads")
    if passive is not None:
        ax.plot([passive["x"]], [passive["y"]], "D", ms=8, color="k",
                label="passive TID, exact linear (the normalisation)")
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"Trade-off {axes[0]} vs {axes[1]} (labels: weights {axes[0]}/{axes[1]})", fontsize=10)
    return fig
