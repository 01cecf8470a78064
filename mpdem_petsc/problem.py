"""The coupled DE–FE problem (report §2.4.3-2.4.4, eqs. 122 and 125-126) as SNES callbacks.

Unknowns.  The reduced equations of the report are written in the free particle dofs Q and
the free nodal dofs D only; the prescribed quantities follow from them,

    D̂ = B_D̂Q Q = M⁻¹ N_QD̂ᵀ Q                      (eqs. 81, 88-90)
    Q̂ = B_Q̂Q Q + B_Q̂D D = N_Q̂D̂ D̂ + N_Q̂D D          (eqs. 78, 82, 89)

and eqs. 125-126 (eq. 122 is the special case B̃ = ∅) read

    R^Q = F^INT,Q + B_Q̂Qᵀ F^INT,Q̂ + B_D̂Qᵀ F^INT,D̂ - F^EXT,Q = 0
    R^D = B_Q̂Dᵀ F^INT,Q̂ + F^INT,D - F^EXT,D = 0.

B_D̂Q = M⁻¹N_QD̂ᵀ is dense (M⁻¹ is), so is its product with K^D: forming them cannot scale.
We solve instead the *augmented sparse system* in x = [P, Ď, Z], where P holds every
particle's (q_x, q_y, ω) (free, ghost and fixed), Ď every FE dof, and Z = k_s⁻¹ M⁻¹ G the
force on the prescribed nodes carried back to the particles:

    P rows   free:   F_w^DE(P)_Q + k_s N_QD̂ Z - F^EXT,Q                  (= R^Q)
             ghost:  k_s (P - N_Q̂D̂ D̂ - N_Q̂D D)                           (eq. 78)
             fixed:  k_s P
    Ď rows   free D: N_Q̂Dᵀ F_w^DE(P)_Q̂ + (K_w Ď)_D - F^EXT,D              (= R^D)
             D̂:      k_s (M D̂ - N_QD̂ᵀ P)                                 (eq. 81)
             clamped: k_s Ď
    Z rows           k_s M Z - N_Q̂D̂ᵀ F_w^DE(P)_Q̂ - (K_w Ď)_D̂             (B_D̂Qᵀ·)

Eliminating the linear rows gives back exactly eqs. 122/125-126 (so Newton takes the same
steps), the Jacobian is sparse (every block is banded), and its nonzero pattern is fixed:
it is preallocated once and refilled in place.  k_s is a stiffness scale that makes every
row a force.  F_w^DE is the DE internal force with the contact weights of eq. 114-115
(1 or 1-q̂_c) and K_w the FE stiffness with the element weights of eqs. 118-119 (q̂_c,
q̂_c+q̃_e, 1) and the row scaling q̄_c; see `partitioning`.

The single-model scenes are the same system with one block empty: the string is P alone
(the last sphere fixed), the beam is Ď alone (linear, one KSP solve).
"""

from __future__ import annotations

import ctypes
import glob
import os
from dataclasses import dataclass

import numpy as np
from petsc4py import PETSc

from .assembly import COOMatrix
from .contact import HertzMindlin
from .element import LOCAL_FIELD, MicropolarSection, element_dofs, element_stiffness
from .partitioning import (
    FE_CLAMPED,
    FE_FREE,
    FE_PRESCRIBED,
    FIXED,
    FREE_DE,
    FREE_HAT,
    GHOST,
    Layout,
)
from .projection import L2Projection, fe_dof_roles, interpolation_triplets


def _mpi():
    from mpi4py import MPI

    return MPI


class ModelError(ValueError):
    """A scene whose model cannot be set up (load on a constrained dof, singular layout …)."""


def _libpetsc():
    import petsc4py

    pdir = petsc4py.get_config()["PETSC_DIR"]
    parch = petsc4py.get_config().get("PETSC_ARCH", "") or ""
    for pattern in (
        os.path.join(pdir, parch, "lib", "libpetsc.so*"),
        os.path.join(pdir, "lib", "libpetsc.so*"),
    ):
        for path in sorted(glob.glob(pattern), key=len, reverse=True):
            try:
                lib = ctypes.CDLL(path)
                getattr(lib, "SNESSetFunctionDomainError")
                return lib
            except (OSError, AttributeError):
                continue
    return None


_LIB = None


def set_function_domain_error(snes: PETSc.SNES) -> bool:
    """SNESSetFunctionDomainError (not wrapped by petsc4py): the line search backtracks."""
    global _LIB
    if _LIB is None:
        _LIB = _libpetsc() or False
    if not _LIB:
        return False
    _LIB.SNESSetFunctionDomainError(ctypes.c_void_p(snes.handle))
    return True


@dataclass
class Kinematics:
    dn: np.ndarray
    dt: np.ndarray
    wsum: np.ndarray
    wdiff: np.ndarray


class CoupledProblem:
    """Residual and Jacobian of the augmented coupled system (see module docstring)."""

    def __init__(
        self,
        layout: Layout,
        law: HertzMindlin | None,
        section: MicropolarSection | None,
        beam_form: str = "seed",
        qbar=(1.0, 1.0, 1.0),
        qhat=(0.0, 0.0, 0.0),
        step_fraction: float = 0.9,
        options_prefix: str = "",
    ):
        self.layout = layout
        self.law = law
        self.section = section
        self.beam_form = beam_form
        self.qbar = np.asarray(qbar, dtype=float)
        self.qhat = np.asarray(qhat, dtype=float)
        self.step_fraction = step_fraction
        self.comm = PETSc.COMM_WORLD
        self.mpisize, self.rank = self.comm.getSize(), self.comm.getRank()
        Np, Ne = layout.n_particles, layout.n_elements
        self.Np, self.Ne = Np, Ne
        self.Nc = max(Np - 1, 0) if law is not None else 0
        self.nP = 3 * Np
        self.nD = 4 * Ne + 3 if Ne else 0
        self.fe_role = fe_dof_roles(layout) if Ne else np.zeros(0, dtype=np.int64)
        self.hat_dofs = np.nonzero(self.fe_role == FE_PRESCRIBED)[0]
        self.nZ = self.hat_dofs.size
        self.zidx = np.full(self.nD, -1, dtype=np.int64)
        self.zidx[self.hat_dofs] = np.arange(self.nZ)
        self.oD = self.nP
        self.oZ = self.nP + self.nD
        self.n = self.oZ + self.nZ
        self.coupled = self.nZ > 0
        self.ks = self._stiffness_scale()
        self.projection = L2Projection(layout, self.fe_role, options_prefix=options_prefix + "proj_") if self.coupled else None
        self._build_fe()
        self._build_linear_part()
        self._build_contact_maps()
        self._build_ordering()
        self._partition()
        self._build_local_contacts()
        self._build_storage()
        self.load = np.zeros(3)
        self.load_dofs = self._load_dofs()
        self.b = np.zeros(self.n)
        self.last_kinematics: Kinematics | None = None
        self.reset_base(np.zeros(self.n))
        self.n_jacobian = 0

    # ------------------------------------------------------------------ set-up
    def _stiffness_scale(self) -> float:
        if self.law is not None and self.Np:
            return float(self.law.E * self.law.radius)
        if self.section is not None and self.Ne:
            return float(self.section.EA / np.mean(self.layout.h))
        return 1.0

    def _build_fe(self):
        """K_w triplets: element stiffness (eqs. 54-58) × energy weights × q̄ (row scaling)."""
        if not self.Ne:
            self.K_rows = self.K_cols = np.zeros(0, dtype=np.int64)
            self.K_vals = np.zeros(0)
            return
        ke = element_stiffness(self.section, self.layout.h, self.beam_form)
        ew = self.layout.element_weights(self.qhat) * self.qbar[None, :]
        kw = ew[:, LOCAL_FIELD][:, :, None] * ke
        dofs = element_dofs(self.Ne)
        rows = np.broadcast_to(dofs[:, :, None], kw.shape).ravel()
        cols = np.broadcast_to(dofs[:, None, :], kw.shape).ravel()
        vals = kw.ravel()
        keep = vals != 0.0  # q̂ = 0 in B̂: those element rows are not assembled at all
        self.K_rows, self.K_cols, self.K_vals = rows[keep], cols[keep], vals[keep]
        self.K = COOMatrix(self.K_rows, self.K_cols, (self.nD, self.nD), self.K_vals)

    def fe_force(self, D):
        """K_w Ď: the weighted, q̄-scaled FE internal force (rows of every FE dof)."""
        return self.K.mult(D) if self.Ne else np.zeros(0)

    def _build_linear_part(self):
        ks, oD, oZ = self.ks, self.oD, self.oZ
        R, C, V = [], [], []

        def add(r, c, v):
            r = np.asarray(r, dtype=np.int64).ravel()
            R.append(r)
            C.append(np.asarray(c, dtype=np.int64).ravel())
            V.append(np.broadcast_to(np.asarray(v, dtype=float), r.shape).ravel())

        role = np.repeat(self.layout.particle_role, 3)  # per particle dof
        self.pdof_role = role
        fixed = np.nonzero(role == FIXED)[0]
        ghost = np.nonzero(role == GHOST)[0]
        add(fixed, fixed, ks)
        add(ghost, ghost, ks)
        if self.Ne:
            gr, gc, gv = interpolation_triplets(self.layout, roles=(GHOST,))
            self.G_ghost = (gr, gc, gv)
            add(gr, oD + gc, -ks * gv)
            clamped = np.nonzero(self.fe_role == FE_CLAMPED)[0]
            add(oD + clamped, oD + clamped, ks)
            free_rows = self.fe_role[self.K_rows] == FE_FREE
            add(oD + self.K_rows[free_rows], oD + self.K_cols[free_rows], self.K_vals[free_rows])
        if self.coupled:
            P = self.projection
            fr, fc, fv = P.N_rows, P.N_cols, P.N_vals  # fc: compact D̂ index
            add(fr, oZ + fc, ks * fv)  # free particles: + k_s N_QD̂ Z
            mr, mc, mv = P.M_triplets
            add(oD + self.hat_dofs[mr], oD + self.hat_dofs[mc], ks * mv)  # k_s M D̂
            add(oD + self.hat_dofs[fc], fr, -ks * fv)  # - k_s N_QD̂ᵀ P
            add(oZ + mr, oZ + mc, ks * mv)  # k_s M Z
            hat_rows = self.fe_role[self.K_rows] == FE_PRESCRIBED
            add(oZ + self.zidx[self.K_rows[hat_rows]], oD + self.K_cols[hat_rows], -self.K_vals[hat_rows])
        self.L_rows = np.concatenate(R) if R else np.zeros(0, np.int64)
        self.L_cols = np.concatenate(C) if C else np.zeros(0, np.int64)
        self.L_vals = np.concatenate(V) if V else np.zeros(0)

    def _build_contact_maps(self):
        """Where the force of each contact row goes: its particle, or (ghosts) the FE rows."""
        if not self.Nc:
            self.sel_rep = self.sel_row = np.zeros(0, np.int64)
            self.sel_coef = np.zeros(0)
            self.contact_pdof = np.zeros((0, 6), np.int64)
            return
        Nc = self.Nc
        c = np.arange(Nc)
        self.contact_pdof = np.concatenate([3 * c[:, None] + np.arange(3), 3 * (c[:, None] + 1) + np.arange(3)], axis=1)
        role = self.pdof_role
        tp, tr, tw = [], [], []
        free = np.nonzero((role == FREE_DE) | (role == FREE_HAT))[0]
        tp.append(free)
        tr.append(free)
        tw.append(np.ones(free.size))
        if self.Ne and self.G_ghost[0].size:
            gr, gc, gv = self.G_ghost
            fr = self.fe_role[gc]
            m = fr == FE_FREE
            tp.append(gr[m])
            tr.append(self.oD + gc[m])
            tw.append(gv[m])
            m = fr == FE_PRESCRIBED
            tp.append(gr[m])
            tr.append(self.oZ + self.zidx[gc[m]])
            tw.append(-gv[m])
        tp = np.concatenate(tp)
        tr = np.concatenate(tr)
        tw = np.concatenate(tw)
        order = np.argsort(tp, kind="stable")
        tp, tr, tw = tp[order], tr[order], tw[order]
        counts = np.bincount(tp, minlength=self.nP)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        pc = self.contact_pdof.ravel()
        nt = counts[pc]
        rep = np.repeat(np.arange(pc.size), nt)
        within = np.arange(rep.size) - np.repeat(np.cumsum(nt) - nt, nt)
        tidx = starts[pc[rep]] + within
        wc = self.layout.contact_weights(self.qhat)  # (Nc, 3)
        sel_c, sel_r = rep // 6, rep % 6
        self.sel_rep = rep
        self.sel_row = tr[tidx]
        self.sel_coef = tw[tidx] * wc[sel_c, sel_r % 3]
        self.sel_c = sel_c

    def _build_ordering(self):
        """Storage order of the unknowns: by position along x (particle centroid, node, middle
        node), so that every operator is banded and LU in the natural order fills only the
        band.  ``perm[i]`` is the storage index of logical unknown i (x = [P, Ď, Z])."""
        lay = self.layout
        pos = [np.repeat(lay.xp, 3)]
        kind = [np.full(self.nP, 2.0)]
        if self.Ne:
            fe_pos = np.empty(self.nD)
            for k in range(3):
                fe_pos[k::4] = lay.nodes
            fe_pos[3::4] = 0.5 * (lay.nodes[:-1] + lay.nodes[1:])
            pos.append(fe_pos)
            kind.append(np.ones(self.nD))
            pos.append(fe_pos[self.hat_dofs])
            kind.append(np.zeros(self.nZ))
        pos = np.concatenate(pos)
        kind = np.concatenate(kind)
        order = np.lexsort((np.arange(self.n), kind, pos))  # storage slot → logical index
        self.perm = np.empty(self.n, dtype=np.int64)
        self.perm[order] = np.arange(self.n)
        self.pidx = self.perm[: self.nP]

    def _partition(self):
        """Each rank owns a contiguous range of the storage order, i.e. of x: a contiguous
        run of particles and elements (PETSc's default split of the rows)."""
        v = PETSc.Vec().createMPI(self.n, comm=self.comm)
        self.r0, self.r1 = v.getOwnershipRange()
        v.destroy()
        self.nloc = self.r1 - self.r0

    def _owned(self, rows):
        return (rows >= self.r0) & (rows < self.r1)

    def _build_local_contacts(self):
        """The contact rows this rank assembles (their target rows are owned) and the particle
        values it must gather for them (ghosts across rank boundaries)."""
        sel_row_s = self.perm[self.sel_row]
        self.loc = np.nonzero(self._owned(sel_row_s))[0]
        if self.Nc:  # sel_c is non-decreasing: its distinct values without a sort
            c = self.sel_c[self.loc]
            self.lc = c[np.concatenate([[True], c[1:] != c[:-1]])] if c.size else c
        else:
            self.lc = np.zeros(0, np.int64)
        self.loc_row = (sel_row_s[self.loc] - self.r0).astype(np.int64)
        self.loc_coef = self.sel_coef[self.loc]
        self.loc_cr = (np.searchsorted(self.lc, self.sel_c[self.loc]) * 6 + self.sel_rep[self.loc] % 6) if self.Nc \
            else np.zeros(0, np.int64)
        mark = np.zeros(self.Np + 1, dtype=bool)
        mark[self.lc] = True
        mark[self.lc + 1] = True
        parts = np.nonzero(mark)[0]
        gdof = (3 * parts[:, None] + np.arange(3)).ravel()
        self.gidx = self.perm[gdof]  # storage indices gathered on this rank
        pos = np.searchsorted(parts, self.lc)
        self.ia = 3 * pos[:, None] + np.arange(3)
        self.ib = 3 * (pos + 1)[:, None] + np.arange(3)
        if self.mpisize > 1:
            self._gvec = PETSc.Vec().createSeq(self.gidx.size, comm=PETSc.COMM_SELF)
            self._gis = PETSc.IS().createGeneral(self.gidx.astype(PETSc.IntType), comm=PETSc.COMM_SELF)
            self._gscatter = None

    def gather_contacts(self, X):
        """Values of X (storage order, distributed) at the particle dofs of the local contacts."""
        if self.mpisize == 1:
            return X.getArray(readonly=True)[self.gidx]
        if self._gscatter is None:
            self._gscatter = PETSc.Scatter().create(X, self._gis, self._gvec, None)
        self._gscatter.scatter(X, self._gvec, addv=PETSc.InsertMode.INSERT_VALUES,
                               mode=PETSc.ScatterMode.FORWARD)
        return self._gvec.getArray(readonly=True)

    def gather_all(self, X):
        """The whole of X (storage order) on every rank."""
        if self.mpisize == 1:
            return X.getArray(readonly=True).copy()
        sc, full = PETSc.Scatter.toAll(X)
        sc.scatter(X, full, addv=PETSc.InsertMode.INSERT_VALUES, mode=PETSc.ScatterMode.FORWARD)
        out = full.getArray().copy()
        sc.destroy()
        full.destroy()
        return out

    def _build_storage(self):
        """Patterns and PETSc matrices in storage order, distributed by rows; the Jacobian
        pattern is L's pattern merged with the contact triplets, fixed for the whole scene."""
        perm = self.perm
        Lr, Lc = perm[self.L_rows], perm[self.L_cols]
        ownL = np.nonzero(self._owned(Lr))[0]
        self.Lop = COOMatrix(Lr[ownL], Lc[ownL], (self.n, self.n), self.L_vals[ownL], comm=self.comm,
                             local_rows=self.nloc)
        self.L = self.Lop.mat
        sel_row_s = perm[self.sel_row]
        crow = np.repeat(sel_row_s[self.loc], 6)
        ccol = perm[self.contact_pdof[self.sel_c[self.loc]]].ravel() if self.Nc else np.zeros(0, np.int64)
        self.Jop = COOMatrix(np.concatenate([Lr[ownL], crow]), np.concatenate([Lc[ownL], ccol]),
                             (self.n, self.n), comm=self.comm, local_rows=self.nloc)
        self._nL_loc = ownL.size
        self._J_vals = np.zeros(self.Jop.rows.size)
        self._J_vals[: ownL.size] = self.L_vals[ownL]  # constant part, set once
        # full (replicated) operators for numpy-side evaluation in tests (serial only)
        self._Lr_full, self._Lc_full = Lr, Lc

    def to_storage(self, x):
        xs = np.empty(self.n)
        xs[self.perm] = x
        return xs

    def to_logical(self, xs):
        return np.asarray(xs)[self.perm]

    def _load_dofs(self):
        if self.Np:
            if self.layout.particle_role[0] not in (FREE_DE, FREE_HAT):
                raise ModelError("the load acts on particle 1, which must be free")
            return np.arange(3)
        if self.Ne:
            if self.fe_role[0] != FE_FREE:
                raise ModelError("the load acts on FE node 1, which must be free")
            return self.oD + np.arange(3)
        raise ModelError("a scene needs particles or elements")

    # ------------------------------------------------------------------ PETSc objects
    def create_vec(self) -> PETSc.Vec:
        return self.L.createVecRight()

    def create_jacobian(self) -> PETSc.Mat:
        J = self.Jop.duplicate()
        self.Jop.fill(self._J_vals, J)
        return J

    def set_load(self, load):
        self.load = np.asarray(load, dtype=float)
        self.b = np.zeros(self.n)  # storage order, full
        self.b[self.perm[self.load_dofs]] = self.load
        self.b_loc = self.b[self.r0 : self.r1]

    @property
    def is_linear(self) -> bool:
        return self.Nc == 0

    # ------------------------------------------------------------------ kinematics
    def particles(self, x):
        """(Np, 3) particle states of a *logical* state vector."""
        return np.asarray(x[: self.nP]).reshape(-1, 3)

    def kinematics(self, P) -> Kinematics:
        """Relative kinematics of every contact from particle states P (Np, 3)."""
        dn, dt, ws, wd = self.law.kinematics(P[:-1], P[1:])
        return Kinematics(dn, dt, ws, wd)

    # -- the SNES state is an increment on a base state kept in relative quantities --------
    # At 10⁶ spheres the tip moves ~10⁶ overlaps: absolute displacements in float64 resolve
    # an overlap only to ~1e-10 relative, and the residual stalls there.  So the SNES unknown
    # is the increment w on a base state whose contact differences (δn, Δq_y) are stored
    # directly; δn = δn_base + (w_α - w_β) is then as accurate as the increment.
    def reset_base(self, x):
        """Make the logical state x the base (its contact quantities taken once, here)."""
        self.base_x = np.asarray(x, dtype=float).copy()
        self.base_kin = self._kin_local(self.particles(self.base_x))
        self._base_linear()

    def set_base_overlaps(self, x, dn):
        """Base state x whose overlaps are *exactly* dn (the closed-form first guess)."""
        self.reset_base(x)
        self.base_kin[0] = np.asarray(dn, dtype=float)[self.lc]

    def _kin_local(self, P):
        """(δn, δt, ω^α+ω^β, ω^α-ω^β) of this rank's contacts from full particle states P."""
        if not self.Nc:
            return np.zeros((4, 0))
        return np.stack(self.law.kinematics(P[self.lc], P[self.lc + 1]))

    def _kin_gathered(self, g):
        """Same, from the gathered local values g (see `gather_contacts`)."""
        return np.stack(self.law.kinematics(g[self.ia], g[self.ib]))

    def rebase(self, w):
        """Fold the increment w (logical) into the base: the contact quantities accumulate the
        increment's own (small) differences, never differences of large absolute values."""
        self.base_kin = self.base_kin + self._kin_local(self.particles(w))
        self.base_x = self.base_x + w
        self._base_linear()

    def base_state(self):
        """A snapshot of the base (to restore after a failed solve)."""
        return (self.base_x.copy(), self.base_kin.copy(), self.L_base.copy())

    def restore_base(self, state):
        self.base_x, self.base_kin, self.L_base = (a.copy() for a in state)
        self.base_s = self.to_storage(self.base_x)

    def _base_linear(self):
        """L·base for the owned rows in extended precision: the base holds absolute
        displacements (~10² m at 10⁶ spheres) whose constraint rows cancel to ~0; a float64
        product would leave a residual floor of ~1e-16·k_s·|base| per row."""
        self.base_s = self.to_storage(self.base_x)
        if not hasattr(self, "_L_csr"):
            ai, aj, av = self.L.getValuesCSR()  # owned rows, global columns
            self._L_csr = (ai.astype(np.int64), aj.astype(np.int64), av.astype(np.longdouble))
        ai, aj, av = self._L_csr
        prod = av * self.base_s.astype(np.longdouble)[aj]
        nonempty = ai[1:] > ai[:-1]
        out = np.zeros(self.nloc, dtype=np.longdouble)
        if prod.size:
            out[nonempty] = np.add.reduceat(prod, ai[:-1][nonempty])
        self.L_base = out.astype(float)

    def kinematics_at(self, X) -> Kinematics:
        """Kinematics of this rank's contacts at base + increment X (distributed): δn, δt and
        the rotation sum and difference are stored relative quantities plus the increment's,
        so none is a difference of large absolute displacements or rotations."""
        dn, dt, ws, wd = self.base_kin + self._kin_gathered(self.gather_contacts(X))
        return Kinematics(dn, dt, ws, wd)

    def _any(self, flag: bool) -> bool:
        if self.mpisize == 1:
            return bool(flag)
        return bool(self.comm.tompi4py().allreduce(bool(flag), op=_mpi().LOR))

    def worst_contact(self):
        """(contact number, overlap) of the smallest overlap at the last residual, all ranks."""
        k = self.last_kinematics
        if k is None or not np.size(k.dn):
            best = (np.inf, -1)
        else:
            i = int(np.argmin(k.dn))
            best = (float(k.dn[i]), int(self.lc[i]) + 1)
        if self.mpisize > 1:
            best = self.comm.tompi4py().allreduce(best, op=_mpi().MIN)
        return None if best[1] < 0 else (best[1], best[0])

    def contact_forces(self, x):
        """Unweighted contact forces f^INT,ε (Nc, 6) at logical state x (eq. 62)."""
        k = self.kinematics(self.particles(x))
        return self.law.forces(k.dn, k.dt, k.wsum, k.wdiff)

    # ------------------------------------------------------------------ residual / Jacobian
    def residual(self, x):
        """R at a logical state x, in logical order (None outside the Hertz domain); a
        numpy evaluation independent of the base, for tests (serial)."""
        xs = self.to_storage(x)
        r = self._dense_L() @ xs - self.b
        if self.Nc:
            k = self.kinematics(self.particles(x))
            if np.any(k.dn <= 0.0):
                return None
            f = self.law.forces(k.dn, k.dt, k.wsum, k.wdiff)
            r += np.bincount(self.perm[self.sel_row], self.sel_coef * f.ravel()[self.sel_rep], minlength=self.n)
        return self.to_logical(r)

    def _dense_L(self):
        A = np.zeros((self.n, self.n))
        np.add.at(A, (self._Lr_full, self._Lc_full), self.L_vals)
        return A

    def formFunction(self, snes, X, F):
        self.L.mult(X, F)
        with F as r:
            r += self.L_base - self.b_loc
            if self.Nc:
                k = self.kinematics_at(X)
                self.last_kinematics = k
                if self._any(np.any(k.dn <= 0.0)):
                    # Hertz is undefined for δn ≤ 0: a domain error, never a NaN
                    set_function_domain_error(snes)
                    r[:] = np.inf
                    return
                f = self.law.forces(k.dn, k.dt, k.wsum, k.wdiff)
                r += np.bincount(self.loc_row, self.loc_coef * f.ravel()[self.loc_cr], minlength=self.nloc)

    def jacobian_values(self, k: Kinematics):
        """COO values of the Jacobian for this rank's rows at contact kinematics k: the
        constant part, then the contacts."""
        vals = self._J_vals
        if self.Nc:
            kt = self.law.tangent(k.dn, k.dt).reshape(-1, 6)
            vals[self._nL_loc :] = (self.loc_coef[:, None] * kt[self.loc_cr]).ravel()
        return vals

    def jacobian_dense(self, x):
        """Dense Jacobian at logical state x, in logical order (tests, small problems, serial)."""
        J = self.create_jacobian()
        k = Kinematics(*self._kin_local(self.particles(x))) if self.Nc else None
        self.Jop.fill(self.jacobian_values(k), J)
        A = self.Jop.dense(J)
        J.destroy()
        return A[np.ix_(self.perm, self.perm)]

    def formJacobian(self, snes, X, J, P):
        self.n_jacobian += 1
        if self.Nc or self.n_jacobian == 1:
            k = self.kinematics_at(X) if self.Nc else None
            self.Jop.fill(self.jacobian_values(k), P)
        if J.handle != P.handle:
            J.assemble()

    def precheck(self, X, Y):
        """Fraction-to-boundary: scale the Newton step so no overlap falls below a fraction
        (1 - step_fraction) of its current value.  δn is linear in x, so every trial point
        x - λY, 0 ≤ λ ≤ 1, of a backtracking line search then keeps δn > 0."""
        if not self.Nc:
            return False
        dn = self.kinematics_at(X).dn
        ddn = self._kin_gathered(self.gather_contacts(Y))[0]  # x_new = x - λ y ⇒ δn - λ ddn
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            ratio = np.where(ddn > 0.0, self.step_fraction * dn / ddn, np.inf)
        alpha = float(np.min(ratio)) if ratio.size else np.inf
        if self.mpisize > 1:
            alpha = self.comm.tompi4py().allreduce(alpha, op=_mpi().MIN)
        if alpha < 1.0:
            Y.scale(alpha)
            return True
        return False

    # ------------------------------------------------------------------ post-processing
    def split(self, x):
        """Named blocks of a state: particles (Np,3), FE dofs (nD,), Z (nZ,)."""
        x = np.asarray(x)
        return self.particles(x), x[self.oD : self.oZ], x[self.oZ :]

    def weighted_de_force(self, x):
        """(Np, 3) the weighted DE force Σ w_ε f^INT,ε on each particle (eq. 114-115)."""
        if not self.Nc:
            return np.zeros((self.Np, 3))
        f = self.contact_forces(x)
        w = self.layout.contact_weights(self.qhat)
        fw = f * np.concatenate([w, w], axis=1)
        F = np.bincount(self.contact_pdof.ravel(), weights=fw.ravel(), minlength=self.nP)
        return F.reshape(-1, 3)

    def projected_fe_force(self, x):
        """(Np, 3) B_D̂Qᵀ F^INT,D̂: the weighted FE force on the prescribed nodes carried to the
        free particles by the L2 projection (a KSP solve with M); zero where none."""
        if not self.coupled:
            return np.zeros((self.Np, 3))
        D = np.asarray(x)[self.oD : self.oZ]
        g = self.fe_force(D)[self.hat_dofs]
        return self.projection.apply_BT(g).reshape(-1, 3)

    def reduced_residual(self, x):
        """The report's residual (eqs. 122 / 125-126) on the free dofs, evaluated with the
        projection (KSP) rather than the augmented rows; for checking convergence."""
        P, D, _ = self.split(x)
        Fw = self.weighted_de_force(x).ravel()
        role = self.pdof_role
        free = (role == FREE_DE) | (role == FREE_HAT)
        RQ = Fw.copy()
        if self.Ne:
            KD = self.fe_force(D)
            gr, gc, gv = self.G_ghost
            g = np.bincount(gc, weights=gv * Fw[gr], minlength=self.nD)
            RD = (g + KD)[self.fe_role == FE_FREE]
            if self.coupled:
                RQ += self.projection.apply_BT((g + KD)[self.hat_dofs])
        else:
            RD = np.zeros(0)
        b = self.to_logical(self.b)
        RQ -= b[: self.nP]
        RD = RD - b[self.oD : self.oZ][self.fe_role == FE_FREE] if self.Ne else RD
        return RQ[free], RD

    def destroy(self):
        self.Lop.destroy()
        self.Jop.destroy()
        if self.Ne:
            self.K.destroy()
        if self.projection is not None:
            self.projection.destroy()
