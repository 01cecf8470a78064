"""The continuation policy: the report's load path (§2.4.3), step cutting, the start of each
step, and the passes that take a step to the tolerance.

* **Load path** (`load_path`): Fx first, then Fy (and M) with Fx held.
* **Step cutting**: a failed step is cut in halves (up to ``max_cuts`` times); after a
  success the trial fraction doubles again.
* **Initial guess**: the closed-form overlap δn(Fx) of the first load at every contact
  (never zero overlap), the FE at rest, the prescribed nodes from the projection of that
  guess; every later step starts from the previous accepted state.
* **Admissible start** (`system.admissible`): a failed axial target asks the tension-capable axial
  problem for its one equilibrium (`solvers.diagnosis.judge_axial_failure`).  Admissible: the step
  starts again from that exact equilibrium.  Inadmissible at the path's first step: the
  path starts at the smallest admissible Fx (the steps below it are dropped and reported);
  later in the path: `ContactOpeningError`.
* **Polish / rebase** (`LoadStepper.solve_to`): the converged increment is folded into the
  problem's base state; with the default tolerances Newton that stops above atol is
  polished from that new base (at most ``max_polish`` passes).
* **Jacobian reuse** (with the solver's default reuse, `static.solver` module docstring): a step
  after an accepted one starts with the factorization of the last Jacobian (the Euler
  predictor from the previous tangent), the polish passes go on with the current one, and a
  step that fails after reusing one is solved again with a fresh Jacobian at every
  iteration before it counts as failed (no cut, no verdict).

The SNES itself (types, tolerances, the convergence test, the zero-pivot fallback) is the
`static.solver.Solver`'s; this module only drives it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from petsc4py import PETSc

from mpdem_petsc.errors import AxialFailure, InadmissibleStart
from mpdem_petsc.io.pieces import owned_entities
from mpdem_petsc.model.validity import check_string_before_solving
from mpdem_petsc.solvers.diagnosis import (
    check_accepted,
    convergence_error,
    judge_axial_failure,
    nonpositive_fx_error,
    opening_error,
)
from mpdem_petsc.solvers.loadpath import SolveResult, StepRecord
from mpdem_petsc.system.admissible import AxialProblem, AxialSolution, admissible_above, smallest_admissible_fx
from mpdem_petsc.system.slabs import SlabStates

__all__ = ["LoadStepper"]


@dataclass
class _Walk:
    """One pass along a load path: the accepted steps so far and the exact axial
    equilibrium to start a load from, when known (``first``: the path's admissible start)."""

    first: AxialSolution | None
    note: str
    exact: AxialSolution | None
    step_no: int = 0
    prev_load: np.ndarray = field(default_factory=lambda: np.zeros(3))
    jacobians: int = 0  # the solver's Jacobian count at the last accepted step


@dataclass
class _Segment:
    """From the last accepted load to one target of the path, cut in fractions."""

    start: np.ndarray
    target: np.ndarray
    frac_done: float = 0.0
    frac_try: float = 1.0
    cuts: int = 0
    retried: bool = False  # the axial problem was asked about this target

    @property
    def axial(self) -> bool:
        return self.target[1] == 0.0 and self.target[2] == 0.0

    def next_load(self):
        frac = min(1.0, self.frac_done + self.frac_try)
        return frac, self.start + frac * (self.target - self.start)

    def advance(self, frac):
        self.frac_done = frac
        if self.frac_done < 1.0:
            self.frac_try = min(2.0 * self.frac_try, 1.0 - self.frac_done)


def _passes(pb, solver, load, max_polish: int):
    """The first solve of a load step from the current base, then at most ``max_polish``
    polish passes (`LoadStepper.solve_to`) with the `static.solver.Solver` ``solver`` of the problem
    ``pb``.  Returns (reason, iterations, history, ‖R‖, seconds, last increment);
    the base holds the earlier passes' increments."""
    atol = solver.snes.getTolerances()[1]
    floor = 1e-6 * max(float(np.linalg.norm(load)), 1e-300)
    stopped = PETSc.SNES.ConvergedReason.DIVERGED_USER
    user = bool(solver.user_tolerances)
    solver.early_polish = True
    try:
        w, reason, its, hist, res, dt = solver.solve_increment(load)
    finally:
        solver.early_polish = False
    solver.reused_passes = solver.reused_iterations
    passes = 0
    while (not user and passes < max_polish and np.isfinite(res)
           and res > atol and (reason == stopped or reason > 0 or res <= floor)):
        pb.rebase(w)
        solver.reuse_next = True  # the state barely moves: the current factorization
        w, reason, its2, hist2, res, dt2 = solver.solve_increment(load)
        solver.reused_passes += solver.reused_iterations
        its, hist, dt = its + its2, np.concatenate([hist, hist2]), dt + dt2
        passes += 1
    if reason > 0 and not user and not res <= atol:
        # a solve that SNES calls converged (a linear scene's ksponly, a test's stub)
        # but that ended above the tolerance even after the polish
        reason = stopped
    return reason, its, hist, res, dt, w


def _guess_hat(pb, q):
    """(local positions, values) of the owned D̂ rows of the first guess: the projection of the
    particle dofs q (owned, field order; `L2Projection.project_vec`), gathered from M's layout."""
    dm, proj = pb.dofmap, pb.projection
    aD, bD = dm.owned_range("D")
    j = np.arange(aD, bD)
    m = dm.zidx[aD:bD] if dm.rankmap is None else np.where(j < dm.nZ, j, -1)  # hat_dofs[m] = m
    hat = m >= 0
    Q = proj.N.createVecLeft()
    Q.setArray(q)
    Z = proj.project_vec(Q)
    gather = dm.gather(m[hat])
    values = np.array(gather(Z))
    for obj in (gather, Q, Z):
        obj.destroy()
    return dm.field_is()["D"].getIndices()[hat] - pb.r0, values


class LoadStepper:
    """Follows a load path with a `static.solver.Solver`'s SNES on its problem (see module doc)."""

    def __init__(self, solver, *, max_cuts: int = 10, max_polish: int = 2, monitor=None,
                 initial_overlap_factor: float = 1.0, allow_large_deformation: bool = False):
        self.solver = solver
        self.problem = solver.problem
        self.max_cuts = max_cuts
        self.max_polish = max_polish
        self.monitor = monitor
        self.initial_overlap_factor = initial_overlap_factor
        self.allow_large_deformation = allow_large_deformation
        self.why = ""  # why the mechanics could not decide, for the failure message
        self._axial = None
        self._slab_states = None  # (the validity check's slabs on several ranks: first use)
        self._last = None
        self._trusted = False  # the solver's factorization is of an accepted state's neighbourhood

    # ------------------------------------------------------------------ initial guess
    def initial_guess(self, load):
        """Closed-form overlap δn(Fx) at every contact (never zero overlap), FE at rest,
        prescribed nodes from the projection of that guess (`L2Projection.project_vec`).
        Sets the problem's base state (overlaps stored exactly) and returns the guess on this
        rank's owned rows (storage order)."""
        pb = self.problem
        rows = np.zeros(pb.nloc)
        if not pb.Nc:
            pb.reset_base_rows(rows)
            return rows
        Fx = float(load[0])
        if Fx <= 0.0:
            raise nonpositive_fx_error(Fx)
        d = float(pb.law.overlap_for_force(Fx)) * self.initial_overlap_factor
        dm = pb.dofmap
        fields = dm.field_is()
        # overlaps d counted from the right end of the string, which stays at rest: q_x of
        # particle i is d (Np - 1 - i), on the owned particle dofs [aP, bP)
        aP, bP = dm.owned_range("P")
        j = np.arange(aP, bP)
        q = np.zeros(j.size)
        qx = j % 3 == 0
        q[qx] = d * (pb.Np - 1 - j[qx] // 3).astype(float)
        rows[fields["P"].getIndices() - pb.r0] = q
        if pb.coupled:
            pos, values = _guess_hat(pb, q)
            rows[pos] = values
        pb.set_base_overlaps(rows, d, rows=True)
        return rows

    def _start_step(self, walk: _Walk, load):
        """The base state a load starts from: the exact axial equilibrium of this load when
        known, the closed-form guess of the path's first load, else the last accepted."""
        pb = self.problem
        exact = walk.exact
        if (pb.Nc and exact is not None and abs(exact.Fx - load[0]) <= 1e-12 * abs(load[0])
                and load[1] == 0.0 and load[2] == 0.0):
            pb.set_base_overlaps(exact.x, exact.dn)  # every overlap > 0
        elif pb.Nc and walk.step_no == 0:
            self.initial_guess(load)
        else:
            return
        self._trusted = False  # a new start: its own Jacobian

    # ------------------------------------------------------------------ polish / rebase
    def solve_to(self, load):
        """Solve a load step and fold the increment into the base.

        Default tolerances: when Newton stops above atol (`Solver._converged`'s
        DIVERGED_USER) or fails within the float64 resolution of its increment
        (‖R‖ ≤ 1e-6‖F‖, e.g. the line search finds no decrease below that floor), the
        iterate is folded into the base and Newton is polished from the new base, where the
        increment, and so its rounding, is small; at most ``max_polish`` passes.  A linear
        scene's one solve (ksponly) that ends above atol is polished the same way: iterative
        refinement, the residual evaluated from the base in extended precision, the
        factorization reused.  The step is accepted only with ‖R‖ ≤ atol, and its reason is
        that of the last solve (a convergence reason).  With the user's tolerances PETSc's
        test decides alone: no polish.  With the Jacobian reuse, a step that fails after
        reusing a factorization is solved once more from the same base with a fresh Jacobian
        at every iteration.  Returns (reason, iterations, history, ‖R‖, seconds)."""
        pb, solver = self.problem, self.solver
        start = pb.base_state()
        solver.reuse_next = self._trusted
        reason, its, hist, res, dt, w = _passes(pb, solver, load, self.max_polish)
        if reason <= 0 and solver.reused_passes:
            # a reused factorization may have misled the line search: the same load, Newton
            pb.restore_base(start)
            solver.fresh_only, solver.reuse_next = True, False
            try:
                reason, its2, hist2, res, dt2, w = _passes(pb, solver, load, self.max_polish)
            finally:
                solver.fresh_only = False
            its, hist, dt = its + its2, np.concatenate([hist, hist2]), dt + dt2
        if reason <= 0:
            pb.restore_base(start)  # the iterates are discarded
            self._trusted = False
            return reason, its, hist, res, dt
        pb.rebase(w)
        self._trusted = True
        return reason, its, hist, res, dt

    # ------------------------------------------------------------------ admissible start
    def axial(self) -> AxialProblem:
        """The tension-capable axial problem of this scene (built on first use)."""
        if self._axial is None:
            self._axial = AxialProblem(self.problem)
        return self._axial

    def _admissible_path(self, path, exc: InadmissibleStart):
        """The load path from the smallest admissible Fx on, when the final Fx is admissible;
        otherwise the `ContactOpeningError` of the final Fx."""
        ax = self.axial()
        fx_final = max(float(t[0]) for t in path)
        final = ax.solve(fx_final, start=exc.solution.x)
        if not final.converged:
            self.why = f"the tension-capable axial problem did not converge at Fx = {fx_final:g} N"
            return None
        if not final.admissible:
            up = admissible_above(ax, fx_final)
            fx_min = smallest_admissible_fx(ax, fx_final, up[0], good=up[1])[0] if up else None
            raise opening_error(final, 1, fx_min)
        fx_min, sol = smallest_admissible_fx(ax, float(exc.target[0]), fx_final, good=final)
        below = [t for t in path if t[1] == 0.0 and t[2] == 0.0 and t[0] <= fx_min]
        new = [np.array([fx_min, 0.0, 0.0])] + [t for t in path if not any(t is b for b in below)]
        k = exc.solution.worst
        note = (f"load path starts at Fx = {fx_min:.6g} N, the smallest admissible axial load (below it contact "
                f"{k + 1} would need tension: {-float(exc.solution.force[k]):.4g} N at Fx = {exc.target[0]:g} N); "
                f"{len(below)} step(s) below it skipped")
        return new, sol, fx_min, note

    def _restart_admissible(self, path, exc: InadmissibleStart, result, on_step):
        try:
            restart = self._admissible_path(path, exc)
        except AxialFailure as why:
            restart = None
            self.why = str(why)
        if restart is None:
            raise self._failure(exc.target, 1, 0, *self._last) from None
        new, sol, fx_min, note = restart
        result.fx_min = fx_min
        self._follow(new, result, on_step, first=sol, note=note)

    # ------------------------------------------------------------------ the path
    def run(self, path, result: SolveResult | None = None, on_step=None, resume=None) -> SolveResult:
        """Follow the load path; cut a failed step in halves up to ``max_cuts`` times.  A path
        whose first load lies below the admissible axial loads starts at the smallest one.
        ``resume``: the last accepted load of a checkpoint's steps (already in ``result``, its
        state the problem's base, `static.checkpoint`): the path goes on from there."""
        pb = self.problem
        result = result or SolveResult()
        path = [np.asarray(t, dtype=float) for t in path]
        if pb.Nc and not pb.coupled and not self.allow_large_deformation and path:
            check_string_before_solving(pb, max(float(t[0]) for t in path))
        try:
            self._follow(path, result, on_step, resume=resume)
        except InadmissibleStart as exc:
            self._restart_admissible(path, exc, result, on_step)
        result.complete = True
        return result

    def _follow(self, path, result, on_step, first: AxialSolution | None = None, note: str = "", resume=None):
        if first is None and resume is None and path:
            self.initial_guess(path[0])
        walk = _Walk(first=first, note=note, exact=first, jacobians=self.solver.n_jacobian)
        if resume is not None:
            walk.step_no, walk.prev_load = len(result.steps), np.array(resume, dtype=float)
        for target in path:
            seg = _Segment(walk.prev_load.copy(), target)
            while seg.frac_done < 1.0:
                frac, load = seg.next_load()
                self._start_step(walk, load)
                reason, its, hist, res, dt = self.solve_to(load)
                self._last = (reason, its, hist, res)
                if reason > 0:
                    rec = StepRecord(load.copy(), None, its, reason, res, hist, dt,
                                     jacobians=self.solver.n_jacobian - walk.jacobians)
                    walk.jacobians = self.solver.n_jacobian
                    self._accept(walk, load, rec, result, on_step)
                    seg.advance(frac)
                else:
                    self._after_failure(walk, seg, load)

    def _accept(self, walk: _Walk, load, rec: StepRecord, result, on_step):
        """A converged step: checked against the validity bounds, then recorded."""
        pb = self.problem
        if not self.allow_large_deformation:
            if pb.mpisize > 1:  # on this rank's slabs (`system.slabs`), no whole state
                check_accepted(pb, None, step=walk.step_no + 1, load=load, view=self._slabs().view(pb.state.base_rows))
            else:
                check_accepted(pb, pb.base_x, step=walk.step_no + 1, load=load)
        walk.step_no += 1
        rec.rows, rec.whole = pb.state.base_rows.copy(), pb.state.owned.whole
        rec.note = walk.note if walk.step_no == 1 else ""
        result.steps.append(rec)
        if self.monitor:
            self.monitor(walk.step_no, rec)
        if on_step:
            on_step(result)
        walk.prev_load = load.copy()

    def _after_failure(self, walk: _Walk, seg: _Segment, load):
        """A failed step: the shifted factorization after a zero pivot, then (first failure of
        an axial target) the verdict of the mechanics, then a cut; raises when none is left."""
        pb = self.problem
        if self.solver.shift_after_zero_pivot(self._last[0]):
            return  # the same load again, with the shifted factorization
        if self._ask_mechanics(walk, seg):
            return  # the same load again, from its exact axial equilibrium
        seg.cuts += 1
        if seg.cuts > self.max_cuts or pb.is_linear or (walk.first is not None and walk.step_no == 0):
            raise self._failure(load, walk.step_no + 1, seg.cuts - 1, *self._last)
        seg.frac_try *= 0.5

    def _ask_mechanics(self, walk: _Walk, seg: _Segment) -> bool:
        """The first failure of an axial target: can this load be carried at all?  (The
        transverse stage is linear at the overlaps it inherits: nothing can open there, so
        its failures are solver failures.)  True: admissible, start again from its exact
        axial equilibrium (Newton from the closed-form guess can stall)."""
        pb = self.problem
        if not (pb.Nc and seg.cuts == 0 and not seg.retried and seg.axial):
            return False
        seg.retried = True
        sol, why = judge_axial_failure(self.axial(), seg.target, None if walk.step_no == 0 else pb.base_x,
                                       step=walk.step_no + 1, may_move_start=walk.step_no == 0 and walk.first is None)
        if why is not None:
            self.why = why
        if sol is None:
            return False
        walk.exact = sol
        return True

    def _failure(self, load, step, cuts, reason, its, hist, res):
        solver = self.solver
        return convergence_error(self.problem, solver.snes.getKSP(), solver.prefix, load, step, cuts, reason, its,
                                 hist, res, why=self.why)

    def _slabs(self) -> SlabStates:
        if self._slab_states is None:
            pb = self.problem
            self._slab_states = SlabStates(pb, owned_entities(pb.dofmap, pb.Np, pb.Ne))
        return self._slab_states

    def destroy(self):
        if self._slab_states is not None:
            self._slab_states.destroy()
            self._slab_states = None
        if self._axial is not None:
            self._axial.destroy()
            self._axial = None
