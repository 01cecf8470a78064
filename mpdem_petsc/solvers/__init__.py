"""What the solvers share: the PETSc options of a run (where each came from, checked before the set-up
and after the run), the report's load path and the record of a solve, and the diagnosis of a failure
(what a SNES reason means, which contact would open).
"""

__all__ = ["diagnosis", "loadpath", "options"]
