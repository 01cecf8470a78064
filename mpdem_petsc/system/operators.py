"""The linear operators of the coupled system as COO triplets (plain functions, numpy only).

Each builder returns a `Triplets` (rows, cols, vals) of all its contributions at once;
repeated (row, col) pairs are summed when assembled (`la.aij.csr_pattern`).  Field-local
numbering unless said otherwise: particle dof 3p + c (c = q_x, q_y, ω), FE dof of
`model.element.element_dofs`, compact D̂ index of `DofMap.zidx`; `constraint_triplets` is in the
logical numbering of the augmented unknowns x = [P, Ď, Z] (`system.dofmap`).

    fe_stiffness_blocks        K_w: element stiffness (eqs. 54-58) × energy weights
                               (eqs. 118-119) × row scaling q̄ (§2.4.3), per element
    fe_stiffness_triplets      the same as triplets
    interpolation_triplets     N at particle centroids (eqs. 74-77): N_QD̂, N_Q̂D̂, N_Q̂D
                               (eqs. 78, 123-124)
    projection_triplets        N_QD̂ with compact D̂ columns (eq. 81)
    normal_matrix_triplets     NᵀN of any N given as triplets
    projection_normal_triplets M = N_QD̂ᵀ N_QD̂ (eqs. 81, 89-90), summed element by element
    constraint_triplets        L, the linear rows of the augmented system (problem docstring):
                               supports, ghost rows (eq. 78), K_w on the free FE rows, the
                               projection rows (eq. 81) and the Z rows (B_D̂Qᵀ of eq. 122)
    rank_part                  the particles and elements whose rows a rank builds (its owned
                               rows whole: docs/design/per-rank.md §3); every builder above
                               takes it (`rank_constraint_parts`), as `DifferenceRows` does
"""

from __future__ import annotations

from typing import NamedTuple, Optional

import numpy as np

from mpdem_petsc.model.element import LOCAL_FIELD, element_dofs, element_stiffness, shape_u, shape_v
from mpdem_petsc.model.regions import (
    FE_CLAMPED,
    FE_FREE,
    FE_PRESCRIBED,
    FIXED,
    FREE_HAT,
    GHOST,
    R_HAT,
    R_TILDE,
    Layout,
)

__all__ = ["Triplets", "stiffness_scale", "fe_stiffness_blocks", "blocks_to_triplets",
           "fe_stiffness_triplets", "interpolation_points", "interpolation_triplets", "projection_triplets",
           "normal_matrix_triplets", "projection_normal_triplets", "support_rows", "ghost_rows", "fe_rows",
           "projection_rows", "constraint_parts", "constraint_triplets", "DifferenceRows", "RankPart",
           "rank_part", "rank_projection_triplets", "rank_constraint_parts"]

_EMPTY_I = np.zeros(0, dtype=np.int64)


class Triplets(NamedTuple):
    """COO triplets of a sparse operator: A[rows[k], cols[k]] += vals[k]."""

    rows: np.ndarray
    cols: np.ndarray
    vals: np.ndarray

    @classmethod
    def empty(cls) -> "Triplets":
        return cls(_EMPTY_I, _EMPTY_I, np.zeros(0))


def stiffness_scale(law, section, layout: Layout) -> float:
    """k_s, the stiffness that makes every constraint row a force: E·R of the spheres, else
    EA/h̄ of the rod, else 1."""
    if law is not None and layout.n_particles:
        return float(law.E * law.radius)
    if section is not None and layout.n_elements:
        return float(section.EA / np.mean(layout.h))
    return 1.0


def fe_stiffness_blocks(layout: Layout, section, beam_form: str, qhat, qbar, elements=None):
    """K_w element by element: (dofs (Ne, 7), kw (Ne, 7, 7)), the element stiffness of eqs.
    54-58 times the energy weight of its region (q̂_c in B̂, q̂_c + q̃_e in B̃, 1 in B̄; eqs.
    118-119) and the row scaling q̄_c, per field c of the row.  With ``elements`` (e0, e1)
    the blocks of elements e0 … e1 - 1 only (the same numbers: every block is elementwise)."""
    Ne = layout.n_elements
    e0, e1 = (0, Ne) if elements is None else elements
    whole = (e0, e1) == (0, Ne)
    ke = element_stiffness(section, layout.h if whole else layout.h[e0:e1], beam_form)
    ew = layout.element_weights(np.asarray(qhat, dtype=float))
    ew = (ew if whole else ew[e0:e1]) * np.asarray(qbar, dtype=float)[None, :]
    dofs = element_dofs(Ne) if whole else 4 * np.arange(e0, e1)[:, None] + np.arange(7)[None, :]
    return dofs, ew[:, LOCAL_FIELD][:, :, None] * ke


def blocks_to_triplets(dofs, kw) -> Triplets:
    """The triplets of element blocks (dofs (Ne, 7), kw (Ne, 7, 7)); entries that are exactly
    zero (q̂ = 0 in B̂: those element rows are not assembled at all) are not kept."""
    rows = np.broadcast_to(dofs[:, :, None], kw.shape).ravel()
    cols = np.broadcast_to(dofs[:, None, :], kw.shape).ravel()
    vals = kw.ravel()
    keep = vals != 0.0
    return Triplets(rows[keep], cols[keep], vals[keep])


def fe_stiffness_triplets(layout: Layout, section, beam_form: str, qhat, qbar) -> Triplets:
    """K_w (`fe_stiffness_blocks`) as triplets; entries that are exactly zero (q̂ = 0 in B̂)
    are not kept."""
    if not layout.n_elements:
        return Triplets.empty()
    return blocks_to_triplets(*fe_stiffness_blocks(layout, section, beam_form, qhat, qbar))


def interpolation_points(layout: Layout, role: int, region: int, part: Optional["RankPart"] = None):
    """(pid, e, N^u (n, 2), N^v (n, 3)) of the particles of ``role`` interpolated by the
    elements of ``region`` (eqs. 74-77): the element e holding each centroid x^α and the
    shape functions at ξ(x^α) = (2/h)[x^α - (x1+x2)/2] = 2(x^α - x1)/h - 1 (N^θ = N^u).
    None when there are none.  With a `RankPart`, the particles of its range whose element
    is in its element range (the same numbers: each is the particle's own)."""
    nodes = layout.nodes
    p0 = 0 if part is None else part.particles[0]
    roles = layout.particle_role if part is None else layout.particle_role[p0 : part.particles[1]]
    pid = np.nonzero(roles == role)[0]
    if p0:
        pid += p0
    inr = layout.element_region == region
    if pid.size == 0 or not inr.any():
        return None
    first, last = int(inr.argmax()), inr.size - 1 - int(inr[::-1].argmax())  # the region's elements
    x = layout.xp[pid]
    e = np.searchsorted(nodes, x, side="right") - 1
    e = np.clip(e, first, last)
    if part is not None:
        inside = (e >= part.elements[0]) & (e < part.elements[1])
        if not inside.all():
            pid, x, e = pid[inside], x[inside], e[inside]
        if pid.size == 0:
            return None
    h = nodes[e + 1] - nodes[e]
    # ξ = 2(x - x1)/h - 1 from the exact difference x - x1 (the midpoint (x1 + x2)/2 would
    # carry its rounding, ε|x|/h: a position error growing along the chain)
    xi = 2.0 * ((x - nodes[e]) / h) - 1.0
    return pid, e, shape_u(xi), shape_v(xi)


#: the interpolation rows of a particle, per field: (particle dof c, local FE dofs of the
#: element (`element_dofs` order: u1 v1 θ1 v3 u2 v2 θ2), shape function (u/θ or v) columns)
_INTERP = ((0, (0, 4), "u", (0, 1)), (1, (1, 5, 3), "v", (0, 1, 2)), (2, (2, 6), "u", (0, 1)))


def interpolation_triplets(layout: Layout, roles=(FREE_HAT, GHOST), part: Optional["RankPart"] = None) -> Triplets:
    """COO triplets (particle dof, FE dof, N) of the FE interpolation at particle centroids
    (eqs. 74-77): q^α = N^α d^e with ξ(x^α) = (2/h)[x^α - (x1+x2)/2].

    Free particles in B̂ are interpolated by the B̂ element holding them, ghosts by the B̃
    element holding them (a centroid on a shared node takes its own region's element).
    With a `RankPart`, its particles only (`interpolation_points`).
    """
    rows, cols, vals = [], [], []
    for role, region in ((FREE_HAT, R_HAT), (GHOST, R_TILDE)):
        pts = interpolation_points(layout, role, region, part) if role in roles else None
        if pts is None:
            continue
        pid, e, Nu, Nv = pts
        base = 4 * e
        # q_x ← u1, u2 ; q_y ← v1, v2, v3 ; ω ← θ1, θ2
        for c, dofs, kind, col in _INTERP:
            S = Nu if kind == "u" else Nv
            for d, k in zip(dofs, col):
                rows.append(3 * pid + c)
                cols.append(base + d)
                vals.append(S[:, k])
    if not rows:
        return Triplets.empty()
    rows = np.concatenate(rows).astype(np.int64)
    cols = np.concatenate(cols).astype(np.int64)
    vals = np.concatenate(vals)
    keep = vals != 0.0
    return Triplets(rows[keep], cols[keep], vals[keep])


def projection_triplets(layout: Layout, zidx: np.ndarray, part: Optional["RankPart"] = None) -> Triplets:
    """N_QD̂ (eq. 81): the interpolation at the free particles of B̂, columns the compact D̂
    index ``zidx`` of the FE dof; clamped columns are dropped (neither D̂ nor projected).
    With a `RankPart`, the rows of its particles only."""
    r, c, v = interpolation_triplets(layout, roles=(FREE_HAT,), part=part)
    keep = zidx[c] >= 0
    return Triplets(r[keep], zidx[c[keep]], v[keep])


def normal_matrix_triplets(rows, cols, vals) -> Triplets:
    """Triplets of NᵀN from those of N (each row of N has at most 3 nonzeros); a pair per
    row and pair of its entries (repeated pairs are summed when assembled)."""
    order = np.argsort(rows, kind="stable")
    r, c, v = rows[order], cols[order], vals[order]
    # pair every entry with every entry of the same row
    start = np.searchsorted(r, r, side="left")
    stop = np.searchsorted(r, r, side="right")
    width = int(np.max(stop - start)) if r.size else 0
    I, J, V = [], [], []
    for k in range(width):  # at most 3 passes
        j = start + k
        ok = j < stop
        I.append(c[ok])
        J.append(c[j[ok]])
        V.append(v[ok] * v[j[ok]])
    if not I:
        return Triplets.empty()
    return Triplets(np.concatenate(I), np.concatenate(J), np.concatenate(V))


def projection_normal_triplets(layout: Layout, zidx: np.ndarray, part: Optional["RankPart"] = None) -> Triplets:
    """M = N_QD̂ᵀ N_QD̂ (eqs. 81, 89-90) element by element: for each B̂ element and field,
    the sums over the free particles it holds of the products of their shape functions
    (the same matrix as ``normal_matrix_triplets(*projection_triplets(layout, zidx))``, about
    17 triplets per element instead of 17 per particle).  Rows and columns are the compact
    D̂ index ``zidx``; clamped dofs are dropped.  With a `RankPart`, the sums of its elements
    only (its particle range holds every particle of them: each sum is the serial one)."""
    pts = interpolation_points(layout, FREE_HAT, R_HAT, part)
    if pts is None:
        return Triplets.empty()
    _, e, Nu, Nv = pts
    # runs of particles in one element (centroids are ordered along x: one run per element)
    start = np.flatnonzero(np.concatenate([[True], e[1:] != e[:-1]]))
    base = 4 * e[start]
    rows, cols, vals = [], [], []
    for _, dofs, kind, col in _INTERP:
        S = Nu if kind == "u" else Nv
        for a, ka in zip(dofs, col):
            for b, kb in zip(dofs, col):
                rows.append(zidx[base + a])
                cols.append(zidx[base + b])
                vals.append(np.add.reduceat(S[:, ka] * S[:, kb], start))
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    keep = (rows >= 0) & (cols >= 0) & (vals != 0.0)
    return Triplets(rows[keep], cols[keep], vals[keep])


# ---------------------------------------------------------------------- the linear rows L
def _t(r, c, v) -> Triplets:
    r = np.asarray(r, dtype=np.int64).ravel()
    return Triplets(r, np.asarray(c, dtype=np.int64).ravel(),
                    np.broadcast_to(np.asarray(v, dtype=float), r.shape).ravel())


def _of_role(roles, role, span):
    """The indices in ``span`` (a, b), or all when None, whose entry of ``roles`` is ``role``."""
    if span is None:
        return np.nonzero(roles == role)[0]
    return np.nonzero(roles[span[0] : span[1]] == role)[0] + span[0]


# Each builder yields its blocks one at a time, so a caller that converts and drops each block
# holds one block's arrays at a time.  With a `RankPart` (``part``) each yields the rows of
# the rank's particles and elements only (a superset of its owned rows, each owned row whole).
def support_rows(dm, ks: float, part=None):
    """k_s P on fixed particle dofs (a sphere on the clamp, the string's last sphere)."""
    fixed = _of_role(dm.pdof_role, FIXED, None if part is None else part.pdofs)
    yield _t(fixed, fixed, ks)


def ghost_rows(dm, ks: float, G: Triplets, part=None):
    """Eq. 78: k_s (P - N_Q̂D̂ D̂ - N_Q̂D D) on the ghost particle dofs (G: their interpolation)."""
    ghost = _of_role(dm.pdof_role, GHOST, None if part is None else part.pdofs)
    yield _t(ghost, ghost, ks)
    if dm.Ne:
        yield _t(G.rows, dm.fe_index(G.cols), -ks * G.vals)


def fe_rows(dm, ks: float, K: Triplets, part=None):
    """k_s Ď on the clamped FE dofs, (K_w Ď) on the free ones (the FE part of eq. 126)."""
    if not dm.Ne:
        return
    span = None if part is None else part.fedofs
    clamped = _of_role(dm.fe_role, FE_CLAMPED, span)
    yield _t(dm.fe_index(clamped), dm.fe_index(clamped), ks)
    free = dm.fe_role[K.rows] == FE_FREE
    yield _t(dm.fe_index(K.rows[free]), dm.fe_index(K.cols[free]), K.vals[free])
    # every free row holds its diagonal, if only as a zero: an element of weight 0 (q̂ = 0 in
    # a B̃ element full of ghosts, q̃ = 0) assembles nothing, and natural-order LU needs the
    # entry in the pattern (its pivot fills in from the ghost rows eliminated before it)
    own = dm.fe_index(_of_role(dm.fe_role, FE_FREE, span))
    yield _t(own, own, 0.0)


def projection_rows(dm, ks: float, K: Triplets, N: Triplets, M: Triplets):
    """The B_D̂Q = M⁻¹N_QD̂ᵀ part of eq. 122 without forming it (N: `projection_triplets`,
    M: `projection_normal_triplets`):

        free particle rows  + k_s N_QD̂ Z                   (B_D̂Qᵀ F^INT,D̂ in R^Q)
        D̂ rows              k_s (M D̂ - N_QD̂ᵀ P)             (eq. 81: D̂ = M⁻¹ N_QD̂ᵀ Q)
        Z rows              k_s M Z - (K_w Ď)_D̂              (Z = k_s⁻¹ M⁻¹ F^INT,D̂)
    """
    if not dm.coupled:
        return
    yield _t(N.rows, dm.z_index(N.cols), ks * N.vals)
    yield _t(dm.fe_index(dm.hat_dofs[M.rows]), dm.fe_index(dm.hat_dofs[M.cols]), ks * M.vals)
    yield _t(dm.fe_index(dm.hat_dofs[N.cols]), N.rows, -ks * N.vals)
    yield _t(dm.z_index(M.rows), dm.z_index(M.cols), ks * M.vals)
    hat = dm.fe_role[K.rows] == FE_PRESCRIBED
    yield _t(dm.z_index_of_fe(K.rows[hat]), dm.fe_index(K.cols[hat]), -K.vals[hat])


def constraint_parts(dm, ks: float, K: Triplets, G: Triplets, N: Triplets, M: Triplets, part=None):
    """The blocks of `constraint_triplets` (logical numbering), one at a time; with a
    `RankPart` (K, G, N, M then of its elements and particles: `rank_projection_triplets`),
    the blocks of the rank's rows (every owned row whole, in the serial order)."""
    yield from support_rows(dm, ks, part)
    yield from ghost_rows(dm, ks, G, part)
    yield from fe_rows(dm, ks, K, part)
    yield from projection_rows(dm, ks, K, N, M)


def constraint_triplets(dm, ks: float, K: Triplets, G: Triplets, N: Triplets, M: Triplets) -> Triplets:
    """L, every linear row of the augmented system (logical numbering; problem docstring):
    `support_rows`, `ghost_rows` (eq. 78), `fe_rows`, `projection_rows` (eqs. 81, 122).
    The nonlinear rows F_w^DE(P) are added by the contact map (`system.contactmap`)."""
    parts = list(constraint_parts(dm, ks, K, G, N, M))
    if not parts:
        return Triplets.empty()
    return Triplets(*(np.concatenate(a) for a in zip(*parts)))


# ---------------------------------------------------------------------- a rank's part
class RankPart(NamedTuple):
    """The particles p0 … p1 - 1 and elements e0 … e1 - 1 whose contributions a rank builds
    (`rank_part`): every element with an owned row among its 7 dofs or holding an owned
    particle, one more element on each side, and every particle inside those elements."""

    particles: tuple
    elements: tuple

    @property
    def pdofs(self):
        return 3 * self.particles[0], 3 * self.particles[1]

    @property
    def fedofs(self):
        e0, e1 = self.elements
        return (4 * e0, 4 * e1 + 3) if e1 > e0 else (0, 0)


def _element_of(nodes, x):
    return np.clip(np.searchsorted(nodes, x, side="right") - 1, 0, nodes.size - 2)


def rank_part(dm, layout: Layout) -> RankPart | None:
    """This rank's `RankPart` from its owned ranges (`DofMap.owned_range`, per-rank.md §3), or
    None in serial (the whole scene).  Elements: for each owned FE dof range [lo, hi) (its Ď
    rows, and its Z rows through ``hat_dofs``) ⌊lo/4⌋ - [lo mod 4 < 3] … ⌊(hi - 1)/4⌋ (a
    corner dof belongs to the elements on both sides of its node), and the elements holding
    its first and last owned particle; then one element more on each side.  Particles: those
    between the first and last node of those elements, one more on each side (a centroid
    within the layout's tolerance past a region's end is interpolated from inside it)."""
    if dm.comm.getSize() == 1:
        return None
    aP, bP = dm.owned_range("P")
    Np, Ne = dm.Np, dm.Ne
    owned_p = (aP // 3, (bP + 2) // 3) if bP > aP else (0, 0)
    if not Ne:
        return RankPart(owned_p, (0, 0))
    nodes, lo, hi = layout.nodes, [], []
    spans = [dm.owned_range("D")]
    aZ, bZ = dm.owned_range("Z")
    if bZ > aZ:
        spans.append((int(dm.hat_dofs[aZ]), int(dm.hat_dofs[bZ - 1]) + 1))
    for a, b in spans:
        if b > a:
            lo.append(a // 4 - int(a % 4 < 3))
            hi.append((b - 1) // 4)
    xab = layout.xp[[owned_p[0], owned_p[1] - 1]] if bP > aP else None
    if xab is not None and xab[1] >= nodes[0] and xab[0] <= nodes[-1]:  # (owned particles in the mesh)
        e = _element_of(nodes, np.clip(xab, nodes[0], nodes[-1]))
        lo.append(int(e[0]))
        hi.append(int(e[1]))
    if not lo:
        return RankPart(owned_p, (0, 0))
    e0, e1 = max(min(lo) - 1, 0), min(max(hi) + 1, Ne - 1) + 1
    xp = layout.xp
    p0 = max(int(np.searchsorted(xp, nodes[e0], side="left")) - 1, 0)
    p1 = min(int(np.searchsorted(xp, nodes[e1], side="right")) + 1, Np)
    if owned_p[1] > owned_p[0]:
        p0, p1 = min(p0, owned_p[0]), max(p1, owned_p[1])
    return RankPart((p0, p1), (e0, e1))


def rank_projection_triplets(layout: Layout, zidx: np.ndarray, part: RankPart | None):
    """(N_QD̂, M) as triplets (`projection_triplets`, `projection_normal_triplets`) for a rank's
    part: the rows of its particles and the sums of its elements (the whole with None)."""
    return projection_triplets(layout, zidx, part), projection_normal_triplets(layout, zidx, part)


def rank_constraint_parts(dm, layout: Layout, ks: float, K_blocks, part: RankPart):
    """`constraint_parts` of a rank's part: K_w of its elements (``K_blocks``, of
    `fe_stiffness_blocks` with ``part.elements``), the ghost interpolation and the projection's
    N_QD̂ and M of its particles and elements; every owned row whole, in the serial order."""
    empty = Triplets.empty()
    K = blocks_to_triplets(*K_blocks) if K_blocks is not None else empty
    G = interpolation_triplets(layout, roles=(GHOST,), part=part) if dm.Ne else empty
    NM = rank_projection_triplets(layout, dm.zidx, part) if dm.coupled else (empty, empty)
    return constraint_parts(dm, ks, K, G, *NM, part=part)


# ---------------------------------------------------------------------- L·x in difference coordinates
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
        nodes = layout.nodes
        x1 = nodes[e].astype(dtype)
        self.pid, self.e = pid, e
        self.h = nodes[e + 1].astype(dtype) - x1
        self.dx = layout.xp[pid].astype(dtype) - x1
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
        of the differences (d the FE dofs from the part's first, P (Np, 3))."""
        u1, v1, t1, v3, u2, v2, t2 = d[self.dofs].T
        q = P[self.pid]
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
        self.fixed = _of_role(dm.pdof_role, FIXED, pd)
        self.Ne = dm.Ne
        if not dm.Ne:
            return
        #: the part's FE dofs [f0, f1) and elements [e0, e1) (every one in serial): with a
        #: `RankPart` the rows of its elements and particles only, its owned rows whole
        self.f0, self.f1 = (0, dm.nD) if part is None else part.fedofs
        e0, e1 = (0, dm.Ne) if part is None else part.elements
        self.clamped = _of_role(dm.fe_role, FE_CLAMPED, None if part is None else (self.f0, self.f1))
        nodes = layout.nodes if part is None else layout.nodes[e0 : e1 + 1]
        self.h = nodes[1:].astype(dt) - nodes[:-1].astype(dt)
        self.edofs, self.kw = K_blocks
        # where an element row goes: a free FE row (+), a Z row (-, the B_D̂Qᵀ K_w Ď part), or
        # nowhere (a clamped row is k_s Ď)
        role = dm.fe_role[self.edofs]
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
            self.prescribed = dm.fe_role[f0:f1] == FE_PRESCRIBED
            self.zloc = dm.zidx[f0:f1]
            self.d_rows = np.where(self.prescribed, dm.fe_index(np.arange(f0, f1)), -1)
            self.z_rows = np.where(self.prescribed, dm.z_index(np.maximum(self.zloc, 0)), -1)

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

    def element_forces(self, d):
        """(Ne, 7) k_w^e (d^e - r^e) of the FE dofs d (nD,)."""
        u1, v1, t1, v3, u2, v2, t2 = d[self.edofs].T
        zero = np.zeros_like(u1)
        delta = (zero, zero, zero, (v3 - v1) - t1 * (self.h / 2), u2 - u1, (v2 - v1) - t1 * self.h, t2 - t1)
        f = np.zeros(self.edofs.shape, dtype=self.dtype)
        for j in range(3, 7):  # (the rigid motion's own dofs have zero deformation)
            f += self.kw[:, :, j].astype(self.dtype) * delta[j][:, None]
        return f

    def apply(self, x) -> np.ndarray:
        """L·x (logical, in `dtype`) of a logical state x: with a `RankPart`, right on the
        part's owned rows only (the others may miss contributions)."""
        dm, ks = self.dm, self.ks
        x = np.asarray(x, dtype=self.dtype)
        out = np.zeros(dm.n, dtype=self.dtype)
        out[self.fixed] = ks * x[self.fixed]
        if not self.Ne:
            return out
        P, d, Z = dm.particles(x), x[dm.oD : dm.oZ], x[dm.oZ :]
        cl = dm.fe_index(self.clamped)
        out[cl] = ks * x[cl]
        f = self.element_forces(d)
        for j in range(7):
            r = self.erow[:, j]
            ok = r >= 0
            out[r[ok]] += self.esign[ok, j] * f[ok, j]
        g, dl = self.ghost, d[self.f0 : self.f1]
        if not g.empty:
            rows = 3 * g.pid[:, None] + np.arange(3)
            out[rows] -= ks * g.error(P, dl).T
        h = self.hat
        if h is not None and not h.empty:
            dh = np.where(self.prescribed, dl, 0)  # the projection's columns are D̂ only
            zf = np.zeros(self.f1 - self.f0, dtype=self.dtype)
            z = self.zloc >= 0
            zf[z] = Z[self.zloc[z]]
            NZ = h.interpolate(zf)
            rows = 3 * h.pid[:, None] + np.arange(3)
            out[rows] += ks * NZ.T  # k_s N_QD̂ Z on the free particles
            h.transpose(ks * h.error(P, dh), out, self.d_rows)  # k_s N_QD̂ᵀ (N D̂ - P)
            h.transpose(ks * NZ, out, self.z_rows)  # k_s M Z
        return out
