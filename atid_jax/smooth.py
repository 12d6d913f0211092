"""Smoothed non-smooth functions, each with an explicit width, and their exact counterparts.

Exact (non-smooth) definitions, MODEL.md §2:

    sgn(v)
    D(u; a)   = u - clip(u, -a, a)          dead-zone of half-width a >= 0
    clip(u; a) = u - D(u; a)                 saturation at +-a

Smoothed versions (width w > 0, same units as their argument):

    sgn_w(v)    = tanh(v / w)
    ramp_w(x)   = (x + sqrt(x^2 + w^2)) / 2          hyperbolic ramp, -> max(x, 0) as w -> 0
    D_w(u; a)   = ramp_w(u - a) - ramp_w(-u - a)     odd, smooth, D_w(u; 0) = u exactly
    clip_w(u; a) = u - D_w(u; a)

The hyperbolic ramp has a closed-form antiderivative (`ramp_integral`), which gives the
potential energy of a smoothed contact exactly (used by the power-balance checks).
|D_w - D| <= w / 2 everywhere, so the error is controlled by w alone.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax import Array
from jax.typing import ArrayLike

__all__ = [
    "sgn",
    "sgn_exact",
    "ramp",
    "ramp_integral",
    "dead_zone",
    "dead_zone_exact",
    "dead_zone_integral",
    "clip",
    "clip_exact",
]


def sgn(v: ArrayLike, width: ArrayLike) -> Array:
    """Smoothed sign, tanh(v / width)."""
    return jnp.tanh(jnp.asarray(v) / width)


def sgn_exact(v: ArrayLike) -> Array:
    """Exact sign (0 at 0)."""
    return jnp.sign(v)


def ramp(x: ArrayLike, width: ArrayLike) -> Array:
    """Hyperbolic ramp (x + sqrt(x^2 + w^2)) / 2, written without cancellation for x < 0."""
    x = jnp.asarray(x)
    w2 = width * width
    # Each branch is evaluated on its own half-line only, so neither can produce inf/NaN
    # (which would poison gradients through jnp.where). For x < 0, x + sqrt(x^2 + w^2)
    # cancels; the equal w^2 / (sqrt(x^2 + w^2) - x) does not.
    # where(), not maximum/minimum: JAX splits the gradient of max at a tie (x = 0)
    xp = jnp.where(x >= 0, x, 0.0)
    xn = jnp.where(x < 0, x, 0.0)
    pos = 0.5 * (xp + jnp.sqrt(xp * xp + w2))
    neg = 0.5 * w2 / (jnp.sqrt(xn * xn + w2) - xn)
    return jnp.where(x >= 0, pos, neg)


def ramp_integral(x: ArrayLike, width: ArrayLike) -> Array:
    """int_0^x ramp_w(s) ds = x r / 2 + (w^2 / 4) ln(2 r / w), with r = ramp_w(x).

    Check: with r' = r / sqrt(x^2 + w^2) and r^2 - x r = w^2 / 4, the derivative is r.
    """
    x = jnp.asarray(x)
    r = ramp(x, width)
    return 0.5 * x * r + 0.25 * width * width * jnp.log(2.0 * r / width)


def dead_zone(u: ArrayLike, half_width: ArrayLike, width: ArrayLike) -> Array:
    """Smoothed dead-zone D_w(u; a) = ramp_w(u - a) - ramp_w(-u - a)."""
    u = jnp.asarray(u)
    return ramp(u - half_width, width) - ramp(-u - half_width, width)


def dead_zone_exact(u: ArrayLike, half_width: ArrayLike) -> Array:
    """Exact dead-zone D(u; a) = u - clip(u, -a, a)."""
    u = jnp.asarray(u)
    return u - jnp.clip(u, -half_width, half_width)


def dead_zone_integral(u: ArrayLike, half_width: ArrayLike, width: ArrayLike) -> Array:
    """int_0^u D_w(s; a) ds (even in u, >= 0): the potential of a smoothed clearance contact."""
    u = jnp.asarray(u)
    f = lambda s: ramp_integral(s - half_width, width) + ramp_integral(-s - half_width, width)
    return f(u) - f(jnp.zeros_like(u))


def clip(u: ArrayLike, limit: ArrayLike, width: ArrayLike) -> Array:
    """Smoothed saturation at +-limit: u - D_w(u; limit)."""
    return jnp.asarray(u) - dead_zone(u, limit, width)


def clip_exact(u: ArrayLike, limit: ArrayLike) -> Array:
    """Exact saturation."""
    return jnp.clip(u, -limit, limit)
