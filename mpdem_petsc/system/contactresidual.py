"""The contact rows of the residual added in place, with work arrays made once (issue 22, item 4).

`system.contactmap.ContactJacobian.residual` forms the contact part of the owned rows as a new
array: the forces (6, nl), then per force component a fancy-indexed ``out[rows] += w f`` (a
gather, an add and a scatter of nl values each), then a ``bincount`` of the ghost entries, then
the caller adds the whole array to the residual.  At 10⁶ spheres that was 90 ms of a 126 ms
residual.  `ContactResidual.add` gives the same numbers, bit for bit, with:

* the forces formed in a (6, nl) work array (`model.contact.HertzMindlin.force_rows` ``out=``);
* the direct part summed per particle: free particle dof x of sphere j receives w f_x^α of
  contact j, then w f_x^β of contact j - 1 (the order the old loop added them in, components
  0-2 before 3-5), into a (3, nl + 1) work array when the local contacts are consecutive;
* each component added to the residual by stride-3 slices where the spheres' rows run on in
  storage order (the string: one run), the few other rows by one fancy-indexed add;
* the ghost entries (a ghost's force carried to free FE rows and Z rows with ±N) summed per
  row by ``bincount`` over their own rows only, then added.

A free particle row and a ghost's target row (a free FE or Z row) are never the same row, so
adding the two parts to the residual separately is the old ``r += (direct + ghost)``.  A
weight of exactly 1 (every contact of B^DE) is not multiplied (1·f = f).  Contacts that are not
consecutive on a rank (never in the layouts built today) keep the old sums
(`ContactJacobian.residual`).
"""

from __future__ import annotations

import numpy as np

__all__ = ["ContactResidual"]

#: a run of at least this many spheres is added as slices
_MIN_RUN = 96


class ContactResidual:
    """The contact part of the residual of `ContactJacobian` ``cjac`` added in place (module
    docstring); ``law`` evaluates the forces."""

    def __init__(self, cjac, consecutive: bool):
        nl, nloc = cjac.nl, cjac.nloc
        self.cjac, self.nl, self.nloc = cjac, nl, nloc
        d_row = np.full((6, nl), -1, dtype=np.int64)
        for c, (rows, has) in enumerate(cjac._res_direct):
            if has is None:
                d_row[c] = rows
            else:
                d_row[c, has] = rows
        # per particle: α's rows of contact j are particle j's, β's of contact j particle j + 1's
        prow = np.full((nl + 1, 3), -1, dtype=np.int64)
        prow[:nl] = d_row[:3].T
        beta = d_row[3:].T
        ok = bool(consecutive) and nl > 0
        if ok:
            both = (prow[1:nl] >= 0) & (beta[: nl - 1] >= 0)
            ok = bool(np.array_equal(prow[1:nl][both], beta[: nl - 1][both])) and \
                not np.any((prow[1:nl] >= 0) != (beta[: nl - 1] >= 0))
            prow[nl] = beta[nl - 1]
        self.fast = ok
        #: work arrays: the contacts' kinematics (`system.precision.IncrementalState.kinematics`), forces
        self.kin, self.f = np.empty((4, nl)), np.empty((6, nl))
        if not ok:
            return
        self.weight = [None if np.all(cjac.weight[c] == 1.0) else cjac.weight[c].copy() for c in range(6)]
        self.P = np.zeros((3, nl + 1))  # component x of particle j: P[x, j]
        self.tmp = np.empty(nl)
        # particles whose three rows are consecutive, in runs of particles whose rows follow on:
        # component x of such a run is a stride-3 slice of the residual
        whole = np.all(prow >= 0, axis=1) & (prow[:, 1] == prow[:, 0] + 1) & (prow[:, 2] == prow[:, 0] + 2)
        j = np.flatnonzero(whole)
        self.slices = []
        taken = np.zeros(nl + 1, dtype=bool)
        if j.size:
            brk = np.flatnonzero((np.diff(j) != 1) | (np.diff(prow[j, 0]) != 3)) + 1
            for a, b in zip(np.concatenate([[0], brk]).tolist(), np.concatenate([brk, [j.size]]).tolist()):
                if b - a >= _MIN_RUN:
                    j0, j1 = int(j[a]), int(j[b - 1]) + 1
                    self.slices.append((int(prow[j0, 0]), j0, j1))
                    taken[j0:j1] = True
        # the other particle rows, one fancy-indexed add (P flat: x (nl + 1) + j)
        rest = (prow >= 0) & ~taken[:, None]
        jj, xx = np.nonzero(rest)
        self.rest_rows, self.rest_src = prow[jj, xx], xx * (nl + 1) + jj
        rows = prow[prow >= 0]
        # the ghost entries, summed per target row (their rows only)
        self.ghost = None
        if cjac._res_ghost is not None:
            grows, gw, gfi = cjac._res_ghost
            uniq, inv = np.unique(grows, return_inverse=True)
            direct = np.zeros(nloc, dtype=bool)
            direct[rows] = True
            if np.any(direct[uniq]):  # (never: a free particle row is no ghost's target)
                self.fast = False
                return
            self.ghost = (uniq, inv.astype(np.intp), gw, gfi, np.empty(gw.size))

    def add(self, law, kin, r: np.ndarray, fast: bool = True):
        """r += the contact part of the owned rows at contact kinematics ``kin`` (``fast=False``:
        the old path's array, `ContactJacobian.residual`)."""
        if not (fast and self.fast):
            r += self.cjac.residual(law, kin)
            return
        nl = self.nl
        f = law.force_rows(kin.dn, kin.dt, kin.wsum, kin.wdiff, out=self.f)
        P, tmp, w = self.P, self.tmp, self.weight
        for x in range(3):
            Px = P[x]
            if w[x] is None:
                Px[:nl] = f[x]
            else:
                np.multiply(w[x], f[x], out=Px[:nl])
            Px[nl] = 0.0
            if w[x + 3] is None:
                Px[1:] += f[x + 3]
            else:
                np.multiply(w[x + 3], f[x + 3], out=tmp)
                Px[1:] += tmp
            for r0, j0, j1 in self.slices:
                r[r0 + x : r0 + 3 * (j1 - j0) : 3] += Px[j0:j1]
        if self.rest_rows.size:
            r[self.rest_rows] += P.ravel()[self.rest_src]
        if self.ghost is not None:
            uniq, inv, gw, gfi, vals = self.ghost
            np.multiply(gw, f.ravel()[gfi], out=vals)
            r[uniq] += np.bincount(inv, vals, minlength=uniq.size)
