"""SNES solver with the report's load path (§2.4.3): Fx first, then Fy (and M) with Fx held.

The problem (`problem.CoupledProblem`) owns residual and Jacobian; this module owns the PETSc
solver objects (SNES, KSP, PC, line search), the load stepping with step cutting, and the
convergence check, which raises `ConvergenceError` carrying the SNES reason, the load step,
the iteration count, the residual history and the worst contact.

Whether a failed load can be carried at all is decided from the mechanics, not guessed: the
axial stage decouples and its tension-capable extension has exactly one equilibrium
(`admissible`), so "contact k would open" (`ContactOpeningError`, bad input) is a proof that
the load needs tension there, and every other failure is a `ConvergenceError`.  A load path
whose first steps lie below the smallest admissible axial load starts at that load instead.
Every accepted step is checked against the validity bounds of the models (`validity`).

Defaults, all overridable by the usual PETSc options (prefix ``-snes_``, ``-ksp_``, ``-pc_``
…): Newton with a backtracking line search (`newtonls`, `bt`), a direct LU solve (`preonly`
+ `lu`), absolute tolerance 5e-11·‖F_ext‖ so the final residual is ≤ 1e-10·‖F_ext‖.  A
linear scene (the beam) uses `ksponly`: one factorization, one back-substitution a step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from petsc4py import PETSc

from .admissible import AxialFailure, AxialProblem, AxialSolution, admissible_above, smallest_admissible_fx
from .problem import CoupledProblem
from .validity import ValidityError, check_state, check_string_before_solving

__all__ = ["Solver", "SolveResult", "StepRecord", "ConvergenceError", "ContactOpeningError", "ValidityError",
           "load_path"]

SNES_REASONS = {v: k for k, v in vars(PETSc.SNES.ConvergedReason).items() if isinstance(v, int)}
KSP_REASONS = {v: k for k, v in vars(PETSc.KSP.ConvergedReason).items() if isinstance(v, int)}
# with the default tolerances `Solver._converged` stops Newton short of atol with this reason
SNES_REASONS[PETSc.SNES.ConvergedReason.DIVERGED_USER] = "DIVERGED_USER (Newton stopped above the tolerance)"


class ConvergenceError(RuntimeError):
    """The nonlinear solve of a load step failed even after step cutting."""

    def __init__(self, message, *, reason, step, load, iterations, history, worst_contact=None, ksp_reason=None,
                 linear_solver=None):
        if linear_solver:
            message = f"{message}; linear solver: {linear_solver}"
        super().__init__(message)
        self.linear_solver = linear_solver
        self.reason = reason
        self.reason_name = SNES_REASONS.get(reason, str(reason))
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


class _Inadmissible(Exception):
    """Internal: the first load step of a path lies below the admissible axial loads."""

    def __init__(self, target, solution):
        super().__init__()
        self.target = target
        self.solution = solution


@dataclass
class StepRecord:
    load: np.ndarray
    x: np.ndarray
    iterations: int
    reason: int
    residual: float
    history: np.ndarray
    seconds: float
    note: str = ""  # e.g. why the load path starts where it does (first step only)


@dataclass
class SolveResult:
    steps: list[StepRecord] = field(default_factory=list)
    complete: bool = False
    error: Exception | None = None
    fx_min: float | None = None  # smallest admissible Fx, when the path had to start there


def load_path(Fx, Fy, M=0.0, steps=1):
    """Targets of the load path: Fx in ``steps`` increments, then Fy and M with Fx held."""
    steps = int(steps)
    path = [np.array([Fx * k / steps, 0.0, 0.0]) for k in range(1, steps + 1)]
    if Fy != 0.0 or M != 0.0:
        path += [np.array([Fx, Fy * k / steps, M * k / steps]) for k in range(1, steps + 1)]
    return path


#: options that make the tolerances the user's: PETSc's own convergence test, no polish
TOLERANCE_OPTIONS = ("snes_rtol", "snes_atol", "snes_stol", "snes_max_it")
#: preconditioners that solve the linear system by themselves (the default KSP preonly suits
#: them); with any other -pc_type and no -ksp_type the KSP becomes GMRES
DIRECT_PCS = ("lu", "cholesky", "qr", "svd", "redundant")


def default_snes(comm, options_prefix: str, linear: bool, mpisize: int | None = None) -> PETSc.SNES:
    """A SNES with this application's default types (before the options database is read):
    ``ksponly`` for a linear problem, else ``newtonls`` with ``bt``; KSP ``preonly`` with a
    natural-order ``lu`` (serial) or ``redundant`` (parallel)."""
    snes = PETSc.SNES().create(comm=comm)
    snes.setOptionsPrefix(options_prefix)
    if linear:
        # K is constant: the problem assembles it once and never touches it again, so
        # the PC sees an unchanged matrix and keeps its one factorization
        snes.setType("ksponly")
    else:
        snes.setType("newtonls")
        snes.getLineSearch().setType("bt")
    ksp = snes.getKSP()
    ksp.setType("preonly")
    if (comm.getSize() if mpisize is None else mpisize) == 1:
        ksp.getPC().setType("lu")
        # the unknowns are stored in spatial order (banded operators): natural-order LU
        # fills only the band and, unlike nested dissection, meets no zero pivot at the
        # zero diagonal of the seed moment law (interior ω rows, eq. 66)
        ksp.getPC().setFactorOrdering("natural")
    else:
        # no parallel direct solver in this PETSc (no MUMPS, no SuperLU_dist): the default
        # gathers the distributed Jacobian on every rank and factors it there (PCREDUNDANT
        # with the same natural-order LU as in serial), so parallel runs reach exactly the
        # serial tolerance with the serial iteration counts.  The distributed residual and
        # Jacobian assembly are parallel; the factorization is not.  A scalable alternative
        # (measured in bench/REPORT.md): -ksp_type fgmres -ksp_gmres_restart 200 -pc_type
        # asm -sub_pc_type lu -sub_pc_factor_mat_ordering_type natural
        # -sub_pc_factor_shift_type nonzero (a subdomain's first interior ω row of the seed
        # moment law has a zero diagonal, hence the shift, and FGMRES monitors the true
        # residual of that shifted preconditioner).
        ksp.getPC().setType("redundant")
    return snes


class Solver:
    """SNES on a `CoupledProblem` with load stepping; ``options_prefix`` for PETSc options."""

    def __init__(self, problem: CoupledProblem, *, options_prefix: str = "", max_cuts: int = 10, rtol_load=5e-11,
                 monitor=None, initial_overlap_factor: float = 1.0, allow_large_deformation: bool = False):
        self.problem = problem
        self.prefix = options_prefix
        self.allow_large_deformation = allow_large_deformation
        self._axial = None
        self._why = ""  # why the mechanics could not decide, for the failure message
        self.max_cuts = max_cuts
        self.max_polish = 2
        self.rtol_load = rtol_load
        self.monitor = monitor
        self.initial_overlap_factor = initial_overlap_factor
        self.user_tolerances: tuple = ()
        self.ksp_switched = False
        self.inserted_options: list[str] = []  # defaults this solver put in the database
        self.snes = default_snes(problem.comm, options_prefix, problem.is_linear, problem.mpisize)
        self.F = problem.create_vec()
        self.X = problem.create_vec()
        self.J = problem.create_jacobian()
        self.snes.setFunction(problem.formFunction, self.F)
        self.snes.setJacobian(problem.formJacobian, self.J)
        if problem.mpisize > 1:
            opts = PETSc.Options()
            key = options_prefix + "redundant_pc_factor_mat_ordering_type"
            if not opts.hasName(key):
                opts.setValue(key, "natural")
                self.inserted_options.append(key)
        self.snes.setConvergenceHistory(length=1000, reset=True)
        self._configured = False
        self._shifted = False

    def configure(self, F_ref: float):
        """Default tolerances from the load scale, then the options database (it wins).

        Default: a step is accepted only with ‖R‖ ≤ atol = rtol_load·‖F_ext‖ (5e-11, so
        ≤ 1e-10‖F_ext‖ as the README promises); Newton that stops above it (stagnation at
        the float64 floor of a large increment, the step-size or relative test) is polished
        from a new base.  With any of -snes_rtol, -snes_atol, -snes_stol, -snes_max_it the
        tolerances are the user's: PETSc's own convergence test decides and nothing polishes
        beyond it."""
        opts = PETSc.Options()
        self.user_tolerances = tuple(k for k in TOLERANCE_OPTIONS if opts.hasName(self.prefix + k))
        atol = max(self.rtol_load * F_ref, 1e-300)
        self.snes.setTolerances(atol=atol, rtol=1e-14, max_it=50)
        self.snes.setFromOptions()
        self._choose_ksp(opts, atol)
        if not self.problem.is_linear:
            self.snes.setLineSearchPreCheck(self.problem.precheck)
            if not self.user_tolerances:
                self.snes.setConvergenceTest(self._converged)
            self._fnorms = []
        self._configured = True

    def _choose_ksp(self, opts, atol):
        """An iterative -pc_type (not one of DIRECT_PCS) without -ksp_type: the default
        ``preonly`` would apply the preconditioner once as if it were a solve, so the KSP
        becomes GMRES (right-preconditioned: its residual is the true one).  Newton keeps
        PETSc's KSP tolerances (inexact Newton); a linear scene's single solve gets
        atol = atol_SNES/2.  The user's other -ksp_ options still win."""
        ksp = self.snes.getKSP()
        p = self.prefix
        if (opts.hasName(p + "pc_type") and not opts.hasName(p + "ksp_type") and ksp.getType() == "preonly"
                and ksp.getPC().getType() not in DIRECT_PCS):
            ksp.setType("gmres")
            ksp.setPCSide(PETSc.PC.Side.RIGHT)
            if self.problem.is_linear:
                ksp.setTolerances(rtol=1e-14, atol=0.5 * atol)
            ksp.setFromOptions()
            self.ksp_switched = True

    def linear_solver(self) -> str:
        """The active KSP and PC, and the KSP's last converged reason, for error messages."""
        ksp = self.snes.getKSP()
        reason = ksp.getConvergedReason()
        text = f"KSP {ksp.getType()}, PC {ksp.getPC().getType()}"
        if reason != 0:  # 0: no linear solve in the failed step
            text += f", KSP reason {KSP_REASONS.get(reason, reason)}"
        if ksp.getType() == "preonly" and ksp.getPC().getType() not in DIRECT_PCS:
            text += (f" (KSP preonly applies the iterative PC {ksp.getPC().getType()} once; "
                     f"give -{self.prefix}ksp_type gmres)")
        return text

    # ------------------------------------------------------------------ initial guess
    def initial_guess(self, load):
        """Closed-form overlap δn(Fx) at every contact (never zero overlap), FE at rest,
        prescribed nodes from the projection of that guess.  Sets the problem's base state
        (overlaps stored exactly) and returns the guess."""
        pb = self.problem
        x = np.zeros(pb.n)
        if pb.Nc:
            Fx = float(load[0])
            if Fx <= 0.0:
                raise ContactOpeningError(
                    f"contact 1 would open at load step 1: the axial load Fx = {Fx:g} N must be > 0 "
                    "(Hertz contacts carry no tension)"
                )
            d = float(pb.law.overlap_for_force(Fx)) * self.initial_overlap_factor
            # overlaps d counted from the right end of the string, which stays at rest
            x[0 : pb.nP : 3] = d * np.arange(pb.Np - 1, -1, -1, dtype=float)
            if pb.coupled:
                x[pb.oD + pb.hat_dofs] = pb.projection.project(x[: pb.nP])
            pb.set_base_overlaps(x, np.full(pb.Nc, d))
        else:
            pb.reset_base(x)
        return x

    def _converged(self, snes, it, norms):
        """The default tolerances' test: converged only at ‖R‖ ≤ atol.  Newton that stops
        short of it — the relative or step-size test, or stagnation (‖R‖ decreasing by less
        than half while already below 1e-3 of its initial value: the float64 floor of a
        large increment, which the polish from a new base removes; iterating on costs a
        factorization each time for nothing) — returns DIVERGED_USER ("stopped above the
        tolerance"), never a convergence reason; `_solve_to` then polishes."""
        xnorm, ynorm, fnorm = norms
        R = PETSc.SNES.ConvergedReason
        rtol, atol, stol = snes.getTolerances()[:3]
        if not np.isfinite(fnorm):
            return R.DIVERGED_FUNCTION_NANORINF
        if it == 0:
            self._fnorms = [fnorm]
            return R.CONVERGED_FNORM_ABS if fnorm <= atol else R.CONVERGED_ITERATING
        self._fnorms.append(fnorm)
        f0 = self._fnorms[0]
        if fnorm <= atol:
            return R.CONVERGED_FNORM_ABS
        if (fnorm <= rtol * f0 or ynorm <= stol * xnorm
                or (it >= 2 and fnorm > 0.5 * self._fnorms[-2] and fnorm < 1e-3 * f0)):
            return R.DIVERGED_USER
        return R.CONVERGED_ITERATING

    # ------------------------------------------------------------------ one step
    def _solve_increment(self, load):
        """One SNES solve from the problem's base state (increment 0) to ``load``."""
        pb = self.problem
        pb.set_load(load)
        self.X.set(0.0)
        t0 = time.perf_counter()
        self.snes.solve(None, self.X)
        dt = time.perf_counter() - t0
        reason = self.snes.getConvergedReason()
        its = self.snes.getIterationNumber()
        hist = np.array(self.snes.getConvergenceHistory()[0], dtype=float)
        if pb.is_linear or hist.size == 0:
            # ksponly records no final norm: evaluate the residual at the solution
            self.snes.computeFunction(self.X, self.F)
            hist = np.append(hist, self.F.norm())
        return pb.to_logical(pb.gather_all(self.X)), reason, its, hist, float(hist[-1]), dt

    def _solve_to(self, load):
        """Solve a load step and fold the increment into the base.

        Default tolerances: when Newton stops above atol (`_converged`'s DIVERGED_USER) or
        fails within the float64 resolution of its increment (‖R‖ ≤ 1e-6‖F‖, e.g. the line
        search finds no decrease below that floor), the iterate is folded into the base and
        Newton is polished from the new base, where the increment, and so its rounding, is
        small; at most ``max_polish`` passes.  A linear scene's one solve (ksponly) that ends
        above atol is polished the same way: iterative refinement, the residual evaluated
        from the base in extended precision, the factorization reused.  The step is accepted
        only with ‖R‖ ≤ atol,
        and its reason is that of the last solve (a convergence reason).  With the user's
        tolerances PETSc's test decides alone: no polish."""
        pb = self.problem
        start = pb.base_state()
        atol = self.snes.getTolerances()[1]
        floor = 1e-6 * max(float(np.linalg.norm(load)), 1e-300)
        stopped = PETSc.SNES.ConvergedReason.DIVERGED_USER
        w, reason, its, hist, res, dt = self._solve_increment(load)
        passes = 0
        while (not self.user_tolerances and passes < self.max_polish and np.isfinite(res)
               and res > atol and (reason == stopped or reason > 0 or res <= floor)):
            pb.rebase(w)
            w, reason, its2, hist2, res, dt2 = self._solve_increment(load)
            its, hist, dt = its + its2, np.concatenate([hist, hist2]), dt + dt2
            passes += 1
        if reason > 0 and not self.user_tolerances and not res <= atol:
            # a solve that SNES calls converged (a linear scene's ksponly, a test's stub)
            # but that ended above the tolerance even after the polish
            reason = stopped
        if reason <= 0:
            pb.restore_base(start)  # the iterates are discarded
            return reason, its, hist, res, dt
        pb.rebase(w)
        return reason, its, hist, res, dt

    def axial(self) -> AxialProblem:
        """The tension-capable axial problem of this scene (built on first use)."""
        if self._axial is None:
            self._axial = AxialProblem(self.problem)
        return self._axial

    def _opening_error(self, sol: AxialSolution, step: int, fx_min=None, searched=True):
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

    def _admissible_path(self, path, exc: _Inadmissible):
        """The load path from the smallest admissible Fx on, when the final Fx is admissible;
        otherwise the `ContactOpeningError` of the final Fx."""
        ax = self.axial()
        fx_final = max(float(t[0]) for t in path)
        final = ax.solve(fx_final, start=exc.solution.x)
        if not final.converged:
            self._why = f"the tension-capable axial problem did not converge at Fx = {fx_final:g} N"
            return None
        if not final.admissible:
            up = admissible_above(ax, fx_final)
            fx_min = smallest_admissible_fx(ax, fx_final, up[0], good=up[1])[0] if up else None
            raise self._opening_error(final, 1, fx_min)
        fx_min, sol = smallest_admissible_fx(ax, float(exc.target[0]), fx_final, good=final)
        below = [t for t in path if t[1] == 0.0 and t[2] == 0.0 and t[0] <= fx_min]
        new = [np.array([fx_min, 0.0, 0.0])] + [t for t in path if not any(t is b for b in below)]
        k = exc.solution.worst
        note = (f"load path starts at Fx = {fx_min:.6g} N, the smallest admissible axial load (below it contact "
                f"{k + 1} would need tension: {-float(exc.solution.force[k]):.4g} N at Fx = {exc.target[0]:g} N); "
                f"{len(below)} step(s) below it skipped")
        return new, sol, fx_min, note

    def solve(self, path, result: SolveResult | None = None, on_step=None) -> SolveResult:
        """Follow the load path; cut a failed step in halves up to ``max_cuts`` times.  A path
        whose first load lies below the admissible axial loads starts at the smallest one."""
        pb = self.problem
        result = result or SolveResult()
        if not self._configured:
            self.configure(max(float(np.linalg.norm(path[-1])), 1e-300))
        path = [np.asarray(t, dtype=float) for t in path]
        if pb.Nc and not pb.coupled and not self.allow_large_deformation:
            check_string_before_solving(pb, max(float(t[0]) for t in path))
        try:
            self._follow(path, result, on_step)
        except _Inadmissible as exc:
            try:
                restart = self._admissible_path(path, exc)
            except AxialFailure as why:
                restart = None
                self._why = str(why)
            if restart is None:
                raise self._failure(exc.target, 1, 0, *self._last) from None
            new, sol, fx_min, note = restart
            result.fx_min = fx_min
            self._follow(new, result, on_step, first=sol, note=note)
        result.complete = True
        return result

    def _guess_from(self, sol: AxialSolution):
        """The axial equilibrium ``sol`` (every overlap > 0) as the base state of step 1."""
        self.problem.set_base_overlaps(sol.x, sol.dn)

    def _failure(self, load, step, cuts, reason, its, hist, res):
        pb = self.problem
        worst = pb.worst_contact()
        name = SNES_REASONS.get(reason, str(reason))
        where = "" if worst is None else f"; worst contact {worst[0]} (overlap {worst[1]:.3e} m)"
        ksp_reason = self.snes.getKSP().getConvergedReason()
        return ConvergenceError(
            f"SNES failed at load step {step} (load Fx={load[0]:g} N, Fy={load[1]:g} N, M={load[2]:g} N·m): "
            f"{name} after {its} iterations, residual {res:.3e}{where}; {cuts} step cuts tried"
            + (f"; {self._why}" if self._why else ""),
            reason=reason, step=step, load=load, iterations=its, history=hist, worst_contact=worst,
            ksp_reason=KSP_REASONS.get(ksp_reason, ksp_reason), linear_solver=self.linear_solver(),
        )

    def _follow(self, path, result, on_step, first: AxialSolution | None = None, note: str = ""):
        pb = self.problem
        if first is None:
            self.initial_guess(path[0])
        prev_load = np.zeros(3)
        step_no = 0
        exact = first  # an exact axial equilibrium to start a load from, when known
        for target in path:
            start = prev_load.copy()
            frac_done, frac_try = 0.0, 1.0
            cuts = 0
            retried = False
            while frac_done < 1.0:
                frac = min(1.0, frac_done + frac_try)
                load = start + frac * (target - start)
                if (pb.Nc and exact is not None and abs(exact.Fx - load[0]) <= 1e-12 * abs(load[0])
                        and load[1] == 0.0 and load[2] == 0.0):
                    self._guess_from(exact)  # the exact axial equilibrium of this load
                elif pb.Nc and step_no == 0:
                    self.initial_guess(load)  # closed-form overlap of this first load
                reason, its, hist, res, dt = self._solve_to(load)
                self._last = (reason, its, hist, res)
                if reason > 0:
                    if not self.allow_large_deformation:
                        check_state(pb, pb.base_x, step=step_no + 1, load=load)
                    step_no += 1
                    rec = StepRecord(load.copy(), pb.base_x.copy(), its, reason, res, hist, dt,
                                     note=note if step_no == 1 else "")
                    result.steps.append(rec)
                    if self.monitor:
                        self.monitor(step_no, rec)
                    if on_step:
                        on_step(result)
                    prev_load = load.copy()
                    frac_done = frac
                    frac_try = min(2.0 * frac_try, 1.0 - frac_done) if frac_done < 1.0 else frac_try
                    continue
                ksp = self.snes.getKSP()
                if (reason == PETSc.SNES.ConvergedReason.DIVERGED_LINEAR_SOLVE and not self._shifted
                        and ksp.getPC().getType() == "lu"
                        and ksp.getConvergedReason() == PETSc.KSP.ConvergedReason.DIVERGED_PCSETUP_FAILED):
                    # a zero pivot of the unpivoted LU (elimination order, not a singular
                    # Jacobian): shift the factorization and let GMRES recover the exact step
                    self._shifted = True
                    ksp.getPC().setFactorShift(shift_type=PETSc.Mat.FactorShiftType.NONZERO)
                    if ksp.getType() == "preonly":
                        ksp.setType("gmres")
                        ksp.setTolerances(rtol=1e-14, atol=0.0, max_it=200)
                    continue
                if pb.Nc and cuts == 0 and not retried and target[1] == 0.0 and target[2] == 0.0:
                    # the first failure of an axial target: can this load be carried at all?
                    # (the transverse stage is linear at the overlaps it inherits: nothing can
                    # open there, so its failures are solver failures)
                    retried = True
                    try:
                        verdict = self.axial().solve(float(target[0]), start=None if step_no == 0 else pb.base_x)
                    except AxialFailure as why:  # no verdict: an ordinary solver failure
                        verdict, self._why = None, str(why)
                    if verdict is not None and verdict.converged and not verdict.admissible:
                        if step_no == 0 and first is None:
                            raise _Inadmissible(target, verdict)
                        raise self._opening_error(verdict, step_no + 1, searched=False)
                    if verdict is not None and verdict.converged:
                        # admissible, and its axial equilibrium is known exactly: start the
                        # step again from it (Newton from the closed-form guess can stall)
                        exact = verdict
                        continue
                cuts += 1
                if cuts > self.max_cuts or pb.is_linear or (first is not None and step_no == 0):
                    raise self._failure(load, step_no + 1, cuts - 1, reason, its, hist, res)
                frac_try *= 0.5

    def destroy(self):
        for obj in (self.snes, self.F, self.X, self.J):
            obj.destroy()
        if self._axial is not None:
            self._axial.destroy()
