"""Statics: the continuation policy along the report's load path (step cutting, admissible start,
polish; `continuation`) and the SNES of one run (types, tolerances, convergence test, Jacobian
reuse; `static.solver`), and a static run's checkpoints and its restart with further load stages
(`static.checkpoint`).
"""

__all__ = ["checkpoint", "continuation", "solver"]
