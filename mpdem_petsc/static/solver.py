"""The SNES of one run: PETSc solver objects, their defaults and the options prefix of the run.

The problem (`system.problem.CoupledProblem`) owns residual and Jacobian; `Solver` owns the PETSc
solver objects (SNES, KSP, PC, line search) and their set-up; the load path, step cutting,
the admissible start and the polish passes are the `static.continuation.LoadStepper`'s, and every
failure's verdict and message the `solvers.diagnosis` module's (its errors are importable from here).

Defaults, all overridable by the usual PETSc options (prefix ``-snes_``, ``-ksp_``, ``-pc_``
…): Newton with a backtracking line search (`newtonls`, `bt`), a direct LU solve (`preonly`
+ `lu`; in parallel the substructured direct solve of `la.spike`), absolute tolerance 5e-11·‖F_ext‖ so the final residual is ≤ 1e-10·‖F_ext‖.  A
linear scene (the beam) uses `ksponly`: one factorization, one back-substitution a step.

Jacobian reuse (default, `Solver._converged`): a Newton iteration costs a Jacobian and an LU
factorization, a chord iteration with the current factorization a residual and two
triangular solves (about a sixth of it at 10⁵).  So the factorization of the last Jacobian
is kept for the next load step's first iteration (the Euler predictor δx = J⁻¹ΔF of the
previous tangent) and for the polish passes (the state barely moves), and kept on while it
contracts ‖R‖ by at least ``REUSE_RATIO`` per iteration; an iteration that contracts less
takes a fresh Jacobian for the next one.  Newton stops for the polish as soon as ‖R‖ ≤
``EARLY_POLISH``·‖R₀‖: below that the float64 resolution of a large increment, not the
linearization, limits it, and a polish pass from the new base with the current
factorization is cheaper than another Newton iteration.  Any of `LAG_OPTIONS`
(``-snes_lag_jacobian 1`` for a fresh Jacobian at every iteration), the user's tolerances or
another SNES type than ``newtonls`` turn this off: then PETSc's own lagging applies.

Options prefix: the API's prefix (``mpdem_<n>_``, empty for the driver) followed, in a scene
of several runs (fig8's ``de`` and ``fe``, fig4's ``ne2`` …), by the run's name and ``_``:
``-fe_ksp_type gmres`` reaches run fe alone.  An option without a run prefix applies to
every run that does not give its own (`RunOptions`).
"""

from __future__ import annotations

import time

import numpy as np
from petsc4py import PETSc

from mpdem_petsc.la.defaults import default_snes
from mpdem_petsc.la.petsc import set_lag_jacobian
from mpdem_petsc.solvers.diagnosis import is_direct, linear_solver_text
from mpdem_petsc.solvers.loadpath import SolveResult
from mpdem_petsc.solvers.options import check_values, is_object_option
from mpdem_petsc.static.continuation import LoadStepper
from mpdem_petsc.system.problem import CoupledProblem

__all__ = ["Solver", "RunOptions", "run_prefixes", "check_run_options", "TOLERANCE_OPTIONS", "LAG_OPTIONS",
           "REUSE_RATIO", "EARLY_POLISH"]

#: options that make the tolerances the user's: PETSc's own convergence test, no polish
TOLERANCE_OPTIONS = ("snes_rtol", "snes_atol", "snes_stol", "snes_max_it")
#: options that make the Jacobian's lagging the user's (PETSc's, no reuse of our own)
LAG_OPTIONS = ("snes_lag_jacobian", "snes_lag_jacobian_persists", "snes_lag_preconditioner",
               "snes_lag_preconditioner_persists")
#: a reused factorization is kept while each iteration divides ‖R‖ by at least 1/REUSE_RATIO
REUSE_RATIO = 0.1
#: a step's Newton stops for the polish once ‖R‖ ≤ EARLY_POLISH·‖R₀‖
EARLY_POLISH = 1e-5


# ---------------------------------------------------------------------- per-run options
def run_prefixes(names) -> list[str]:
    """The run part of the options prefix of each run: none for a scene of one run (its
    options are unprefixed, as in any PETSc code), ``NAME_`` for each of several."""
    names = list(names)
    return [f"{n}_" for n in names] if len(names) > 1 else ["" for _ in names]


def _object_option(name: str) -> bool:

    return is_object_option(name)


class RunOptions:
    """The PETSc options of one run of a multi-run scene, prefix ``base + run``.

    `inherit` copies every PETSc object option under ``base`` that no run of the scene claims
    (its name does not start with one of ``runs``) to ``base + run + name``, unless the run
    gives that option itself: so ``-snes_max_it 0`` reaches every run, ``-de_snes_max_it 1``
    run de alone, and wins there over ``-snes_max_it``.  `release` removes the copies; a copy
    PETSc read marks its original read (PetscOptionsUsed), so the after-run check of unused
    options judges the options the user gave.  A scene of one run (``run`` empty) copies
    nothing: its options are read where they are."""

    def __init__(self, base: str = "", run: str = "", runs=()):
        self.base = base
        self.run = run
        self.runs = tuple(runs) or ((run,) if run else ())
        self.copies: dict[str, str] = {}  # copy → original

    @property
    def prefix(self) -> str:
        return self.base + self.run

    def inherit(self) -> None:
        if not self.run:
            return
        opts = PETSc.Options()
        allv = opts.getAll()
        for name, value in allv.items():
            if not name.startswith(self.base):
                continue
            rest = name[len(self.base):]
            if any(rest.startswith(r) for r in self.runs) or not _object_option(rest):
                continue
            copy = self.prefix + rest
            if copy not in allv:
                opts.setValue(copy, value)
                self.copies[copy] = name

    def release(self, record_use: bool = True) -> None:
        opts = PETSc.Options()
        present = opts.getAll()  # (not hasName: PetscOptionsHasName marks an option used)
        for copy, original in self.copies.items():
            if copy not in present:
                continue
            if record_use and opts.used(copy) and original in present:
                opts.getString(original, "")  # PETSc read it for this run: marks the original used
            opts.delValue(copy)
        self.copies = {}


def check_run_options(base: str, prefixes, linear: bool) -> None:
    """Before the set-up: the values of the run-prefixed options (with what each run
    inherits) on throwaway solver objects, as `solvers.options.check_values` does for ``base``;
    raises `solvers.options.PetscOptionError` naming the option."""

    for rp in prefixes:
        if not rp:
            continue
        run = RunOptions(base, rp, prefixes)
        run.inherit()
        try:
            check_values(base + rp, linear=linear)
        finally:
            run.release(record_use=False)


# ---------------------------------------------------------------------- the solver
class Solver:
    """SNES on a `CoupledProblem`; ``options_prefix`` (the API's) + ``run_prefix`` (a run of a
    multi-run scene, one of ``run_prefixes``) for PETSc options.  `solve` follows a load path
    with a `LoadStepper` (the keyword arguments after ``run_prefixes`` are its policy)."""

    def __init__(self, problem: CoupledProblem, *, options_prefix: str = "", run_prefix: str = "",
                 run_prefixes=(), max_cuts: int = 10, rtol_load=5e-11, monitor=None,
                 initial_overlap_factor: float = 1.0, allow_large_deformation: bool = False):
        self.problem = problem
        self.options = RunOptions(options_prefix, run_prefix, run_prefixes)
        self.options.inherit()
        self.prefix = self.options.prefix
        self.rtol_load = rtol_load
        self.user_tolerances: tuple = ()
        self.ksp_switched = False
        self.inserted_options: list[str] = []  # defaults this solver put in the database
        self.snes = default_snes(problem.comm, self.prefix, problem.is_linear, problem.mpisize)
        self.F = problem.create_vec()
        self.X = problem.create_vec()
        self.J = problem.create_jacobian()
        self.snes.setFunction(problem.formFunction, self.F)
        self.snes.setJacobian(self._jacobian, self.J)
        if problem.mpisize > 1:
            opts = PETSc.Options()
            key = self.prefix + "redundant_pc_factor_mat_ordering_type"
            if not opts.hasName(key):
                opts.setValue(key, "natural")
                self.inserted_options.append(key)
        self.snes.setConvergenceHistory(length=1000, reset=True)
        self._configured = False
        self._shifted = False
        self._fnorms: list[float] = []
        # Jacobian reuse (module docstring)
        self.reuse_jacobian = False  # the default reuse is on (configure)
        self.reuse_next = False  # the stepper: the next solve may start with the current factorization
        self.fresh_only = False  # the stepper: this solve takes a fresh Jacobian at every iteration
        self.early_polish = False  # the stepper: this solve stops for the polish at EARLY_POLISH·‖R₀‖
        self.n_jacobian = 0  # Jacobian evaluations (each one a numeric factorization with LU)
        self.reused_iterations = 0  # iterations of the last solve with a reused Jacobian
        self.reused_passes = 0  # the same over the stepper's passes of the current step
        self._nj_seen = 0
        self.stepper = LoadStepper(self, max_cuts=max_cuts, monitor=monitor,
                                   initial_overlap_factor=initial_overlap_factor,
                                   allow_large_deformation=allow_large_deformation)

    # ------------------------------------------------------------------ set-up
    def configure(self, F_ref: float):
        """Default tolerances from the load scale, then the options database (it wins).

        Default: a step is accepted only with ‖R‖ ≤ atol = rtol_load·‖F_ext‖ (5e-11, so
        ≤ 1e-10‖F_ext‖ as docs/guide/driver.md promises); Newton that stops above it (stagnation at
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
        self._name_field_splits()
        if not self.problem.is_linear:
            self.snes.setLineSearchPreCheck(self.problem.precheck)
            if not self.user_tolerances:
                self.snes.setConvergenceTest(self._converged)
            self._fnorms = []
            user_lag = any(opts.hasName(self.prefix + k) for k in LAG_OPTIONS)
            self.reuse_jacobian = (not self.user_tolerances and not user_lag
                                   and self.snes.getType() == "newtonls" and set_lag_jacobian(self.snes, 1))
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
                and not is_direct(ksp.getPC())):
            ksp.setType("gmres")
            ksp.setPCSide(PETSc.PC.Side.RIGHT)
            if self.problem.is_linear:
                ksp.setTolerances(rtol=1e-14, atol=0.5 * atol)
            ksp.setFromOptions()
            self.ksp_switched = True

    def _name_field_splits(self):
        """``-pc_type fieldsplit``: the splits are the problem's fields P (particles), D (FE
        dofs) and Z (forces on the prescribed nodes), those that are not empty, by name, so
        ``-fieldsplit_P_pc_type lu`` … configure them (PCFieldSplitSetIS)."""
        pc = self.snes.getKSP().getPC()
        if pc.getType() != "fieldsplit" or not hasattr(self.problem, "dofmap"):
            return
        pc.setFieldSplitIS(*self.problem.dofmap.field_is().items())

    def linear_solver(self) -> str:
        """The active KSP and PC, and the KSP's last converged reason, for error messages."""
        return linear_solver_text(self.snes.getKSP(), self.prefix)

    def _jacobian(self, snes, X, J, P):
        self.n_jacobian += 1
        self.problem.formJacobian(snes, X, J, P)

    def _converged(self, snes, it, norms):
        """The default tolerances' test: converged only at ‖R‖ ≤ atol.  Newton that stops
        short of it — the relative or step-size test, or stagnation (‖R‖ decreasing by less
        than half while already below 1e-3 of its initial value: the float64 floor of a
        large increment, which the polish from a new base removes; iterating on costs a
        factorization each time for nothing), or with the Jacobian reuse ‖R‖ ≤
        EARLY_POLISH·‖R₀‖ in a step's first solve — returns DIVERGED_USER ("stopped above
        the tolerance"), never a convergence reason; the stepper then polishes.  With the
        reuse it also chooses the next iteration's Jacobian (`_next_jacobian`)."""
        reason = self._test(snes, it, norms)
        if reason != PETSc.SNES.ConvergedReason.CONVERGED_ITERATING and self.reuse_jacobian:
            set_lag_jacobian(snes, 1)  # the solve ends: -snes_view shows PETSc's default again
        return reason

    def _test(self, snes, it, norms):
        xnorm, ynorm, fnorm = norms
        R = PETSc.SNES.ConvergedReason
        rtol, atol, stol = snes.getTolerances()[:3]
        reused = self.n_jacobian == self._nj_seen  # no Jacobian since the last test
        self._nj_seen = self.n_jacobian
        if not np.isfinite(fnorm):
            return R.DIVERGED_FUNCTION_NANORINF
        if it == 0:
            self._fnorms = [fnorm]
            self.reused_iterations = 0
            if fnorm <= atol:
                return R.CONVERGED_FNORM_ABS
            self._next_jacobian(snes, reuse=self.reuse_next)
            return R.CONVERGED_ITERATING
        self._fnorms.append(fnorm)
        self.reused_iterations += reused
        f0, ratio = self._fnorms[0], fnorm / self._fnorms[-2]
        if fnorm <= atol:
            return R.CONVERGED_FNORM_ABS
        if (fnorm <= rtol * f0 or ynorm <= stol * xnorm
                or (it >= 2 and fnorm > 0.5 * self._fnorms[-2] and fnorm < 1e-3 * f0)
                or (self.reuse_jacobian and self.early_polish and fnorm <= EARLY_POLISH * f0)):
            return R.DIVERGED_USER
        # a reused factorization that still contracts well is kept; a fresh one is Newton's
        self._next_jacobian(snes, reuse=reused and ratio <= REUSE_RATIO)
        return R.CONVERGED_ITERATING

    def _next_jacobian(self, snes, reuse: bool):
        """The next iteration's Jacobian (reuse on): the current one, with its
        factorization (PETSc's lag -1), or a fresh one (lag 1)."""
        if self.reuse_jacobian:
            set_lag_jacobian(snes, -1 if reuse and not self.fresh_only and self.n_jacobian else 1)

    def shift_after_zero_pivot(self, reason) -> bool:
        """A failed linear solve at a zero pivot of the unpivoted LU (the elimination order,
        not a singular Jacobian): shift the factorization (once) and let GMRES recover the
        exact step.  True when it did (the step is to be solved again)."""
        ksp = self.snes.getKSP()
        if (reason != PETSc.SNES.ConvergedReason.DIVERGED_LINEAR_SOLVE or self._shifted
                or ksp.getPC().getType() != "lu"
                or ksp.getConvergedReason() != PETSc.KSP.ConvergedReason.DIVERGED_PCSETUP_FAILED):
            return False
        self._shifted = True
        self.reuse_next = False  # the shifted factorization is a new one
        ksp.getPC().setFactorShift(shift_type=PETSc.Mat.FactorShiftType.NONZERO)
        if ksp.getType() == "preonly":
            ksp.setType("gmres")
            ksp.setTolerances(rtol=1e-14, atol=0.0, max_it=200)
        return True

    # ------------------------------------------------------------------ solves
    def solve_increment(self, load):
        """One SNES solve from the problem's base state (increment 0) to ``load``: the
        increment on this rank's owned rows (storage order, a copy: `CoupledProblem.rebase`
        folds it into the base locally), the reason, iterations, residual history, final ‖R‖,
        seconds."""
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
        return self.X.getArray(readonly=True).copy(), reason, its, hist, float(hist[-1]), dt

    def solve(self, path, result: SolveResult | None = None, on_step=None, resume=None) -> SolveResult:
        """Follow the load path (`LoadStepper.run`; ``resume``: a restart's last load), configured
        first if not yet."""
        if not self._configured:
            self.configure(max(float(np.linalg.norm(path[-1])), 1e-300))
        self.options.inherit()  # the late-read options of the run (viewers) after a release
        return self.stepper.run(path, result, on_step, resume=resume)

    def release_options(self) -> None:
        """The run's copies of the unprefixed options leave the database (their use kept)."""
        self.options.release()

    def destroy(self):
        self.release_options()
        for obj in (self.snes, self.F, self.X, self.J):
            obj.destroy()
        self.stepper.destroy()
