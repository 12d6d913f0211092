"""atid-jax: differentiable simulator of an ATID suspension with a ball-screw inerter actuator.

Float64 is switched on at import: simulations are run in double precision.
"""

import jax

jax.config.update("jax_enable_x64", True)

from . import elements, metrics, smooth  # noqa: E402
from .config import load_config  # noqa: E402
from .errors import AtidError, ConfigError, DatasetError, SolverError  # noqa: E402
from .params import Params  # noqa: E402
from .suspension import MODELS, evaluate, stored_energy  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "AtidError",
    "ConfigError",
    "DatasetError",
    "MODELS",
    "Params",
    "SolverError",
    "elements",
    "evaluate",
    "load_config",
    "metrics",
    "smooth",
    "stored_energy",
]
