"""Which axial loads a coupled scene can carry: the mechanics behind "contact k would open".

**The axial stage decouples.**  f_x depends on δn alone (eq. 60), the rod's u rows on u alone
(eq. 54, Q = 0), and the projection N, M and the ghost interpolation act field by field
(§2.4.3).  So the axial state (q_x of every sphere, u of every FE dof) is a function of Fx
alone, whatever Fy and M, and the transverse stage is linear at the overlaps it inherits
(f_y is linear in δt at fixed δn, f_ω linear in ω).  A contact can open only under Fx.

**A tension-capable problem with one solution.**  The axial equations (eq. 122, 125-126)
are the gradient of the partitioned energy

    Π(Q, D) = Σ_ε w_ε φ(δn_ε) + ½ Uᵀ K_w U − Fx q_x1,      φ' = f_x,   φ(δ) = (2/5) c δ^{5/2},

(w_ε = 1 or 1 − q̂_u, eqs. 114-115; K_w the weighted, q̄-scaled rod stiffness, eqs. 118-119),
where the prescribed nodes D̂ = B Q and the ghosts Q̂ = N D follow from the free dofs.  Replace
Hertz by its odd extension g(δ) = sign(δ) c |δ|^{3/2}, which carries tension: g is strictly
increasing, so φ is strictly convex on all of ℝ, and Π is strictly convex and coercive
whenever the overlaps and rod strains determine the axial state (true for every layout the
scenes accept: the clamp or the fixed sphere removes the rigid motion; it is what makes the
tangent nonsingular).  The extended problem therefore has **exactly one** equilibrium x_g,
and it coincides with the Hertz problem wherever every δn > 0.  Hence:

  * every δn > 0 at x_g  ⇒  x_g is *the* Hertz axial equilibrium: the load is admissible;
  * some δn_k ≤ 0 at x_g ⇒  the Hertz problem has no equilibrium at all (one with every
    δn > 0 would be a second equilibrium of the extended problem): contact k would need the
    tension −g(δn_k) — the claim of `ContactOpeningError`.

Why fig9 has a smallest admissible load: with q̂_u > 0 the rod takes part of the load and
hands it to the spheres through B_D̂Qᵀ = N M⁻¹, whose weights have both signs.  The rod's
force grows linearly with the displacements, the contacts' only as δn^{3/2}, so at small
Fx the (linear, stiff) rod dominates and the force it passes through a section of the string
overshoots Fx/q̂_u at some contact; at large Fx the spheres dominate and every contact is
compressed.  `smallest_admissible_fx` brackets the boundary and bisects on the sign of
min δn at x_g.

The extended problem is solved by Newton on the axial rows of the augmented system (the same
operators as `system.problem`, a third of its unknowns, sparse LU in the spatial order) with a
backtracking line search on Π, which decreases along every step because the tangent (its
Hertz part floored at 1e-9 of the closed-form stiffness where δn ≈ 0) is positive definite in
the reduced unknowns.  Every rank solves it redundantly on its own (the triplets are
replicated), so the verdict is the same on every rank.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from petsc4py import PETSc

from mpdem_petsc.errors import AxialFailure
from mpdem_petsc.la.aij import COOMatrix
from mpdem_petsc.la.defaults import configure_direct
from mpdem_petsc.model.element import dof_field

__all__ = ["AxialSolution", "AxialProblem", "smallest_admissible_fx", "admissible_above"]


@dataclass
class AxialSolution:
    """The equilibrium x_g of the tension-capable axial problem at load ``Fx``."""

    Fx: float
    x: np.ndarray  # logical state of the whole problem (transverse dofs zero)
    dn: np.ndarray  # (Nc,) overlaps δn at x_g (< 0: the contact would pull)
    force: np.ndarray  # (Nc,) contact forces g(δn) (< 0: tension)
    residual: float
    iterations: int
    tolerance: float

    @property
    def converged(self) -> bool:
        return bool(self.residual <= self.tolerance)

    @property
    def worst(self) -> int:
        """0-based index of the contact with the smallest overlap."""
        return int(np.argmin(self.dn))

    @property
    def admissible(self) -> bool:
        return bool(self.dn.size == 0 or np.min(self.dn) > 0.0)


class AxialProblem:
    """The axial rows of a `CoupledProblem` with the odd (tension-capable) Hertz law."""

    def __init__(self, pb, rtol: float = 1e-11, max_it: int = 200):
        self.pb = pb
        self.rtol = rtol
        self.max_it = max_it
        law = pb.law
        self.c = (4.0 / 3.0) * law.E0 * np.sqrt(law.R0)
        dm, cmap = pb.dofmap, pb.contact_map
        n = dm.n
        fe_u = np.nonzero(dof_field(dm.nD) == 0)[0] if dm.nD else np.zeros(0, np.int64)
        hat_u = fe_u[np.isin(fe_u, dm.hat_dofs)]
        A = np.concatenate([3 * np.arange(dm.Np), dm.fe_index(fe_u), dm.z_index_of_fe(hat_u)]).astype(np.int64)
        A = A[np.argsort(dm.perm[A], kind="stable")]  # spatial storage order: banded, natural LU
        self.A = A
        amap = np.full(n, -1, dtype=np.int64)
        amap[A] = np.arange(A.size)
        self.amap = amap
        self.nA = A.size
        # the linear rows restricted to the axial dofs; the decoupling means nothing is lost
        L = pb.L_triplets
        r, c, v = amap[L.rows], amap[L.cols], L.vals
        cross = ((r >= 0) != (c >= 0)) & (v != 0.0)
        if np.any(cross):
            raise RuntimeError("the axial rows of the coupled system are not decoupled (internal error)")
        keep = (r >= 0) & (c >= 0)
        self.Lr, self.Lc, self.Lv = r[keep], c[keep], v[keep]
        # contact f_x entries: +f_x on α (component 0), -f_x on β (component 3)
        comp = cmap.component
        s = np.nonzero((comp == 0) | (comp == 3))[0]
        self.crow = amap[cmap.row[s]]
        if np.any(self.crow < 0):
            raise RuntimeError("an axial contact force lands outside the axial rows (internal error)")
        self.ccoef = cmap.weight[s] * np.where(comp[s] == 0, 1.0, -1.0)
        self.cc = cmap.contact[s]
        self.ia = amap[cmap.dofs[:, 0]]  # q_x of sphere α of every contact
        self.ib = amap[cmap.dofs[:, 3]]  # q_x of sphere β
        self.w = pb.layout.contact_weights(pb.qhat)[:, 0] if pb.Nc else np.zeros(0)
        # energy of the rod: ½ Uᵀ K_w U over the u dofs
        if dm.Ne:
            K = pb.K_triplets
            fld = dof_field(dm.nD)
            ku = (fld[K.rows] == 0) & (fld[K.cols] == 0)
            self.Kr, self.Kc, self.Kv = amap[dm.fe_index(K.rows[ku])], amap[dm.fe_index(K.cols[ku])], K.vals[ku]
        else:
            self.Kr = self.Kc = np.zeros(0, np.int64)
            self.Kv = np.zeros(0)
        self.load_row = amap[0]
        # Jacobian pattern: linear part, then the two columns of every contact row
        rows = np.concatenate([self.Lr, np.repeat(self.crow, 2)])
        cols = np.concatenate([self.Lc, np.stack([self.ia[self.cc], self.ib[self.cc]], axis=1).ravel()])
        self.J = COOMatrix(rows, cols, (self.nA, self.nA), comm=PETSc.COMM_SELF)
        self.ksp = self._make_ksp(shifted=False)
        self._b = self.J.mat.createVecLeft()
        self._y = self.J.mat.createVecRight()
        self._shifted = False

    def _make_ksp(self, shifted):
        ksp = PETSc.KSP().create(comm=PETSc.COMM_SELF)
        configure_direct(ksp, "axial")
        pc = ksp.getPC()
        if shifted:
            ksp.setType("gmres")
            pc.setFactorShift(shift_type=PETSc.Mat.FactorShiftType.NONZERO)
            ksp.setTolerances(rtol=1e-14, atol=0.0, max_it=200)
        ksp.setOperators(self.J.mat)
        return ksp

    # ---------------------------------------------------------------- the extended law
    def g(self, dn):
        return self.c * np.sign(dn) * np.abs(dn) ** 1.5

    def dg(self, dn):
        return 1.5 * self.c * np.sqrt(np.abs(dn))

    def overlaps(self, xa):
        return xa[self.ia] - xa[self.ib]

    def residual(self, xa, Fx):
        r = np.bincount(self.Lr, self.Lv * xa[self.Lc], minlength=self.nA)
        if self.cc.size:
            f = self.g(self.overlaps(xa))
            r += np.bincount(self.crow, self.ccoef * f[self.cc], minlength=self.nA)
        r[self.load_row] -= Fx
        return r

    def energy(self, xa, Fx):
        dn = self.overlaps(xa)
        e = np.sum(self.w * 0.4 * self.c * np.abs(dn) ** 2.5)
        e += 0.5 * np.sum(self.Kv * xa[self.Kr] * xa[self.Kc])
        return e - Fx * xa[self.load_row]

    def _newton_step(self, xa, r, floor):
        k = np.maximum(self.dg(self.overlaps(xa)), floor)
        kv = self.ccoef * k[self.cc]
        self.J.fill(np.concatenate([self.Lv, np.stack([kv, -kv], axis=1).ravel()]))
        self.ksp.setOperators(self.J.mat)
        self._b.setArray(r)
        self.ksp.solve(self._b, self._y)
        if self.ksp.getConvergedReason() < 0 and not self._shifted:
            # a zero pivot of the unpivoted LU (the elimination order, not a singular tangent:
            # a free-floating string in B̂ is held only through the projection rows): a fresh
            # shifted factorization inside GMRES recovers the exact step
            self._shifted = True
            self.ksp.destroy()
            self.ksp = self._make_ksp(shifted=True)
            self.ksp.solve(self._b, self._y)
        if self.ksp.getConvergedReason() < 0:
            raise AxialFailure(f"the linear solve of the axial tangent failed (KSP reason "
                               f"{self.ksp.getConvergedReason()})")
        return self._y.getArray().copy()

    # ---------------------------------------------------------------- solve
    def initial(self, Fx):
        """Closed-form start: δn(Fx) at every contact from the right end, the rest at rest."""
        xa = np.zeros(self.nA)
        d = float(self.pb.law.overlap_for_force(abs(Fx)))
        xa[self.amap[3 * np.arange(self.pb.Np)]] = d * np.arange(self.pb.Np - 1, -1, -1, dtype=float)
        return xa

    def solve(self, Fx, start=None) -> AxialSolution:
        """The one equilibrium of the tension-capable axial problem at ``Fx``."""
        Fx = float(Fx)
        xa = self.initial(Fx) if start is None else np.asarray(start, dtype=float)[self.A].copy()
        floor = 1e-9 * float(self.dg(self.pb.law.overlap_for_force(max(abs(Fx), 1e-300))))
        r = self.residual(xa, Fx)
        rn = float(np.linalg.norm(r))
        it = 0
        constrained = False  # the linear rows hold after the first full step
        while rn > self._tolerance(xa, Fx) and it < self.max_it:
            y = self._newton_step(xa, r, floor)
            lam = 1.0
            if constrained:
                e0 = self.energy(xa, Fx)
                # Π decreases along -y: its slope there is -(∇Π·y) < 0 (tangent positive definite)
                while lam > 1e-12:
                    xt = xa - lam * y
                    rt = self.residual(xt, Fx)
                    if np.linalg.norm(rt) <= 0.5 * rn or self.energy(xt, Fx) < e0:
                        break
                    lam *= 0.5
            if lam <= 1e-12:
                break  # no decrease left: the float64 floor (converged only if every row is at it)
            xa = xa - lam * y
            constrained = True
            r = self.residual(xa, Fx)
            rn = float(np.linalg.norm(r))
            it += 1
        dn = self.overlaps(xa)
        x = np.zeros(self.pb.n)
        x[self.A] = xa
        tol = self._tolerance(xa, Fx)
        if rn > tol and it < self.max_it and float(np.max(np.abs(r))) <= self._row_floor(xa):
            # stalled with every row at its own float64 floor: as converged as float64 allows (the
            # 2-norm of n such rows is ≈ √n times a row's, above `_tolerance` for long strings:
            # at 10⁴ spheres and Fx = 10 kN, 1.05e-5 against 9.4e-6)
            tol = rn
        return AxialSolution(Fx, x, dn, self.g(dn), rn, it, tol)

    def _row_floor(self, xa):
        """The float64 floor of one k_s-scaled constraint row."""
        return 64.0 * np.finfo(float).eps * self.pb.ks * float(np.max(np.abs(xa)))

    def _tolerance(self, xa, Fx):
        """rtol·|Fx|, or the float64 floor of the k_s-scaled constraint rows when larger."""
        return max(self.rtol * abs(Fx), 64.0 * np.finfo(float).eps * self.pb.ks * float(np.max(np.abs(xa))), 1e-300)

    def destroy(self):
        for o in (self.ksp, self._b, self._y):
            o.destroy()
        self.J.destroy()


def _decided(sol: AxialSolution) -> AxialSolution:
    if not sol.converged:
        raise AxialFailure(f"the tension-capable axial problem did not converge at Fx = {sol.Fx:g} N "
                           f"(residual {sol.residual:.3e} after {sol.iterations} iterations)")
    return sol


def smallest_admissible_fx(axial: AxialProblem, fx_bad: float, fx_good: float, rtol: float = 1e-4,
                           good: AxialSolution | None = None):
    """Bisect (geometrically) between an inadmissible ``fx_bad`` and an admissible ``fx_good``
    to relative width ``rtol``: returns the admissible end and its `AxialSolution`."""
    good = good or _decided(axial.solve(fx_good))
    lo, hi = float(fx_bad), float(fx_good)
    while hi / lo - 1.0 > rtol:
        mid = np.sqrt(lo * hi)
        s = _decided(axial.solve(mid, start=good.x))
        if s.admissible:
            hi, good = mid, s
        else:
            lo = mid
    return hi, good


def admissible_above(axial: AxialProblem, fx: float, fx_cap: float = 1e12):
    """The first admissible load of fx·2^k (k = 1, 2, …) up to ``fx_cap``, or None."""
    f = float(fx)
    prev = None
    while f < fx_cap:
        f *= 2.0
        s = _decided(axial.solve(f, start=None if prev is None else prev.x))
        if s.admissible:
            return f, s
        prev = s
    return None
