"""mpdem_petsc: concurrent multiscale DE–FE overlap coupling (Regueiro, ARL-CR-0710, 2013).

A 1D micropolar mixed finite element (§2.2) coupled by overlap to a string of glued
Hertz–Mindlin spheres (§2.3) through a bridging-scale decomposition with a discrete L2
projection and energy partitioning (§2.4), solved with PETSc SNES.

Modules (docs/ARCHITECTURE.md has the whole table; data flows scene → layout → operators →
problem → solver → results):
    schema, scenefile, layouts, models, scenes   parameters, scene files, layouts, model factory
    partitioning  regions and weights, eqs. 110-121   element     micropolar element, eqs. 52-59
    contact       Hertz–Mindlin law, eqs. 60-66       operators   K_w, N, M, the linear rows (COO)
    contactmap    where contact forces go             dofmap      fields P, D, Z, storage order, ranks
    precision     base + increment state              projection  the L2 projection (KSP), eq. 81
    problem       residual/Jacobian, eqs. 122-126     postprocess forces and reduced residual
    solver        SNES/KSP of a run                   stepper     load path, cuts, polish
    diagnosis     what a failure means                simulation  scene → results (Python API)
    output        HDF5/XDMF results                   cli, plot, exact, options, interrupts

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
