"""Every exception of mpdem_petsc, in one module that imports neither petsc4py nor the rest of
the package (``import mpdem_petsc; mpdem_petsc.ConvergenceError`` loads numpy only).

Bad input is a `ValueError` (the driver's exit 2): `SceneError`, `LayoutError`, `ModelError`,
`ValidityError`, `ContactOpeningError`, `PetscOptionError`.  A failed computation is a
`RuntimeError` (exit 3): `ConvergenceError`, `GrowingMotionError`, `AxialFailure`, `TaoFailure`;
results that could not be written are an `OutputError` (exit 4).  `InadmissibleStart` is a
signal inside the load stepper, never seen by a user.
"""

from __future__ import annotations

import numpy as np

__all__ = ["AxialFailure", "ContactOpeningError", "ConvergenceError", "GrowingMotionError",
           "InadmissibleStart", "LayoutError", "ModelError", "OutputError", "PetscOptionError", "SceneError",
           "TaoFailure", "ValidityError"]


class SceneError(ValueError):
    """A parameter outside its allowed range, an unknown scene or option, a bad file."""


class LayoutError(ValueError):
    """An impossible placement of particles, mesh and overlap regions."""


class ModelError(ValueError):
    """A scene whose model cannot be set up (load on a constrained dof, singular layout …)."""


class ValidityError(ValueError):
    """An answer outside the validity of the models (large overlap, rotation or strain)."""

    def __init__(self, message, *, quantity, value, bound, index, step, load):
        super().__init__(message)
        self.quantity = quantity
        self.value = value
        self.bound = bound
        self.index = index  # 1-based contact / particle / node / element number
        self.step = step  # 1-based load step; 0 = before the first step
        self.load = None if load is None else np.asarray(load, dtype=float).copy()


class ConvergenceError(RuntimeError):
    """The nonlinear solve of a load step failed even after step cutting."""

    def __init__(self, message, *, reason, step, load, iterations, history, worst_contact=None, ksp_reason=None,
                 linear_solver=None, reason_name=None):
        if linear_solver:
            message = f"{message}; linear solver: {linear_solver}"
        super().__init__(message)
        self.linear_solver = linear_solver
        self.reason = reason
        self.reason_name = str(reason) if reason_name is None else reason_name
        self.ksp_reason = ksp_reason
        self.step = step
        self.load = load
        self.iterations = iterations
        self.history = history
        self.worst_contact = worst_contact


class ContactOpeningError(ValueError):
    """A load the model can carry only with tension in a Hertz contact (Hertz carries none):
    the unique equilibrium of the tension-capable axial problem pulls contact ``contact``
    (1-based) with ``tension`` N under ``load``; ``fx_min`` is the smallest admissible Fx."""

    def __init__(self, message, *, contact=None, load=None, tension=None, fx_min=None, step=None):
        super().__init__(message)
        self.contact = contact
        self.load = None if load is None else np.asarray(load, dtype=float).copy()
        self.tension = tension
        self.fx_min = fx_min
        self.step = step


class InadmissibleStart(Exception):
    """The first load step of a path lies below the admissible axial loads: not an error
    yet, the load stepper may start the path at the smallest admissible load instead."""

    def __init__(self, target, solution):
        super().__init__()
        self.target = target
        self.solution = solution


class AxialFailure(RuntimeError):
    """The tension-capable axial problem could not be solved: no verdict."""


class PetscOptionError(ValueError):
    """A PETSc option PETSc cannot use: unknown type, unreadable value (bad input, exit 2)."""


class OutputError(RuntimeError):
    """The results could not be written; no temporary file is left, earlier files untouched."""


class GrowingMotionError(RuntimeError):
    """A dynamic run whose energy grows without a source (the exit 3 of the driver)."""

    def __init__(self, message, *, step, time, ratio):
        super().__init__(message)
        self.step, self.time, self.ratio = step, time, ratio
        self.results = None


class TaoFailure(RuntimeError):
    """TAO stopped on a PETSc error inside its solve that no option of the user caused."""
