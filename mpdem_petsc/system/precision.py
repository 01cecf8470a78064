"""The SNES unknown is an increment on a base state kept in relative quantities.

The float64 fact this exists for: at 10⁶ spheres the tip moves by ~10⁶ overlaps, so the
absolute displacements are ~10⁶ δn and an overlap formed as their difference,
δn = q_x^α - q_x^β, keeps only ~16 - 6 = 10 significant digits (resolved to ~1e-10
relative); the residual, a δn^{3/2} of those differences, then stalls ~1e-10 above zero
and Newton cannot reach the 5e-11 tolerance.  Likewise the constraint rows (k_s P - k_s N D
…) of absolute values ~10² m cancel to ~0, and a float64 product leaves a floor of
~1e-16·k_s·|base| per row.

So `IncrementalState` keeps

    base_rows  the base state on this rank's owned rows (storage order, absolute); the
               values its rows read beyond them (the ghost window of
               `system.differencerows.DifferenceRows`) by one VecScatter when L·base is formed;
               `base_x`, the whole logical state, is made on use only (the readers not yet per
               rank: docs/design/per-rank.md §6)
    base_kin   (4, nl) the contact quantities (δn, δt, ω^α+ω^β, ω^α-ω^β) of the base, for this
               rank's contacts, stored directly: taken once from base_x (`reset`), given
               exactly (`set_overlaps`, the closed-form first guess) or accumulated from the
               increments' own small differences (`rebase`), never recomputed from base_x
    L_base     L·base for the owned rows as a float64 pair (L_hi + L_lo), every row evaluated
               in difference coordinates (`system.differencerows.DifferenceRows`): L's float64 entries
               are roundings of sums of products (the element's (2A/h)G·7/6, shape functions
               at a ξ from absolute positions) and no longer annihilate a rigid translation
               or rotation; times a base of ~10² m (v ≈ φx along a long chain) they leave a
               spurious force of ~1e-16·|L||base| a row, coherent along the chain, which
               moved the full overlap's tip q_y by 6e-10 (10⁴ spheres), 4.3e-7 (10⁵), 4e-4
               (10⁶) against an independent solve of eq. 122 (tests/eq122.py; summing the
               rounded entries exactly, `la.aij._SlotSums`, removed only what the sums
               lose).  Formed from each element's deformation and each particle's
               interpolation error, every row is of the size of its forces, so float64 is
               enough.  A base far from the last (`reset`, `set_overlaps`, an increment
               larger than `INCREMENTAL`·‖base‖∞) is evaluated so; a tiny increment w (the
               last polish passes) adds its corrected float64 L·w (below) to the pair with
               an error-free sum

and the residual at base + w uses δn = δn_base + (w_α - w_β) (as accurate as the increment)
and L(base + w) = L_hi + L_lo + L w, the increment's L w in float64 with PETSc's L plus
`increment_correction` (the entries' lost parts and each element's response to its own rigid
motion, subtracted: L w in difference coordinates but for the product's summation rounding;
without it the first solve's and the polish's increments left 3.7e-8 of q_y at 10⁶), summed
so the cancellation of L_hi against L w is exact (`linear_residual`).  Both the contact
quantities and L_base follow the accumulated sum of the increments; base_x, the float64
state reported, is its rounding.  `snapshot`/`restore` undo a failed solve.
"""

from __future__ import annotations

import numpy as np

from mpdem_petsc.system.contactmap import Kinematics
from mpdem_petsc.system.localcontacts import LocalContacts
from mpdem_petsc.system.window import storage_of

__all__ = ["IncrementalState", "OwnedRows"]


def _two_sum(a, b):
    """(s, e): s = fl(a + b) and s + e = a + b exactly (Knuth's TwoSum, elementwise)."""
    s = a + b
    bb = s - a
    e = (a - (s - bb)) + (b - bb)
    return s, e


class OwnedRows:
    """This rank's owned rows (storage order) against logical vectors and the difference rows'
    window: in serial the storage permutation itself (``dm.to_storage``/``to_logical``, the
    old path's arithmetic, bit for bit); on several ranks the owned rows' logical indices
    (`system.rankmap.RankMap.owned_logical`) and a `system.dofmap.Gather` of the window's
    storage indices, no array of global length."""

    def __init__(self, dm, rows):
        self.dm = dm
        self.serial = dm.comm.getSize() == 1
        self._comm = dm.comm.tompi4py() if dm.comm.getSize() > 1 else None
        if self.serial:
            self.window = None
            return
        if dm.rankmap is not None:
            self.logical = dm.rankmap.owned_logical
        else:  # (a layout whose fields are not sorted in their own indices: the oracle's order)
            self.logical = np.argsort(dm.perm)[dm.r0 : dm.r1]
        self.window = dm.gather(storage_of(dm, rows.window_logical))
        self.own_pos = rows.position(self.logical)
        if self.own_pos.size and (self.own_pos.min() < 0 or self.own_pos.max() >= rows.window_logical.size):
            raise AssertionError("an owned row outside the difference rows' window")

    def of_logical(self, x) -> np.ndarray:
        """The owned rows of a whole logical vector x."""
        x = np.asarray(x, dtype=float)
        return self.dm.to_storage(x) if self.serial else x[self.logical]

    def window_values(self, X) -> np.ndarray:
        """The window's values (the logical state in serial) of a distributed storage Vec X
        (collective on several ranks)."""
        if self.serial:
            return self.dm.to_logical(X.getArray(readonly=True))
        return self.window(X)

    def rows_of_window(self, w) -> np.ndarray:
        """The owned rows (storage order) of a vector on the window."""
        if self.serial:
            out = np.empty(self.dm.n, dtype=w.dtype)
            out[self.dm.perm] = w
            return out[self.dm.r0 : self.dm.r1]
        return w[self.own_pos]

    def whole(self, rows) -> np.ndarray:
        """The whole logical vector of everyone's owned rows ``rows`` (collective; a global
        array, for the readers not yet per rank)."""
        if self.serial:
            return self.dm.to_logical(rows)
        parts = self._comm.allgather((self.logical, np.asarray(rows)))
        x = np.empty(self.dm.n)
        for lg, v in parts:
            x[lg] = v
        return x

    def max_abs(self, *arrays) -> list:
        """max |a| over every rank, for each array (one allreduce)."""
        m = np.array([np.max(np.abs(a), initial=0.0) for a in arrays], dtype=float)
        if self._comm is not None:
            from mpi4py import MPI

            out = np.empty_like(m)
            self._comm.Allreduce(m, out, op=MPI.MAX)
            m = out
        return [float(v) for v in m]

    def destroy(self):
        if self.window is not None:
            self.window.destroy()


class IncrementalState:
    """Base state + increment for the contacts of one rank (module docstring).

    ``dm``: the `DofMap`; ``contacts``: this rank's `LocalContacts`; ``law``: the contact law
    (None without contacts); ``L_exact``: the linear rows owned here as CSR (indptr,
    global storage columns, rounded entries, their rounding errors); ``L``: the PETSc Mat
    of the rounded entries; ``gather``: the `system.dofmap.Gather` of ``contacts.gathered``."""

    #: an increment this small against the base updates L·base by its float64 L·w (larger
    #: ones are evaluated anew in difference coordinates: a polish increment of 1e-4 of the
    #: base would leave 1e-4 of the rounded entries' spurious force, 4e-8 of q_y at 10⁶)
    INCREMENTAL = 1e-6

    def __init__(self, dm, contacts: LocalContacts, law, L_exact, L, gather, rows):
        self.dm = dm
        self._rows = rows
        self.contacts = contacts
        self.law = law
        self.gather = gather
        self._L_exact = L_exact
        self._L = L
        # the few entries whose float64 rounding lost something (~5 % at 10⁴), as triplets
        ai, aj, _, lo = L_exact
        k = np.flatnonzero(lo)
        self._lo = (np.searchsorted(ai, k, side="right") - 1, aj[k], lo[k])
        self._w, self._Lw = L.createVecRight(), L.createVecLeft()
        self.owned = OwnedRows(dm, rows)
        self._crows = None  # (`add_increment_correction`: made on first use)
        self._setup_correction()
        self.reset_rows(np.zeros(dm.nloc))

    def _setup_correction(self):
        """What an increment's float64 L·w (PETSc's rounded L) lacks against the difference
        rows, for the owned rows: the rounded entries' lost parts (lo·w) and their response
        to each element's rigid motion (k_w^e r^e(w), `DifferenceRows.rigid_defects`); the
        few values it reads (element corner dofs, lo columns) through one `system.dofmap.Gather`."""
        dm, rows = self.dm, self._rows
        lr, lc, lv = self._lo
        parts = [lc]
        self._defect = None
        if getattr(rows, "Ne", 0) and rows.Ne:
            er = rows.erow
            rs = np.where(er >= 0, storage_of(dm, np.maximum(er, 0)), -1)
            own = (rs >= dm.r0) & (rs < dm.r1)
            el = np.flatnonzero(own.any(axis=1))
            if el.size:
                D = rows.rigid_defects(el)  # (3, n, 7)
                own = own[el]
                sign = np.where(own, rows.esign[el], 0.0)
                self._defect = (np.where(own, rs[el] - dm.r0, 0), D * sign[None])
                parts.append(storage_of(dm, dm.oD + rows.edofs[el][:, :3]).ravel())
        idx = np.concatenate(parts) if parts else np.zeros(0, np.int64)
        uniq, inv = np.unique(idx, return_inverse=True)
        self._cgather = self.dm.gather(uniq)
        self._cinv_lo = inv[: lc.size]
        self._cinv_el = inv[lc.size :].reshape(-1, 3) if self._defect is not None else None

    def _correction(self, vals) -> np.ndarray:
        """lo·w - Σ_e k_w^e r^e(w) on the owned rows, from the gathered values of w."""
        lr, _, lv = self._lo
        out = np.zeros(self.dm.nloc)
        if lr.size:
            out += np.bincount(lr, weights=lv * vals[self._cinv_lo], minlength=self.dm.nloc)
        if self._defect is not None:
            r, D = self._defect
            g = vals[self._cinv_el]  # (n, 3): u1, v1, θ1 of each element
            f = g[:, 0:1] * D[0] + g[:, 1:2] * D[1] + g[:, 2:3] * D[2]
            out -= np.bincount(r.ravel(), weights=f.ravel(), minlength=self.dm.nloc)
        return out

    def increment_correction(self, X) -> np.ndarray:
        """`_correction` of the increment X (storage order, distributed Vec)."""
        return self._correction(self._cgather(X))

    def add_increment_correction(self, X, r, fast: bool = True):
        """r += `increment_correction` (X) on the rows it touches only (the same sums, in the
        same order, as the full-length array of the old path, ``fast=False``: no array of nloc
        a call)."""
        if not fast:
            r += self.increment_correction(X)
            return
        rows = self._crows
        if rows is None:
            lr, _, _ = self._lo
            parts = [lr] + ([self._defect[0].ravel()] if self._defect is not None else [])
            idx = np.concatenate(parts) if parts else np.zeros(0, np.int64)
            u, inv = np.unique(idx, return_inverse=True)
            self._crows = rows = (u, inv[: lr.size], inv[lr.size :])
        u, inv_lo, inv_d = rows
        if not u.size and self.dm.comm.getSize() == 1:
            return
        vals = self._cgather(X)  # (collective in parallel: every rank takes part)
        if not u.size:
            return
        out = np.zeros(u.size)
        lr, _, lv = self._lo
        if lr.size:
            out += np.bincount(inv_lo, weights=lv * vals[self._cinv_lo], minlength=u.size)
        if self._defect is not None:
            _, D = self._defect
            g = vals[self._cinv_el]
            f = g[:, 0:1] * D[0] + g[:, 1:2] * D[1] + g[:, 2:3] * D[2]
            out -= np.bincount(inv_d, weights=f.ravel(), minlength=u.size)
        r[u] += out

    # ------------------------------------------------------------------ the base
    def _kin(self, x) -> np.ndarray:
        """(4, nl) contact quantities of this rank's contacts at the logical state x."""
        if self.law is None:
            return np.zeros((4, 0))
        return self.contacts.kinematics_full(self.law, self.dm.particles(x))

    def _kin_rows(self, rows) -> np.ndarray:
        """The same at the state of everyone's owned rows ``rows`` (collective: the contacts'
        `system.dofmap.Gather`); the same numbers as `_kin` of the whole state."""
        self._w.setArray(rows)
        if self.law is None:
            return np.zeros((4, 0))
        return self.contacts.kinematics_gathered(self.law, self.gather(self._w)).copy()

    @property
    def base_x(self) -> np.ndarray:
        """The whole logical base state, made on each use (collective on several ranks): for
        the readers not yet per rank."""
        return self.owned.whole(self.base_rows)

    @property
    def base_s(self) -> np.ndarray:
        """The base on the owned rows (storage order)."""
        return self.base_rows

    def reset(self, x):
        """Make the whole logical state x the base (its contact quantities taken once, here)."""
        x = np.asarray(x, dtype=float)
        self.base_rows = self.owned.of_logical(x)
        self.base_kin = self._kin(x)
        self._linear()

    def reset_rows(self, rows):
        """Make the state of the owned rows ``rows`` (storage order) the base (collective)."""
        self.base_rows = np.array(rows, dtype=float)
        self.base_kin = self._kin_rows(self.base_rows)
        self._linear()

    def set_overlaps(self, x, dn, rows: bool = False):
        """Base state x (whole logical; owned rows with ``rows``) whose overlaps are *exactly*
        dn (a scalar, or (Nc,): the closed-form first guess)."""
        (self.reset_rows if rows else self.reset)(x)
        dn = np.asarray(dn, dtype=float)
        self.base_kin[0] = dn if dn.ndim == 0 else dn[self.contacts.contacts]

    def rebase(self, w):
        """Fold the increment w (owned rows, storage order) into the base: the contact
        quantities accumulate the increment's own (small) differences, never differences of
        large absolute values."""
        w = np.asarray(w, dtype=float)
        mw, mb = self.owned.max_abs(w, self.base_rows)
        small = mw <= self.INCREMENTAL * mb
        self.base_kin = self.base_kin + self._kin_rows(w)
        self.base_rows = self.base_rows + w
        if small:
            self._increment_linear(w)
        else:
            self._linear()

    def snapshot(self):
        """A copy of the base (to restore after a failed solve)."""
        return (self.base_rows.copy(), self.base_kin.copy(), self.L_hi.copy(), self.L_lo.copy())

    def restore(self, state):
        self.base_rows, self.base_kin, self.L_hi, self.L_lo = (a.copy() for a in state)

    @property
    def L_base(self) -> np.ndarray:
        """L·base (owned rows) in extended precision."""
        return self.L_hi.astype(np.longdouble) + self.L_lo

    def _increment_linear(self, w):
        """L·base += L·w for a small increment w (owned rows; module docstring): float64
        product, error-free sum into the pair."""
        self._w.setArray(w)
        self._L.mult(self._w, self._Lw)
        Lw = self._Lw.getArray() + self.increment_correction(self._w)
        s, e = _two_sum(self.L_hi, Lw)
        self.L_hi, self.L_lo = _two_sum(s, self.L_lo + e)

    def _linear(self):
        """L·base for the owned rows in extended precision, every row evaluated in difference
        coordinates (`system.differencerows.DifferenceRows`, on the rank's window of the base:
        one VecScatter): a rigid translation or rotation of the base gives zero to round-off;
        none at a zero window."""
        self._w.setArray(self.base_rows)
        xw = self.owned.window_values(self._w)
        if not np.any(xw):
            self.L_hi, self.L_lo = np.zeros(self.dm.nloc), np.zeros(self.dm.nloc)
            return
        out = self.owned.rows_of_window(self._rows.apply(xw)).astype(np.longdouble)
        self.L_hi = out.astype(float)
        self.L_lo = (out - self.L_hi).astype(float)

    def linear_residual(self, r, b):
        """r ← L(base + w) - b in place, r holding L·w (float64): L_hi + L·w first (near
        equilibrium they cancel, and a sum that cancels is exact), then L_lo and b, so the
        base's rows (~|L||base|) leave no float64 noise in the residual."""
        r += self.L_hi
        r += self.L_lo
        r -= b

    def destroy(self):
        self._w.destroy()
        self._Lw.destroy()
        self._cgather.destroy()
        self.owned.destroy()

    # ------------------------------------------------------------------ base + increment
    def increment_kinematics(self, Y) -> np.ndarray:
        """(4, nl) contact quantities of an increment Y alone (storage order, distributed)."""
        return self.contacts.kinematics_gathered(self.law, self.gather(Y))

    def kinematics(self, X, out=None) -> Kinematics:
        """Kinematics of this rank's contacts at base + increment X (distributed): each is a
        stored relative quantity plus the increment's, none a difference of large values.
        With ``out`` ((4, nl) float, a work array) the same numbers are formed in it, without
        temporaries; the result's arrays are its rows (overwritten by the next such call)."""
        if out is not None:
            self.contacts.kinematics_gathered(self.law, self.gather(X), out=out)
            np.add(self.base_kin, out, out=out)
            return Kinematics(*out)
        dn, dt, ws, wd = self.base_kin + self.increment_kinematics(X)
        return Kinematics(dn, dt, ws, wd)
