"""A bound-constrained least-squares fit with PETSc TAO: min ½‖r(s)‖² over lower ≤ s ≤ upper.

`minimize` gives TAO (serial, ``COMM_SELF``) the residual r and its Jacobian J (dense m × n)
for the least-squares types (brgn, pounders), the objective ½‖r‖² and its gradient Jᵀr for
every other type (blmvm, bqnls, lmvm, nm …), and the bounds.  The type and tolerances come from
the options database under the given prefix (``-tao_type``, ``-tao_max_it``, ``-tao_gatol``,
``-tao_monitor`` …, as any TAO); `check_tao_type` refuses an unknown type before anything runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from petsc4py import PETSc

from mpdem_petsc.errors import SceneError, TaoFailure
from mpdem_petsc.la.petsc import petsc_message

__all__ = ["tao_type_names", "check_tao_type", "TaoOutcome", "reason_name", "pounders_start", "minimize",
           "LEAST_SQUARES_TYPES"]

LEAST_SQUARES_TYPES = ("brgn", "pounders")


def tao_type_names() -> list[str]:

    return sorted({v for k, v in vars(PETSc.TAO.Type).items() if not k.startswith("_") and isinstance(v, str)})


def check_tao_type(name: str, value: str) -> None:
    """`SceneError` (one line naming the option and the allowed types) unless TAO knows the
    type ``value`` (PETSc's own registry decides, on a throwaway object)."""

    tao = PETSc.TAO().create(comm=PETSc.COMM_SELF)
    try:
        tao.setType(value)
    except PETSc.Error:
        raise SceneError(f"option -{name} {value}: unknown TAO type {value!r}; allowed: "
                         + ", ".join(t for t in tao_type_names() if t not in ("python", "shell"))) from None
    finally:
        tao.destroy()


@dataclass
class TaoOutcome:
    s: np.ndarray
    reason: int
    reason_name: str
    iterations: int
    tao_type: str
    variables: int  # how many TAO solved for (a held parameter is none of them)

    @property
    def converged(self) -> bool:
        return self.reason > 0


def reason_name(reason: int) -> str:

    R = PETSc.TAO.ConvergedReason
    names = {getattr(R, k): k for k in dir(R) if not k.startswith("_") and "ITERATING" not in k}
    return names.get(int(reason), str(reason))


def pounders_start(s0, lower, upper, delta, labels) -> np.ndarray:
    """The start of pounders, which needs its first simplex s0 + δ·e_k inside the upper bounds
    (PETSc: "X0 + delta > upper bound"): s0 moved down to upper − δ where it is closer to it;
    `SceneError` naming -tao_pounders_delta when a box is narrower than δ."""
    width = np.asarray(upper, float) - np.asarray(lower, float)
    for k in np.flatnonzero(width < delta):
        raise SceneError(f"option -tao_pounders_delta = {delta:g} is wider than the box of {labels[k]} in TAO's "
                         f"scaled variables ({width[k]:.3g}); allowed: tao_pounders_delta <= {width[k]:.3g}, "
                         "or wider fit_lower/fit_upper")
    return np.maximum(np.minimum(s0, upper - delta), lower)


def minimize(residual, jacobian, s0, lower, upper, m: int, prefix: str, labels=None) -> TaoOutcome:
    """Fit s (starting at ``s0``, within [lower, upper]) to min ½‖residual(s)‖²; ``residual(s)``
    returns r (m,), ``jacobian(s)`` J (m, n).  TAO reads its options under ``prefix``; ``labels``
    name the variables in messages.  Raises `SceneError` for options PETSc refuses (or a
    pounders step wider than the box), `TaoFailure` for a PETSc error inside the solve (an
    error of a callback propagates as itself)."""


    n = len(s0)
    comm = PETSc.COMM_SELF
    tao = PETSc.TAO().create(comm=comm)
    x, R, lo, hi = (PETSc.Vec().createSeq(k, comm=comm) for k in (n, m, n, n))
    J = PETSc.Mat().createDense([m, n], comm=comm)
    J.setUp()
    try:
        tao.setOptionsPrefix(prefix)
        tao.setType("brgn")
        try:
            tao.setFromOptions()
        except PETSc.Error as exc:
            raise SceneError(f"TAO options: PETSc refused them ({petsc_message(exc)})") from None
        kind = tao.getType()
        x0 = np.clip(s0, lower, upper)
        if kind == "pounders":
            delta = PETSc.Options().getReal(prefix + "tao_pounders_delta", 0.1)
            x0 = pounders_start(x0, lower, upper, delta, labels or [f"variable {k}" for k in range(n)])

        def form_residual(_tao, X, F):
            F.setArray(residual(X.getArray(readonly=True).copy()))

        def form_jacobian(_tao, X, Jm, _P):
            Jm.setValues(range(m), range(n), jacobian(X.getArray(readonly=True).copy()).ravel())
            Jm.assemble()

        def form_objective_gradient(_tao, X, G):
            s = X.getArray(readonly=True).copy()
            r = residual(s)
            G.setArray(jacobian(s).T @ r)
            return 0.5 * float(r @ r)

        tao.setResidual(form_residual, R)
        tao.setJacobianResidual(form_jacobian, J, J)
        if kind not in LEAST_SQUARES_TYPES:
            tao.setObjectiveGradient(form_objective_gradient, None)
            tao.setObjective(lambda _t, X: 0.5 * float(np.sum(residual(X.getArray(readonly=True).copy()) ** 2)))
        lo.setArray(lower)
        hi.setArray(upper)
        tao.setVariableBounds(lo, hi)
        x.setArray(x0)
        tao.setSolution(x)
        try:
            tao.solve()
        except PETSc.Error as exc:
            if exc.__cause__ is not None:  # raised in a callback (a solve of the rod): that error
                raise exc.__cause__ from None
            raise TaoFailure(f"TAO {kind} stopped on a PETSc error ({petsc_message(exc)})") from None
        reason = int(tao.getConvergedReason())
        return TaoOutcome(s=np.clip(x.getArray().copy(), lower, upper), reason=reason,
                          reason_name=reason_name(reason), iterations=int(tao.getIterationNumber()), tao_type=kind,
                          variables=n)
    finally:
        for o in (tao, x, R, lo, hi, J):
            o.destroy()
