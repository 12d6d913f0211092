"""Gradient-based design of the ATID actuator: ``python -m optimise.run --config configs/optimise.toml``.

Minimises the expected ride/handling cost of the quarter car over road seeds, with gradients
from JAX through the diffrax solve, under the motor, suspension, flywheel and preload
constraints (augmented Lagrangian, projected optax steps). See docs/optimisation.md.

Modules: `settings` (the config), `design` (variables, boxes, declared relations), `problem`
(cost, constraints, the compiled objective+gradient), `loop` (the optimiser, NaN refusal,
checkpoints), `checkpoint`, `plots`, `run` (the command).
"""

from .settings import Settings, load_settings

__all__ = ["Settings", "load_settings"]
