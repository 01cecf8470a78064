"""Why a load step failed, and what the user is told: the error types and their messages.

Three outcomes of a run that does not complete, decided from the mechanics, never guessed:

* `ContactOpeningError` (bad input, exit 2): the load needs tension in a Hertz contact.  The
  axial stage decouples and its tension-capable extension has exactly one equilibrium
  (`system.admissible`), so an inadmissible verdict there is a proof (`judge_axial_failure`);
* `ValidityError` (bad input, exit 2, from `model.validity`): an accepted step outside the
  validity bounds of the models (`check_accepted`);
* `ConvergenceError` (solver failure, exit 3): every other failure, with the SNES reason, the
  load step, the iterations, the residual history, the worst contact and the active linear
  solver (`convergence_error`, `linear_solver_text`).
"""

from __future__ import annotations

from petsc4py import PETSc

from mpdem_petsc.errors import AxialFailure, ContactOpeningError, ConvergenceError, InadmissibleStart
from mpdem_petsc.la.spike import is_spike
from mpdem_petsc.model.validity import check_state
from mpdem_petsc.system.admissible import AxialSolution

__all__ = ["SNES_REASONS", "KSP_REASONS", "DIRECT_PCS", "is_direct", "linear_solver_text", "opening_error",
           "nonpositive_fx_error", "convergence_error", "judge_axial_failure", "check_accepted"]

SNES_REASONS = {v: k for k, v in vars(PETSc.SNES.ConvergedReason).items() if isinstance(v, int)}
KSP_REASONS = {v: k for k, v in vars(PETSc.KSP.ConvergedReason).items() if isinstance(v, int)}
# with the default tolerances `Solver._converged` stops Newton short of atol with this reason
SNES_REASONS[PETSc.SNES.ConvergedReason.DIVERGED_USER] = "DIVERGED_USER (Newton stopped above the tolerance)"

#: preconditioners that solve the linear system by themselves (the default KSP preonly suits
#: them); with any other -pc_type and no -ksp_type the KSP becomes GMRES
DIRECT_PCS = ("lu", "cholesky", "qr", "svd", "redundant")


def is_direct(pc: PETSc.PC) -> bool:
    """Is ``pc`` a direct solve: one of DIRECT_PCS, or the substructured direct solve of
    `la.spike` (a python PC)?"""

    return pc.getType() in DIRECT_PCS or is_spike(pc)


def linear_solver_text(ksp: PETSc.KSP, prefix: str) -> str:
    """The active KSP and PC, and the KSP's last converged reason, for error messages;
    ``prefix`` is the options prefix of the solver (named in the hint)."""
    reason = ksp.getConvergedReason()
    pc = ksp.getPC().getType()
    text = f"KSP {ksp.getType()}, PC {pc}"
    if reason != 0:  # 0: no linear solve in the failed step
        text += f", KSP reason {KSP_REASONS.get(reason, reason)}"
    if ksp.getType() == "preonly" and not is_direct(ksp.getPC()):
        text += f" (KSP preonly applies the iterative PC {pc} once; give -{prefix}ksp_type gmres)"
    return text


def nonpositive_fx_error(Fx: float) -> ContactOpeningError:
    """The first load of a string of contacts pulls (Fx ≤ 0): every contact would open."""
    return ContactOpeningError(
        f"contact 1 would open at load step 1: the axial load Fx = {Fx:g} N must be > 0 "
        "(Hertz contacts carry no tension)"
    )


def opening_error(sol: AxialSolution, step: int, fx_min=None, searched=True) -> ContactOpeningError:
    """The error of an inadmissible axial equilibrium ``sol``: its worst contact, the tension
    it needs, and (``searched``) the admissible range ``Fx >= fx_min`` or that none exists."""
    k = sol.worst
    tension = -float(sol.force[k])
    rng = ""
    if searched:
        rng = (f"; allowed: Fx >= {fx_min:.6g} N for this scene" if fx_min is not None
               else "; no Fx up to 1e12 N is admissible for this scene")
    return ContactOpeningError(
        f"contact {k + 1} would open under Fx = {sol.Fx:g} N (load step {step}): the one equilibrium of the "
        f"axial problem with a tension-capable contact law pulls it with {tension:.4g} N "
        f"(Hertz contacts carry no tension){rng}",
        contact=k + 1, load=(sol.Fx, 0.0, 0.0), tension=tension, fx_min=fx_min, step=step,
    )


def convergence_error(problem, ksp: PETSc.KSP, prefix: str, load, step, cuts, reason, its, hist, res,
                      why: str = "") -> ConvergenceError:
    """The solver failure of load step ``step`` after ``cuts`` step cuts; ``why`` says why
    the mechanics could not decide (empty when they were not asked or did decide)."""
    worst = problem.worst_contact()
    name = SNES_REASONS.get(reason, str(reason))
    where = "" if worst is None else f"; worst contact {worst[0]} (overlap {worst[1]:.3e} m)"
    ksp_reason = ksp.getConvergedReason()
    return ConvergenceError(
        f"SNES failed at load step {step} (load Fx={load[0]:g} N, Fy={load[1]:g} N, M={load[2]:g} N·m): "
        f"{name} after {its} iterations, residual {res:.3e}{where}; {cuts} step cuts tried"
        + (f"; {why}" if why else ""),
        reason=reason, reason_name=name, step=step, load=load, iterations=its, history=hist, worst_contact=worst,
        ksp_reason=KSP_REASONS.get(ksp_reason, ksp_reason), linear_solver=linear_solver_text(ksp, prefix),
    )


def judge_axial_failure(axial, target, start, *, step: int, may_move_start: bool):
    """Decide a failed axial load step (``target`` = (Fx, 0, 0)) from the tension-capable
    axial problem ``axial`` (started from ``start``, or its own guess with None).

    Returns ``(solution, why)``: ``solution`` the exact axial equilibrium of an admissible
    load (the step may start again from it), or None: an ordinary solver failure, with
    ``why`` the reason the mechanics gave no verdict (None when they gave one).  An
    inadmissible load raises `InadmissibleStart` when the path may still move its start
    (``may_move_start``: the first step of the path), else `ContactOpeningError`."""
    try:
        verdict = axial.solve(float(target[0]), start=start)
    except AxialFailure as exc:  # no verdict: an ordinary solver failure
        return None, str(exc)
    if not verdict.converged:
        return None, None
    if not verdict.admissible:
        if may_move_start:
            raise InadmissibleStart(target, verdict)
        raise opening_error(verdict, step, searched=False)
    return verdict, None


def check_accepted(problem, x, *, step: int, load, view=None) -> None:
    """A converged step is accepted only inside the validity bounds of the models: else
    `ValidityError` (bad input: the answer is outside what the models describe).  ``view``:
    this rank's slabs of the state instead of the whole x (`system.slabs.SlabStates.view`)."""
    check_state(problem, x, step=step, load=load, view=view)
