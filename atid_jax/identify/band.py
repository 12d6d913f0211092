"""The analysis band, chosen from the data: where the measured force and displacement carry
information, instead of a fixed 50 Hz.

Two bands, each from a spectrum of the records (Welch, Hann windows of about 2 s as in
`residual.spectrum`, averaged over the records; the first and last ``trim_s`` of every record left out):

Analysis band f_a (the force). The top of the measured force's spectrum, [0.8 f_N, f_N]
(f_N = f_s / 2), is taken as its white noise floor S_F (the median PSD there, corrected to a
mean, as `residual.noise_floor` does). f_a is the highest frequency at which the force's PSD,
averaged over 1/12-octave bands, is still at least ``FORCE_FACTOR`` (2) times S_F, and at most
0.4 f_s (what a zero-phase filter and the sampled record still resolve). Everything the model
has to explain lies below f_a; above it the force is noise.

Motion band f_z (the displacement). The displacement enters the model through its derivatives,
and its noise (encoder quantisation q: white, q^2 / 12 over [0, f_N]) grows as (2 pi f)^2 in the
velocity and (2 pi f)^4 in the acceleration's PSD. The white displacement noise S_z is the top
of the spectrum of the second difference z'' ~ (z_{k+1} - 2 z_k + z_{k-1}) / dt^2 divided by
its transfer |2 sin(pi f dt)|^4 / dt^4 (the same median over [0.5 f_N, 0.9 f_N]); f_z is the
first frequency above the motion's spectral peak at which the acceleration's PSD falls below
``MOTION_FACTOR`` (10) times the twice-differentiated noise S_z |2 sin(pi f dt)|^4 / dt^4: above it
the acceleration derived from z is mostly quantisation noise. z is low-passed at f_z before it
is differentiated (or interpolated to drive the simulator); f_z <= f_a.

Force content between f_z and f_a is not in the measured motion: the model has to produce it
from its own dynamics (the contact's ringing after a friction reversal, for one), which is what
the simulator of `fullband` does and the rigid inverse model cannot.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy import signal

__all__ = ["Band", "select_band", "FORCE_FACTOR", "MOTION_FACTOR", "NYQUIST_FRACTION"]

FORCE_FACTOR = 2.0  # force PSD / white floor at the top of the analysis band
MOTION_FACTOR = 10.0  # acceleration PSD / its quantisation noise at the motion band
NYQUIST_FRACTION = 0.4  # f_a <= 0.4 f_s
_BANDS_PER_OCTAVE = 12


@dataclasses.dataclass(frozen=True)
class Band:
    """The bands chosen for one dataset, with the levels they came from and why."""

    analysis_Hz: float  # f_a: in-band numbers, the noise floor's band, ranking of candidates
    motion_Hz: float  # f_z: low-pass of the displacement before differentiating it
    sampling_Hz: float
    force_floor_psd_N2_Hz: float  # S_F, one-sided white level of the measured force
    displacement_noise_psd_m2_Hz: float  # S_z, one-sided white level of the displacement
    quantum_m: float | None  # the displacement's step, where the record lies on a grid
    limits_Hz: dict[str, float]  # each bound: force_floor, nyquist_cap, motion_noise
    reason: str

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def _mean_psd(signals: list[np.ndarray], dt_s: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Length-weighted mean Welch PSD of several signals (one window length: the frequency grid
    of `residual.spectrum` for the shortest) and the equivalent chi-square degrees of freedom."""
    n_min = min(len(x) for x in signals)
    nper = int(min(n_min, max(64, 2 ** round(math.log2(2.0 / dt_s)))))
    total, p_sum, dof = 0, 0.0, 0.0
    for x in signals:
        f, px = signal.welch(x - x.mean(), fs=1.0 / dt_s, nperseg=nper)
        p_sum = p_sum + px * len(x)
        total += len(x)
        dof += 2.0 * max(1.0, 0.9 * ((len(x) - nper) / (nper / 2) + 1))  # Hann, 50 % overlap
    return f, p_sum / total, dof


def _white(f, p, dof, lo_Hz, hi_Hz) -> float:
    """Median-based mean level of a PSD over [lo, hi] (robust to peaks; chi-square corrected)."""
    m = (f >= lo_Hz) & (f <= hi_Hz)
    if not m.any():
        m = f >= 0.5 * f[-1]
    median_to_mean = (1.0 - 2.0 / (9.0 * dof)) ** 3
    return float(np.median(p[m])) / median_to_mean


def _octave_means(f, p) -> tuple[np.ndarray, np.ndarray]:
    """The PSD averaged over 1/12-octave bands (centres and means; empty bands dropped)."""
    lo = f[1] if len(f) > 1 else 1.0
    n = int(np.ceil(_BANDS_PER_OCTAVE * math.log2(f[-1] / lo))) + 1
    centres = lo * 2.0 ** (np.arange(n) / _BANDS_PER_OCTAVE)
    half = 2.0 ** (0.5 / _BANDS_PER_OCTAVE)
    cs, ms = [], []
    for c in centres:
        m = (f >= c / half) & (f < c * half)
        if m.any():
            cs.append(c)
            ms.append(float(np.mean(p[m])))
    return np.array(cs), np.array(ms)


def _quantum(z_records: list[np.ndarray]) -> float | None:
    """The step of a quantised displacement (smallest nonzero |dz|), if the samples lie on its grid."""
    d = np.abs(np.concatenate([np.diff(z) for z in z_records]))
    d = d[d > 0]
    if d.size == 0:
        return None
    q = float(np.min(d))
    z = np.concatenate(z_records)
    k = z / q
    return q if float(np.max(np.abs(k - np.round(k)))) < 1e-3 else None


def select_band(records, trim_s: float = 0.2) -> Band:
    """The analysis and motion bands of `records` (`io.Record`s, one sampling step)."""
    dt = float(records[0].dt_s)
    fs, f_n = 1.0 / dt, 0.5 / dt
    edge = int(math.ceil(trim_s / dt))
    cut = lambda x: np.asarray(x, float)[edge : len(x) - edge] if len(x) > 4 * edge + 8 else np.asarray(x, float)  # noqa: E731

    # the force: white floor at the top, highest 1/12-octave band still above FORCE_FACTOR x it
    f, p_f, dof = _mean_psd([cut(r.force_N) for r in records], dt)
    s_f = _white(f, p_f, dof, 0.8 * f_n, f_n)
    c, m = _octave_means(f, p_f)
    above = np.flatnonzero(m >= FORCE_FACTOR * s_f)
    f_force = float(c[above[-1]]) if above.size else float(c[0])
    cap = NYQUIST_FRACTION * fs
    f_a = min(f_force, cap)

    # the displacement: its acceleration spectrum against the twice-differentiated white noise
    zs = [cut(r.displacement_m) for r in records]
    a2 = [np.diff(z, 2) / dt**2 for z in zs]
    f2, p_a, dof2 = _mean_psd(a2, dt)
    transfer = (2.0 * np.sin(np.pi * f2 * dt)) ** 4 / dt**4
    ok = transfer > 0
    level = np.where(ok, p_a / np.where(ok, transfer, 1.0), 0.0)
    s_z = _white(f2[ok], level[ok], dof2, 0.5 * f_n, 0.9 * f_n)
    c2, m2 = _octave_means(f2, p_a)
    noise = s_z * (2.0 * np.sin(np.pi * c2 * dt)) ** 4 / dt**4
    ratio = m2 / np.maximum(noise, 1e-300)
    peak = int(np.argmax(m2 * (c2 < f_a))) if np.any(c2 < f_a) else 0
    below = np.flatnonzero((ratio < MOTION_FACTOR) & (np.arange(len(c2)) > peak))
    f_motion = float(c2[below[0]]) if below.size else f_a
    f_z = min(f_motion, f_a)
    q = _quantum([np.asarray(r.displacement_m, float) for r in records])
    q_txt = (f"; the record is quantised at {q:.3g} m, whose white noise q^2/12 over [0, f_N] is "
             f"{q * q / 12.0 / f_n:.3g} m^2/Hz") if q else ""
    reason = (
        f"analysis band {f_a:.4g} Hz: the measured force's spectrum stays >= {FORCE_FACTOR:g} x its white "
        f"floor ({s_f:.3g} N^2/Hz, the top fifth of the spectrum) up to {f_force:.4g} Hz"
        + (f", capped at {NYQUIST_FRACTION:g} f_s = {cap:.4g} Hz" if f_force > cap else "")
        + f". Motion band {f_z:.4g} Hz: above it the acceleration derived from the displacement has "
        f"< {MOTION_FACTOR:g} x the power of its twice-differentiated white noise ({s_z:.3g} m^2/Hz){q_txt}"
        + (" (bounded by the analysis band)" if f_motion > f_a else "")
    )
    return Band(
        analysis_Hz=float(f_a),
        motion_Hz=float(f_z),
        sampling_Hz=float(fs),
        force_floor_psd_N2_Hz=float(s_f),
        displacement_noise_psd_m2_Hz=float(s_z),
        quantum_m=q,
        limits_Hz={"force_floor": f_force, "nyquist_cap": cap, "motion_noise": f_motion},
        reason=reason,
    )
