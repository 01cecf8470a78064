"""Statics: the continuation policy along the report's load path (step cutting, admissible start,
polish; `continuation`) and the SNES of one run (types, tolerances, convergence test, Jacobian
reuse; `static.solver`).
"""

__all__ = ["continuation", "solver"]
