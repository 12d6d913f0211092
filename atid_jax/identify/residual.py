"""Residual analysis: noise floor, spectra, dependence on internal states, unnamed correction.

Residuals. ``r = F^L - F_model`` (in band, what the fit minimises) and ``r_raw = F - F_model``
(the measured force as recorded; the NRMSE of the report uses this one).

Noise floor. The model sees the data through a band f < f_c, so the top of the residual spectrum
(well above f_c) is measurement noise (force noise, quantisation, controller jitter). Its PSD
level S_0 (median over the top band, robust to resonance peaks) taken as white over [0, f_N]
gives the noise variance S_0 f_N, and S_0 f_c is what a perfect model would leave in band. The
residual is "at the noise floor" when its in-band RMS is within a factor
(settings.noise_floor_factor) of that.

State dependence. For each internal state x (velocity, position, rotation angle G z mod 2 pi,
transmitted force, acceleration, time, temperature) the share of in-band residual power carried
by the conditional mean E[r | x] (16 quantile bins) says which state the residual follows.

Information criterion. Samples of a record low-passed at f_c are not independent; the
effective count is n_eff = n 2 f_c dt, and BIC = n_eff ln(RSS / n) + p ln(n_eff).

Unnamed correction. When no library effect is accepted but the residual is above the floor, a
sparse basis of the states (Legendre polynomials up to degree 5 of each normalised state, plus
sgn(v), Fourier terms up to 3 for the rotation angle) is fitted to the fit-record residual by
forward selection of whole state groups, each kept only if it lowers the held-out BIC.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import signal

__all__ = [
    "STATE_NAMES",
    "states_of",
    "noise_floor",
    "spectrum",
    "dependence",
    "n_effective",
    "bic",
    "Flexible",
    "flexible_correction",
]

STATE_NAMES = (
    "velocity",
    "position",
    "rotation_angle",
    "transmitted_force",
    "acceleration",
    "time",
    "temperature",
)


def states_of(feats, model_force: np.ndarray, transmission_rad_m: float | None) -> dict[str, np.ndarray]:
    """The internal states of one record (SI; rotation angle only when the lead is known)."""
    out = {
        "velocity": feats.v_m_s,
        "position": feats.z_m,
        "transmitted_force": model_force,
        "acceleration": feats.a_m_s2,
        "time": feats.t_s,
    }
    if transmission_rad_m is not None:
        out["rotation_angle"] = np.mod(transmission_rad_m * feats.z_m, 2 * np.pi)
    if feats.temperature_C is not None:
        out["temperature"] = feats.temperature_C
    return out


def n_effective(weights, dt_s: float, cutoff_Hz: float) -> float:
    """Effective number of independent samples of band-limited data: n 2 f_c dt."""
    n = float(sum(np.sum(w > 0) for w in weights))
    return max(n * min(1.0, 2.0 * cutoff_Hz * dt_s), 1.0)


def bic(rss: float, n: float, n_eff: float, n_params: int) -> float:
    return n_eff * math.log(max(rss, 1e-300) / n) + n_params * math.log(n_eff)


def noise_floor(
    raw_residuals,
    weights,
    dt_s: float,
    cutoff_Hz: float,
    order: int,
    force_rms_N: float,
    nyquist_in_band_Hz: float | None = None,
) -> dict:
    """White-noise level from the top of the residual spectrum (see the module docstring).

    The one-sided PSD level S_0 of the raw residual is the median of its Welch PSD over
    [max(2 f_c, f_N / 2), f_N] (the median ignores resonance peaks there); white noise of that
    level has variance S_0 f_N, and S_0 f_c in band. `nyquist_in_band_Hz`: the Nyquist frequency
    at which the in-band force was filtered (before any decimation); default 1 / (2 dt).
    """
    del order
    f_n = 0.5 / dt_s
    levels, lengths = [], []
    for r, w in zip(raw_residuals, weights, strict=True):
        x = r[w > 0]
        f, p = spectrum(x - x.mean(), dt_s)
        band = f >= min(max(2 * cutoff_Hz, 0.5 * f_n), 0.9 * f_n)
        nper = 2 * (len(f) - 1)
        dof = 2.0 * max(1.0, 0.9 * ((len(x) - nper) / (nper / 2) + 1))  # Welch, Hann, 50 % overlap
        median_to_mean = (1.0 - 2.0 / (9.0 * dof)) ** 3  # chi-square with `dof` degrees of freedom
        levels.append(float(np.median(p[band])) / median_to_mean)
        lengths.append(len(x))
    s0 = float(np.average(levels, weights=lengths))
    var_white = s0 * f_n
    inband = s0 * min(cutoff_Hz, nyquist_in_band_Hz or f_n)
    return {
        "white_rms_N": math.sqrt(var_white),
        "in_band_rms_N": math.sqrt(inband),
        "nrmse_floor": math.sqrt(var_white) / force_rms_N,
    }


def spectrum(x: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """One-sided Welch PSD (unit^2/Hz), Hann windows of about 2 s (at most the record)."""
    nper = int(min(len(x), max(64, 2 ** round(math.log2(2.0 / dt_s)))))
    return signal.welch(x, fs=1.0 / dt_s, nperseg=nper)


def _bins(x: np.ndarray, n_bins: int, periodic: bool) -> np.ndarray:
    if periodic:
        return np.minimum((x / (2 * np.pi) * n_bins).astype(int), n_bins - 1)
    edges = np.quantile(x, np.linspace(0, 1, n_bins + 1)[1:-1])
    return np.searchsorted(edges, x)


def dependence(residuals, states_list, weights, n_bins: int = 16) -> dict[str, float]:
    """Share of residual power explained by E[r | state], per state, largest first."""
    r = np.concatenate([x[w > 0] for x, w in zip(residuals, weights, strict=True)])
    total = float(np.sum((r - r.mean()) ** 2)) or 1e-300
    out = {}
    for name in STATE_NAMES:
        if not all(name in s for s in states_list):
            continue
        x = np.concatenate([s[name][w > 0] for s, w in zip(states_list, weights, strict=True)])
        b = _bins(x, n_bins, periodic=(name == "rotation_angle"))
        sums = np.bincount(b, weights=r - r.mean(), minlength=n_bins)
        counts = np.bincount(b, minlength=n_bins)
        explained = float(np.sum(sums[counts > 0] ** 2 / counts[counts > 0]))
        out[name] = explained / total
    return dict(sorted(out.items(), key=lambda kv: -kv[1]))


# --- unnamed flexible correction ----------------------------------------------------------------


@dataclasses.dataclass
class Flexible:
    """A sparse-basis correction fitted to the residual."""

    states: list[str]
    ranges: dict[str, tuple[float, float]]  # normalisation (centre, half-range) per state
    coefficients: np.ndarray
    width_m_s: float
    share: float  # of the held-out in-band residual power removed
    delta_bic: float

    def basis(self, states: dict[str, np.ndarray]) -> np.ndarray:
        return _design(states, self.states, self.ranges, self.width_m_s)

    def __call__(self, states: dict[str, np.ndarray]) -> np.ndarray:
        return self.basis(states) @ self.coefficients


def _group(name: str, x: np.ndarray, rng: tuple[float, float], width: float) -> np.ndarray:
    if name == "rotation_angle":
        return np.column_stack([f(k * x) for k in (1, 2, 3) for f in (np.cos, np.sin)])
    c, h = rng
    xn = np.clip((x - c) / h, -1.2, 1.2)
    cols = np.polynomial.legendre.legvander(xn, 5)[:, 1:]
    if name == "velocity":
        cols = np.column_stack([cols, np.tanh(x / width)])
    return cols


def _design(states, names, ranges, width):
    cols = [np.ones(len(next(iter(states.values()))))]
    cols += [_group(n, states[n], ranges[n], width) for n in names]
    return np.column_stack(cols)


def flexible_correction(
    res_fit,
    states_fit,
    w_fit,
    res_val,
    states_val,
    w_val,
    n_eff_val: float,
    min_share: float,
    bic_threshold: float,
    width_m_s: float,
    max_groups: int = 3,
) -> Flexible | None:
    """Forward selection of state groups (see the module docstring); None when nothing helps."""
    names = [n for n in STATE_NAMES if all(n in s for s in states_fit) and all(n in s for s in states_val)]
    ranges = {}
    for n in names:
        x = np.concatenate([s[n][w > 0] for s, w in zip(states_fit, w_fit, strict=True)])
        lo, hi = np.quantile(x, [0.01, 0.99])
        ranges[n] = (0.5 * (lo + hi), max(0.5 * (hi - lo), 1e-12))
    cat = lambda xs, ws: np.concatenate([x[w > 0] for x, w in zip(xs, ws, strict=True)])
    rf, rv = cat(res_fit, w_fit), cat(res_val, w_val)
    n_val = len(rv)

    def stack(states_list, ws, chosen):
        return np.concatenate(
            [_design(s, chosen, ranges, width_m_s)[w > 0] for s, w in zip(states_list, ws, strict=True)]
        )

    chosen: list[str] = []
    rss0 = float(np.sum(rv**2))
    best_rss, best_coef, p_used = rss0, np.zeros(1), 0
    start_rss = rss0
    for _ in range(max_groups):
        trial = None
        for n in names:
            if n in chosen:
                continue
            Xf = stack(states_fit, w_fit, chosen + [n])
            coef, *_ = np.linalg.lstsq(Xf, rf, rcond=None)
            rss = float(np.sum((rv - stack(states_val, w_val, chosen + [n]) @ coef) ** 2))
            if trial is None or rss < trial[1]:
                trial = (n, rss, coef, Xf.shape[1])
        if trial is None:
            break
        n, rss, coef, p = trial
        d_bic = n_eff_val * math.log(max(rss, 1e-300) / best_rss) + (p - p_used) * math.log(n_eff_val)
        share = 1.0 - rss / best_rss
        if d_bic > -bic_threshold or share < min_share:
            break
        chosen.append(n)
        best_rss, best_coef, p_used = rss, coef, p
    if not chosen:
        return None
    total_bic = n_eff_val * math.log(best_rss / start_rss) + p_used * math.log(n_eff_val)
    del n_val
    return Flexible(
        chosen, {n: ranges[n] for n in chosen}, best_coef, width_m_s, 1.0 - best_rss / start_rss, total_bic
    )
