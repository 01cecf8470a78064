"""The commands: the driver ``python -m mpdem_petsc`` / ``mpdem-petsc`` (`driver`, with its signal
handling in `signals`), ``mpdem-calibrate`` (`studies.calibration`) and ``mpdem-truth`` (`studies.truth`).  PETSc
reads its command line when petsc4py is first imported, so each command starts PETSc first
(`mpdem_petsc.la.start`) and imports the PETSc layers after it, inside its `main`.
"""

__all__ = ["calibrate", "driver", "signals", "truth"]
