"""mpdem_petsc: concurrent multiscale DE–FE overlap coupling (Regueiro, ARL-CR-0710, 2013).

A 1D micropolar mixed finite element (§2.2) coupled by overlap to a string of glued
Hertz–Mindlin spheres (§2.3) through a bridging-scale decomposition with a discrete L2
projection and energy partitioning (§2.4), solved with PETSc SNES.

Modules, each one part of the report:
    element       micropolar element, eqs. 52-58          contact       Hertz–Mindlin law, eqs. 60-66
    projection    N operators and L2 projection, eq. 81   partitioning  regions and weights, eqs. 110-121
    problem       coupled residual/Jacobian, eqs. 122-126 solver        SNES, load path, step cutting
    scenes        parameters and presets                  simulation    scene → results (Python API)
    output        HDF5 results                            cli / plot    command line, figures
    exact         closed-form solutions used by the tests

PETSc is imported lazily so that ``python -m mpdem_petsc`` can hand its command line to
``petsc4py.init`` first.
"""

__version__ = "0.1.0"

__all__ = ["solve", "resolve", "Simulation", "SceneError", "ConvergenceError", "ContactOpeningError", "ValidityError",
           "__version__"]


def __getattr__(name):
    if name in ("solve", "Simulation"):
        from . import simulation

        return getattr(simulation, name)
    if name in ("resolve", "SceneError"):
        from . import scenes

        return getattr(scenes, name)
    if name in ("ConvergenceError", "ContactOpeningError", "ValidityError"):
        from . import solver

        return getattr(solver, name)
    raise AttributeError(name)
