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
                               takes it (`rank_constraint_parts`), as `system.differencerows.DifferenceRows` does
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
           "projection_rows", "constraint_parts", "constraint_triplets", "RankPart",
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
    ke = element_stiffness(section, layout.h if whole else layout.h_in(e0, e1), beam_form)
    qhat = np.asarray(qhat, dtype=float)
    ew = layout.element_weights(qhat) if whole else layout.element_weights(qhat, e0, e1)  # (by index)
    ew = ew * np.asarray(qbar, dtype=float)[None, :]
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
    if part is not None:
        return _part_points(layout, role, region, part)
    nodes = layout.nodes
    pid = np.nonzero(layout.particle_role == role)[0]
    inr = layout.element_region == region
    if pid.size == 0 or not inr.any():
        return None
    first, last = int(inr.argmax()), inr.size - 1 - int(inr[::-1].argmax())  # the region's elements
    x = layout.xp[pid]
    e = np.searchsorted(nodes, x, side="right") - 1
    e = np.clip(e, first, last)
    h = nodes[e + 1] - nodes[e]
    # ξ = 2(x - x1)/h - 1 from the exact difference x - x1 (the midpoint (x1 + x2)/2 would
    # carry its rounding, ε|x|/h: a position error growing along the chain)
    xi = 2.0 * ((x - nodes[e]) / h) - 1.0
    return pid, e, shape_u(xi), shape_v(xi)


def _region_elements(layout: Layout, region: int) -> tuple[int, int]:
    """[first, last] of the elements of ``region`` (B̂: 0 … k_h − 1, B̃: k_h … k_t − 1, B̄
    the rest: one run each, by the layout's bounds); last < first when there are none."""
    roles, Ne = layout.roles, layout.n_elements
    if not roles.coupled:
        return (0, -1) if region in (R_HAT, R_TILDE) else (0, Ne - 1)
    return {R_HAT: (0, roles.kh - 1), R_TILDE: (roles.kh, roles.kt - 1)}.get(region, (roles.kt, Ne - 1))


def _part_points(layout: Layout, role: int, region: int, part: "RankPart"):
    """`interpolation_points` of a rank's part by index (the particles' and nodes' ranges of
    the layout, no array of global length): the same numbers."""
    p0, p1 = part.particles
    sel = np.flatnonzero(layout.particle_role_in(p0, p1) == role)
    first, last = _region_elements(layout, region)
    if sel.size == 0 or last < first:
        return None
    pid = p0 + sel
    x = layout.xp_in(p0, p1)[sel]
    e = np.clip(layout.element_of(x), first, last)
    inside = (e >= part.elements[0]) & (e < part.elements[1])
    if not inside.all():
        pid, x, e = pid[inside], x[inside], e[inside]
    if pid.size == 0:
        return None
    x1, x2 = layout.positions.node(e), layout.positions.node(e + 1)
    xi = 2.0 * ((x - x1) / (x2 - x1)) - 1.0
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


def _dofs_of_role(dm, field: str, role, span):
    """The particle (``field`` "P") or FE dofs (``"D"``) in ``span`` (a, b), or all when
    None, whose role is ``role`` (a span by index: `DofMap.pdof_role_of`, `fe_role_of`)."""
    if span is None:
        return np.nonzero((dm.pdof_role if field == "P" else dm.fe_role) == role)[0]
    j = np.arange(span[0], span[1])
    return j[(dm.pdof_role_of(j) if field == "P" else dm.fe_role_of(j)) == role]


# Each builder yields its blocks one at a time, so a caller that converts and drops each block
# holds one block's arrays at a time.  With a `RankPart` (``part``) each yields the rows of
# the rank's particles and elements only (a superset of its owned rows, each owned row whole).
def support_rows(dm, ks: float, part=None):
    """k_s P on fixed particle dofs (a sphere on the clamp, the string's last sphere)."""
    fixed = _dofs_of_role(dm, "P", FIXED, None if part is None else part.pdofs)
    yield _t(fixed, fixed, ks)


def ghost_rows(dm, ks: float, G: Triplets, part=None):
    """Eq. 78: k_s (P - N_Q̂D̂ D̂ - N_Q̂D D) on the ghost particle dofs (G: their interpolation)."""
    ghost = _dofs_of_role(dm, "P", GHOST, None if part is None else part.pdofs)
    yield _t(ghost, ghost, ks)
    if dm.Ne:
        yield _t(G.rows, dm.fe_index(G.cols), -ks * G.vals)


def fe_rows(dm, ks: float, K: Triplets, part=None):
    """k_s Ď on the clamped FE dofs, (K_w Ď) on the free ones (the FE part of eq. 126)."""
    if not dm.Ne:
        return
    span = None if part is None else part.fedofs
    clamped = _dofs_of_role(dm, "D", FE_CLAMPED, span)
    yield _t(dm.fe_index(clamped), dm.fe_index(clamped), ks)
    free = dm.fe_role_of(K.rows) == FE_FREE
    yield _t(dm.fe_index(K.rows[free]), dm.fe_index(K.cols[free]), K.vals[free])
    # every free row holds its diagonal, if only as a zero: an element of weight 0 (q̂ = 0 in
    # a B̃ element full of ghosts, q̃ = 0) assembles nothing, and natural-order LU needs the
    # entry in the pattern (its pivot fills in from the ghost rows eliminated before it)
    own = dm.fe_index(_dofs_of_role(dm, "D", FE_FREE, span))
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
    yield _t(dm.fe_index(dm.hat_dof(M.rows)), dm.fe_index(dm.hat_dof(M.cols)), ks * M.vals)
    yield _t(dm.fe_index(dm.hat_dof(N.cols)), N.rows, -ks * N.vals)
    yield _t(dm.z_index(M.rows), dm.z_index(M.cols), ks * M.vals)
    hat = dm.fe_role_of(K.rows) == FE_PRESCRIBED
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


class _ByIndex:
    """An index array read by index only (``a[j]``, e.g. `DofMap.zidx_of`): no array kept."""

    def __init__(self, of):
        self._of = of

    def __getitem__(self, j):
        return self._of(j)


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
    pos, lo, hi = layout.positions, [], []  # (positions by index, bisections: no global array)
    spans = [dm.owned_range("D")]
    aZ, bZ = dm.owned_range("Z")
    if bZ > aZ:
        spans.append((int(dm.hat_dof(aZ)), int(dm.hat_dof(bZ - 1)) + 1))
    for a, b in spans:
        if b > a:
            lo.append(a // 4 - int(a % 4 < 3))
            hi.append((b - 1) // 4)
    xab = pos.particle(np.array([owned_p[0], owned_p[1] - 1])) if bP > aP else None
    n0, nL = pos.node1(0), pos.node1(Ne)
    if xab is not None and xab[1] >= n0 and xab[0] <= nL:  # (owned particles in the mesh)
        e = np.clip(layout.element_of(np.clip(xab, n0, nL)), 0, Ne - 1)
        lo.append(int(e[0]))
        hi.append(int(e[1]))
    if not lo:
        return RankPart(owned_p, (0, 0))
    e0, e1 = max(min(lo) - 1, 0), min(max(hi) + 1, Ne - 1) + 1
    p0 = max(pos.first_particle_above(pos.node1(e0)) - 1, 0)
    p1 = min(pos.first_particle_above(pos.node1(e1), strict=True) + 1, Np)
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
    NM = rank_projection_triplets(layout, _ByIndex(dm.zidx_of), part) if dm.coupled else (empty, empty)
    return constraint_parts(dm, ks, K, G, *NM, part=part)
