"""Coulomb + viscous friction on a rotation rate (MODEL.md §2.2, source Eqs. 2 and 4 corrected).

    T_f = T_c sgn(w) + T_v w        (N·m; w in rad/s)

The source writes sgn(theta); friction acts on the rotation rate. Through a screw of
transmission G (rad/m) the axial equivalent is F_f = G T_f(G v): a Coulomb force G T_c and an
axial viscous coefficient G^2 T_v.
"""

from __future__ import annotations

from jax import Array
from jax.typing import ArrayLike

from .. import smooth


def coulomb_viscous_torque(
    speed_rad_s: ArrayLike,
    coulomb_Nm: ArrayLike,
    viscous_Nms: ArrayLike,
    width_rad_s: ArrayLike | None,
) -> Array:
    """Friction torque opposing the rotation (N·m). `width_rad_s=None`: exact sgn."""
    if width_rad_s is None:
        s = smooth.sgn_exact(speed_rad_s)
    else:
        s = smooth.sgn(speed_rad_s, width_rad_s)
    return coulomb_Nm * s + viscous_Nms * speed_rad_s
