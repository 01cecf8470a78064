"""L·x, every linear row of the augmented system, in difference coordinates (issue 20, item 6),
on a rank's *window*: the logical unknowns its part reads (docs/design/per-rank.md §2, §6 step 7).

A rank's `system.operators.RankPart` (particles p0 … p1 - 1, elements e0 … e1 - 1) reads the
particle dofs [3p0, 3p1), the FE dofs [f0, f1) = [4e0, 4e1 + 3) and the multipliers of the D̂
dofs among them, [z0, z1): three contiguous logical ranges, concatenated, are the window
(`DifferenceRows.window_logical`).  `DifferenceRows.apply` takes and returns vectors on the
window, right on the part's owned rows (`own_pos`: their positions, in storage order).  In
serial the window is the whole logical state (p0 = f0 = z0 = 0): the same arithmetic as the
global vectors.
"""

from __future__ import annotations

import numpy as np

from mpdem_petsc.model.regions import FE_CLAMPED, FE_FREE, FE_PRESCRIBED, FIXED, FREE_HAT, GHOST, R_HAT, R_TILDE, Layout
from mpdem_petsc.system.operators import RankPart, _dofs_of_role, interpolation_points

__all__ = ["DifferenceRows"]

_LD = np.longdouble


class _Interpolation:
    """The particles of ``role`` interpolated by the elements of ``region`` (eqs. 74-77), with
    their shape functions from the positions' own differences: t = (x^α - x1)/h = (1 + ξ)/2,
    x^α - x1 and h exact differences of the float64 data (ξ formed as (2/h)(x - (x1+x2)/2)
    carries the rounding of the midpoint, ε·|x|/h: a position error that grows along the
    chain)."""

    def __init__(self, layout: Layout, role: int, region: int, dtype=_LD, part=None):
        pts = interpolation_points(layout, role, region, part)
        self.empty = pts is None
        if self.empty:
            return
        pid, e, _, _ = pts
        pos = layout.positions  # (by index: the nodes' and centroids' floats, no global array)
        x1 = pos.node(e).astype(dtype)
        self.pid, self.e = pid, e
        #: the particles as rows of the window's (np, 3) particle block (from the part's first)
        self.ploc = pid - (0 if part is None else part.particles[0])
        self.h = pos.node(e + 1).astype(dtype) - x1
        self.dx = pos.particle(pid).astype(dtype) - x1
        t = self.dx / self.h
        xi = 2 * t - 1
        self.Nu = np.stack([1 - t, t])  # N^u = N^θ (eq. 52): corners 1, 2
        self.Nv = np.stack([xi * (xi - 1) / 2, xi * (xi + 1) / 2, 1 - xi * xi])  # eq. 53: 1, 2, middle
        # (n, 7) u1 v1 θ1 v3 u2 v2 θ2, as indices of the FE dofs from the part's first, 4 e0
        f0 = 0 if part is None else part.fedofs[0]
        self.dofs = 4 * e[:, None] + (np.arange(7) - f0)[None, :]
        # runs of particles in one element (centroids increase along x)
        self.starts = np.flatnonzero(np.concatenate([[True], e[1:] != e[:-1]]))

    def error(self, P, d):
        """(3, n) N d - q at the particles, written against the element's rigid motion
        r = (u1, v1 + θ1 (x - x1), θ1): N (d - r) - (q - r(x^α)) (N reproduces r exactly), so
        every term is a difference and a rigid translation or rotation gives zero to round-off
        of the differences (d the FE dofs from the part's first, P the part's (np, 3))."""
        u1, v1, t1, v3, u2, v2, t2 = d[self.dofs].T
        q = P[self.ploc]
        eu = self.Nu[1] * (u2 - u1) - (q[:, 0] - u1)
        ev = (self.Nv[1] * ((v2 - v1) - t1 * self.h) + self.Nv[2] * ((v3 - v1) - t1 * (self.h / 2))
              - ((q[:, 1] - v1) - t1 * self.dx))
        et = self.Nu[1] * (t2 - t1) - (q[:, 2] - t1)
        return np.stack([eu, ev, et])

    def interpolate(self, d):
        """(3, n) N d at the particles (d a force-like field: nothing to remove)."""
        u1, v1, t1, v3, u2, v2, t2 = d[self.dofs].T
        return np.stack([self.Nu[0] * u1 + self.Nu[1] * u2,
                         self.Nv[0] * v1 + self.Nv[1] * v2 + self.Nv[2] * v3,
                         self.Nu[0] * t1 + self.Nu[1] * t2])

    def transpose(self, c, out, rows):
        """out[rows[dof]] += (Nᵀ c)[dof] for per-particle values c (3, n): summed element by
        element (one run of particles each), then added one local dof at a time (distinct
        rows within a local dof); ``rows`` maps an FE dof (from the part's first) to its row,
        -1 for none."""
        Nu, Nv = self.Nu, self.Nv
        parts = (Nu[0] * c[0], Nv[0] * c[1], Nu[0] * c[2], Nv[2] * c[1], Nu[1] * c[0], Nv[1] * c[1], Nu[1] * c[2])
        edofs = self.dofs[self.starts]
        for j, v in enumerate(parts):
            r = rows[edofs[:, j]]
            ok = r >= 0
            out[r[ok]] += np.add.reduceat(v, self.starts)[ok]


class DifferenceRows:
    """L·x, every linear row of the augmented system (`constraint_triplets`, problem
    docstring), evaluated in difference coordinates (issue 20, item 6).

    L's entries are float64 roundings of sums of products (k_e entries such as (2A/h)G·7/6,
    shape functions at a ξ formed from absolute positions), so the rounded L no longer
    annihilates a rigid translation or a rigid rotation exactly: applied to a base state of
    ~10² m (v ≈ φ·x along a long chain) it leaves a spurious force of ~1e-16·|L||x| a row,
    coherent along the chain, whose response moved the tip q_y of the full overlap by 6e-10
    (10⁴ spheres), 4.3e-7 (10⁵), 4e-4 (10⁶) relative.  Summing the rounded entries exactly
    (`la.aij._SlotSums`) removes only what the slot sums lose, not the rounding of each
    element's own entries.  Here every row is evaluated from differences instead:

    * an element's rows as k_w^e (d^e - r^e), r^e = (u1, v1 + θ1 (x - x1), θ1) its rigid
      motion (k^e r^e = 0 for both beam forms, eqs. 54-58), so the rounded entries multiply
      the element's deformation only;
    * a projection row (eq. 81: k_s (M D̂ - N_QD̂ᵀ P) = k_s N_QD̂ᵀ (N D̂ - P)) and a ghost row
      (eq. 78: k_s (P - N D)) from each particle's interpolation error against the same
      rigid motion (`_Interpolation.error`), the shape functions from the positions'
      differences in extended precision;
    * the Z terms (k_s N_QD̂ Z, k_s M Z: Z is a force, not a position) and the diagonal rows
      (k_s P of a fixed sphere, k_s Ď of a clamped dof) as they are.

    In exact arithmetic this is L·x; a rigid translation plus a rigid rotation of any state
    gives zero to round-off of the differences.  Every row is then of the size of the forces
    it carries (not ~k_s|x|, cancelling), and each term's rounding is ε of a local quantity,
    so float64 arithmetic is enough (`DTYPE`; the same tip q_y at 10⁵ as np.longdouble, to
    1e-13, at a third of the old extended pass's time).  The Jacobian keeps PETSc's rounded
    L (it only decides how Newton steps); an increment's float64 L·w is corrected by the
    entries' lost parts and `rigid_defects` (`system.precision.IncrementalState`)."""

    #: the arithmetic: float64 is enough (every term is a local difference, so its rounding is
    #: ε of a local quantity, not of a position); np.longdouble for `system.reference`
    DTYPE = np.float64

    def __init__(self, dm, layout: Layout, ks: float, K_blocks, dtype=None, part: RankPart | None = None):
        self.dtype = dt = self.DTYPE if dtype is None else dtype
        self.dm, self.ks = dm, dt(ks)
        pd = None if part is None else part.pdofs
        self.fixed = _dofs_of_role(dm, "P", FIXED, pd)
        self.Ne = dm.Ne
        self.p0, self.p1 = (0, dm.Np) if part is None else part.particles
        self.f0 = self.f1 = self.z0 = self.z1 = 0
        if dm.Ne:
            self._init_elements(dm, layout, K_blocks, part)
        self._init_window(dm)

    def _init_elements(self, dm, layout, K_blocks, part):
        dt = self.dtype
        #: the part's FE dofs [f0, f1) and elements [e0, e1) (every one in serial): with a
        #: `RankPart` the rows of its elements and particles only, its owned rows whole
        self.f0, self.f1 = (0, dm.nD) if part is None else part.fedofs
        e0, e1 = (0, dm.Ne) if part is None else part.elements
        self.clamped = _dofs_of_role(dm, "D", FE_CLAMPED, None if part is None else (self.f0, self.f1))
        nodes = layout.nodes if part is None else layout.nodes_in(e0, e1 + 1)
        self.h = nodes[1:].astype(dt) - nodes[:-1].astype(dt)
        self.edofs, self.kw = K_blocks
        # where an element row goes: a free FE row (+), a Z row (-, the B_D̂Qᵀ K_w Ď part), or
        # nowhere (a clamped row is k_s Ď)
        role = dm.fe_role_of(self.edofs)
        self.erow = np.full(self.edofs.shape, -1, dtype=np.int64)
        self.esign = np.zeros(self.edofs.shape)
        free = role == FE_FREE
        self.erow[free] = dm.fe_index(self.edofs[free])
        self.esign[free] = 1.0
        if dm.coupled:
            hat = role == FE_PRESCRIBED
            self.erow[hat] = dm.z_index_of_fe(self.edofs[hat])
            self.esign[hat] = -1.0
        self.ghost = _Interpolation(layout, GHOST, R_TILDE, dt, part)
        self.hat = _Interpolation(layout, FREE_HAT, R_HAT, dt, part) if dm.coupled else None
        if self.hat is not None:
            f0, f1 = self.f0, self.f1
            self.prescribed = dm.fe_role_of(np.arange(f0, f1)) == FE_PRESCRIBED
            self.zloc = dm.zidx_of(np.arange(f0, f1))
            self.d_rows = np.where(self.prescribed, dm.fe_index(np.arange(f0, f1)), -1)
            self.z_rows = np.where(self.prescribed, dm.z_index(np.maximum(self.zloc, 0)), -1)
            z = self.zloc[self.zloc >= 0]
            if z.size:
                self.z0, self.z1 = int(z.min()), int(z.max()) + 1

    def _init_window(self, dm):
        """The window (module docstring): its logical indices, and every index of `apply` as a
        position in it (a logical index l of field P, D, Z at l - 3p0, nPw + l - oD - f0,
        nPw + nDw + l - oZ - z0)."""
        nPw, nDw = 3 * (self.p1 - self.p0), self.f1 - self.f0
        self.window_sizes = (nPw, nDw, self.z1 - self.z0)
        self.window_logical = np.concatenate([np.arange(3 * self.p0, 3 * self.p1),
                                              dm.oD + np.arange(self.f0, self.f1),
                                              dm.oZ + np.arange(self.z0, self.z1)]).astype(np.int64)
        self._fixed_w = self.fixed - 3 * self.p0
        if not self.Ne:
            return
        self._cl_w = nPw + (self.clamped - self.f0)
        self._edofs_w = self.edofs - self.f0
        self._erow_w = self.position(self.erow)
        if self.hat is not None:
            self._d_rows_w = self.position(self.d_rows)
            self._z_rows_w = self.position(self.z_rows)
            self._zloc_w = self.zloc - self.z0

    def position(self, logical) -> np.ndarray:
        """The positions in the window of logical indices (-1 stays -1)."""
        logical = np.asarray(logical, dtype=np.int64)
        dm, (nPw, nDw, _) = self.dm, self.window_sizes
        pos = np.where(logical < dm.oD, logical - 3 * self.p0,
                       np.where(logical < dm.oZ, nPw + logical - dm.oD - self.f0,
                                nPw + nDw + logical - dm.oZ - self.z0))
        return np.where(logical < 0, -1, pos)

    def rigid_defects(self, el):
        """(3, n, 7) k_w^e r for the unit rigid motions of elements ``el``: u1 = 1, v1 = 1, and
        θ1 = 1 (v = x - x1 on the v dofs), summed exactly from the float64 entries: zero in
        exact arithmetic, what the rounded entries make of a rigid motion.  L·w -
        (u1, v1, θ1)·these is L·w in difference coordinates (`system.precision`)."""
        kw = self.kw[el].astype(_LD)
        h = (self.h[el]).astype(_LD)[:, None]
        cu = kw[:, :, 0] + kw[:, :, 4]
        cv = kw[:, :, 1] + kw[:, :, 3] + kw[:, :, 5]
        ct = kw[:, :, 2] + kw[:, :, 6] + kw[:, :, 3] * (h / 2) + kw[:, :, 5] * h
        return np.stack([cu, cv, ct]).astype(float)

    def element_forces(self, d, edofs=None):
        """(ne, 7) k_w^e (d^e - r^e) of the FE dofs d (nD,; with ``edofs`` the elements' dofs
        as indices of d)."""
        u1, v1, t1, v3, u2, v2, t2 = d[self.edofs if edofs is None else edofs].T
        zero = np.zeros_like(u1)
        delta = (zero, zero, zero, (v3 - v1) - t1 * (self.h / 2), u2 - u1, (v2 - v1) - t1 * self.h, t2 - t1)
        f = np.zeros(self.edofs.shape, dtype=self.dtype)
        for j in range(3, 7):  # (the rigid motion's own dofs have zero deformation)
            f += self.kw[:, :, j].astype(self.dtype) * delta[j][:, None]
        return f

    def apply(self, x) -> np.ndarray:
        """L·x (in `dtype`) of a state x on the window (`window_logical`; in serial the logical
        state), on the window: with a `RankPart`, right on the part's owned rows only (the
        others may miss contributions)."""
        ks, (nPw, nDw, _) = self.ks, self.window_sizes
        x = np.asarray(x, dtype=self.dtype)
        out = np.zeros(x.size, dtype=self.dtype)
        out[self._fixed_w] = ks * x[self._fixed_w]
        if not self.Ne:
            return out
        P, d, Z = x[:nPw].reshape(-1, 3), x[nPw : nPw + nDw], x[nPw + nDw :]
        cl = self._cl_w
        out[cl] = ks * x[cl]
        f = self.element_forces(d, self._edofs_w)
        for j in range(7):
            r = self._erow_w[:, j]
            ok = r >= 0
            out[r[ok]] += self.esign[ok, j] * f[ok, j]
        g = self.ghost
        if not g.empty:
            rows = 3 * g.ploc[:, None] + np.arange(3)
            out[rows] -= ks * g.error(P, d).T
        h = self.hat
        if h is not None and not h.empty:
            dh = np.where(self.prescribed, d, 0)  # the projection's columns are D̂ only
            zf = np.zeros(nDw, dtype=self.dtype)
            z = self.zloc >= 0
            zf[z] = Z[self._zloc_w[z]]
            NZ = h.interpolate(zf)
            rows = 3 * h.ploc[:, None] + np.arange(3)
            out[rows] += ks * NZ.T  # k_s N_QD̂ Z on the free particles
            h.transpose(ks * h.error(P, dh), out, self._d_rows_w)  # k_s N_QD̂ᵀ (N D̂ - P)
            h.transpose(ks * NZ, out, self._z_rows_w)  # k_s M Z
        return out
