"""The matrices of the augmented system x = [P, Ď, Z] in storage order: L (the linear rows)
and the Jacobians J = L + contact tangents, distributed by rows (each rank its owned rows).

One CSR pattern of every contribution: L's blocks (`system.operators.constraint_parts`) and
the contact rows (`system.contactmap.ContactJacobian`), from the band
(`la.band.band_pattern`: every contribution's slot from its (row, col), no sort; the contact
slots laid out by `ContactJacobian.bind_slots`; the sort, `la.aij.csr_pattern`, is the
fallback and the test oracle: tests/la/test_band.py).  In parallel each rank is given the
contributions of its own part only (`system.operators.rank_part`) and keeps its owned rows.  It is the
Jacobian's, fixed for the whole scene; L's is the part L reaches (`Pattern.part`).  L is
assembled once; a Jacobian's values start as L's and only its contact slots are refilled
(`SystemMatrices.fill`).  `system.problem.CoupledProblem` owns one and hands its matrices to SNES / TS.
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from mpdem_petsc.la.aij import AIJ, csr_pattern
from mpdem_petsc.la.band import band_pattern
from mpdem_petsc.system.contactmap import ContactJacobian, Kinematics

__all__ = ["SystemMatrices"]


def _storage(dm, logical) -> np.ndarray:
    """The storage indices of ``logical`` as PETSc.IntType, converted a chunk at a time (no
    int64 copy of a whole block)."""
    out = np.empty(logical.size, dtype=PETSc.IntType)
    step = 1 << 18
    for a in range(0, logical.size, step):
        out[a : a + step] = dm.storage_index(logical[a : a + step])
    return out


class SystemMatrices:
    """L and the Jacobians of a coupled problem (module docstring), built from the
    constraint parts (`system.operators.constraint_parts`: logical triplets, one block at a time)
    and, with contacts (``Nc`` > 0), this rank's share of them (`system.localcontacts.LocalContacts`)."""

    #: the pattern from the band (`la.band.band_pattern`, no sort; in parallel too, of the
    #: owned rows); False: always the generic sort (`la.aij.csr_pattern`, the test oracle)
    BAND = True

    def __init__(self, dm, parts, contacts, Nc: int, comm):
        self.dofmap, self.comm = dm, comm
        r0, r1 = dm.r0, dm.r1
        parallel = comm.getSize() > 1
        blocks, vals = [], []
        for t in parts:
            # (storage indices are PETSc's: half the bytes)
            r, c = _storage(dm, t.rows), _storage(dm, t.cols)
            v = t.vals
            del t  # (one block of logical triplets at a time)
            if parallel:
                own = (r >= r0) & (r < r1)
                r, c, v = r[own] - r0, c[own], v[own]
            blocks.append((r, c))
            vals.append(v)
        del parts
        nL = sum(r.size for r, _ in blocks)
        self.cjac = ContactJacobian(contacts, dm) if Nc else None
        if self.cjac is not None:
            blocks += self.cjac.contributions()
        vals = np.concatenate(vals) if vals else np.zeros(0)
        pat = self._band(blocks, vals, nL) if self.BAND else None
        #: whether the pattern came from the band (else from the sort)
        self.from_band = pat is not None
        if pat is None:
            pat = csr_pattern(blocks, dm.nloc, r0, values=vals, keep_from=nL)
            if self.cjac is not None:
                order, oslot = pat.order, pat.order_slot
                pat = pat._replace(order=None, order_slot=None)
                self.cjac.bind(order, oslot)
                del order, oslot
        del blocks, vals
        self._J_overlap = None
        if self.cjac is not None:
            # a contact slot where L has a value too (none in the scenes: contact forces land
            # on free particle, free FE and Z rows, L's particle columns are elsewhere)
            cs = self.cjac.slots()
            ov = np.sort(cs[pat.covered[cs]])
            del cs
            self._J_overlap = (ov, pat.summed[ov].copy()) if ov.size else None
        Lpat, pos = pat.part(pat.covered)
        Lv = pat.summed[pos]
        #: L's owned rows with their exact entries (float64 pair, `la.aij._SlotSums`)
        self.L_exact = (Lpat.indptr, Lpat.indices, Lv, pat.summed_lo[pos])
        del pos
        shape = (dm.n, dm.n)
        self.Lop = AIJ(Lpat.indptr, Lpat.indices, Lv, shape, comm=comm, row0=r0)
        self.L = self.Lop.mat
        self._J_pattern = (pat.indptr, pat.indices)
        #: the values of a new Jacobian (L's where it has them, 0 elsewhere): handed to the
        #: first `create_jacobian`; later ones start from a copy of the first's L part
        self._J_template = pat.summed
        del pat
        self._jacobians: list = []

    def _band(self, blocks, vals, nL):
        """The pattern from the band with the contact slots bound, or None (then the sort)."""
        got = band_pattern(blocks, self.dofmap.nloc, self.dofmap.r0, values=vals,
                           keep_from=nL if self.cjac is not None else None)
        if got is None:
            return None
        pat, kept = got
        if self.cjac is not None and not self.cjac.bind_slots(kept):
            return None
        return pat

    def create_jacobian(self) -> PETSc.Mat:
        """A new Jacobian matrix (the pattern of every contribution) holding L; `fill_jacobian`
        (and so `formJacobian`) refills its contact slots in place."""
        indptr, indices = self._J_pattern
        if self._J_template is not None:
            buf, self._J_template = self._J_template, None
        else:  # the first one's values with its contact slots reset
            buf = self._jacobians[0][2].copy()
            if self.cjac is not None:
                buf[self.cjac.slots()] = 0.0
                if self._J_overlap is not None:
                    buf[self._J_overlap[0]] = self._J_overlap[1]
        A = AIJ(indptr, indices, buf, (self.dofmap.n, self.dofmap.n), comm=self.comm, row0=self.dofmap.r0)
        # (the first stays: its values are the others' template)
        self._jacobians = self._jacobians[:1] + [j for j in self._jacobians[1:] if j[0].handle]
        self._jacobians.append((A.mat, A, buf))
        return A.mat

    def jacobian_values(self, P: PETSc.Mat) -> np.ndarray:
        """The value array (CSR order, owned rows) of a matrix of `create_jacobian`: what
        `fill_jacobian` writes (the dynamics adds its mass operator to a copy)."""
        for mat, _, buf in self._jacobians:
            if mat.handle and mat.handle == P.handle:
                return buf
        raise ValueError("jacobian_values: the matrix was not made by this problem's create_jacobian")

    @property
    def jacobian_pattern(self):
        """(indptr, indices) of the Jacobian's CSR pattern, owned rows (global columns)."""
        return self._J_pattern

    def fill_jacobian(self, law, k: Kinematics, P: PETSc.Mat):
        """The Jacobian at contact kinematics k of the contact law into P (a matrix of
        `create_jacobian`): its contact slots from the tangent entries, in place."""
        for mat, A, buf in self._jacobians:
            if mat.handle and mat.handle == P.handle:
                break
        else:
            raise ValueError("formJacobian: the matrix was not made by this problem's create_jacobian")
        self.cjac.fill(buf, law, k)
        if self._J_overlap is not None:
            buf[self._J_overlap[0]] += self._J_overlap[1]
        A.refresh(P)

    def destroy(self):
        self.Lop.destroy()
        for mat, _, _ in self._jacobians:
            mat.destroy()  # (a no-op for those their owner destroyed)
        self._jacobians = []
