"""mpdem_petsc: concurrent multiscale DE–FE overlap coupling (Regueiro, ARL-CR-0710, 2013).

A 1D micropolar mixed finite element (§2.2) coupled by overlap to a string of glued
Hertz–Mindlin spheres (§2.3) through a bridging-scale decomposition with a discrete L2
projection and energy partitioning (§2.4), solved with PETSc SNES (statics) and TS (dynamics).

Subpackages by layer, lowest first; a module imports only from its own layer or lower ones
(checked by import-linter, ``pyproject.toml``; docs/design/architecture.md draws the tree):

    errors      every exception (no PETSc)        model     one body, one contact (numpy only)
    scene       parameters, files, geometry       la        PETSc linear algebra, ctypes, defaults
    system      x = [P, Ď, Z]: eq. 122's parts    solvers   options, load path, diagnosis
    io          results files                     static    load stepping + SNES
    dynamic     PETSc TS                          simulation  scene → models → solve → results
    studies     calibration, truth, waves         plot      figures
    cli         the commands

The API names below are resolved on first use (PEP 562): ``import mpdem_petsc`` and the error
classes load no PETSc, so that a command can hand its command line to ``petsc4py.init`` first.
"""

from importlib.metadata import version as _version

from mpdem_petsc.errors import ContactOpeningError, ConvergenceError, SceneError, ValidityError

__version__ = _version("mpdem_petsc")

__all__ = ["solve", "resolve", "Simulation", "SceneError", "ConvergenceError", "ContactOpeningError", "ValidityError",
           "__version__"]


def __getattr__(name):
    """`Simulation`, `solve` and `resolve` on first use (they import petsc4py / the scene layer)."""
    if name in ("solve", "Simulation"):
        from mpdem_petsc import simulation

        return getattr(simulation, name)
    if name == "resolve":
        from mpdem_petsc.scene.resolve import resolve

        return resolve
    raise AttributeError(f"module 'mpdem_petsc' has no attribute {name!r}")
