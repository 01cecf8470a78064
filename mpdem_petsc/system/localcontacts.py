"""This rank's contacts, built from its own rows (issue 22 item 2; docs/design/per-rank.md §3, §6 step 4).

`system.contactmap.ContactMap` lists every contribution of every contact force to the residual
rows of x = [P, Ď, Z] (≈ 6 Nc entries): a free particle dof q receives w f on its own row
(F_w^DE,Q, eqs. 122 / 125), a ghost particle dof q̂ sends w N f to the free FE rows and -w N f to
the Z rows of the D̂ dofs of the element that interpolates it (N_Q̂Dᵀ F_w^DE,Q̂ and -N_Q̂D̂ᵀ F_w^DE,Q̂,
eq. 126), w the contact's energy weight (1 in B^DE, 1 - q̂_c in B̂ and B̃; eqs. 114-115).  A rank
assembles the entries whose target row it owns: `LocalContacts`.

`rank_contacts` builds them without the global map.  From the rank's owned index ranges of the
three fields (`DofMap.owned_range`) it takes the candidate contacts [c_lo, c_hi] (`contact_interval`):
both contacts of every particle with an owned dof, and of every particle inside a B̃ element
with an owned Ď or Z row among its seven dofs (one sphere more at each end: a ghost on a region
bound is interpolated by the element next to it).  For the particles of those contacts it forms the
targets as `build_contact_map` does, the ghosts' from their own interpolation triplets (eqs.
74-77, `_ghost_interpolation`), keeps the entries whose target storage row is owned
(`DofMap.storage_index`) and lays them out as `localize` does with the global map: the same
entries in the same order, so the same sums to the bit.  Everything here is O(the rank's rows);
`localize` (the global map's share) stays as the test oracle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpdem_petsc.model.element import shape_u, shape_v
from mpdem_petsc.model.regions import FE_FREE, FE_PRESCRIBED, FREE_DE, FREE_HAT, GHOST, R_DE
from mpdem_petsc.system.operators import _INTERP, Triplets

__all__ = ["LocalContacts", "localize", "contact_interval", "rank_contacts", "ghost_triplets"]


@dataclass(frozen=True)
class LocalContacts:
    """The contact entries this rank assembles (their target rows are owned) and the particle
    values it reads for them (its own and other ranks' rows)."""

    #: (nl,) global numbers of the contacts these entries need, increasing
    contacts: np.ndarray
    #: (Tl,) target row of each entry, local storage index (storage row - r0)
    row: np.ndarray
    #: (Tl,) target row of each entry, logical index (a free particle dof, a free FE dof, a Z row)
    target: np.ndarray
    #: (Tl,) weight of each entry: the contact's energy weight × the target coefficient (1, ±N)
    weight: np.ndarray
    #: (Tl,) index of each entry's force component in ``f.ravel()`` for the local forces
    #: f (nl, 6) of ``contacts``
    force_index: np.ndarray
    #: (ng,) storage indices of the particle dofs the contacts read (a `system.dofmap.Gather`)
    gathered: np.ndarray
    #: (nl, 3) positions in the gathered values of sphere α's (q_x, q_y, ω), per contact
    #: (None when `consecutive`: see `alpha`)
    alpha_index: np.ndarray | None
    #: (nl, 3) the same for sphere β
    beta_index: np.ndarray | None
    #: number of rows this rank owns (length of its residual)
    nloc: int
    #: the gathered values are the particles contacts[0] … contacts[-1] + 1 in order (so α's
    #: and β's values are two overlapping slices, no index arrays needed)
    consecutive: bool = False
    #: (Tl,) indices into a global `ContactMap`'s entries (`localize` only; None per rank)
    entries: np.ndarray | None = None

    @property
    def alpha(self) -> np.ndarray:
        """(nl, 3) positions in the gathered values of sphere α's (q_x, q_y, ω), per contact."""
        if self.alpha_index is not None:
            return self.alpha_index
        return 3 * np.arange(self.contacts.size)[:, None] + np.arange(3)

    @property
    def beta(self) -> np.ndarray:
        """(nl, 3) the same for sphere β."""
        return self.beta_index if self.beta_index is not None else self.alpha + 3

    def kinematics_gathered(self, law, g, out=None) -> np.ndarray:
        """(4, nl) (δn, δt, ω^α+ω^β, ω^α-ω^β) from gathered values g; into ``out`` (4, nl)
        when given (the same numbers, no temporaries when `consecutive`)."""
        if self.consecutive:
            g3 = np.asarray(g).reshape(-1, 3)
            qa, qb = g3[:-1], g3[1:]
        else:
            qa, qb = g[self.alpha_index], g[self.beta_index]
        if out is not None:
            law.kinematics(qa, qb, out=out)
            return out
        return np.stack(law.kinematics(qa, qb))

    def kinematics_full(self, law, P) -> np.ndarray:
        """(4, nl) the same from the full (Np, 3) particle states P."""
        if not self.contacts.size:
            return np.zeros((4, 0))
        return np.stack(law.kinematics(P[self.contacts], P[self.contacts + 1]))

    def residual(self, f) -> np.ndarray:
        """The owned rows' contact part Σ weight·f of local forces f (nl, 6)."""
        return np.bincount(self.row, self.weight * f.ravel()[self.force_index], minlength=self.nloc)


def ghost_triplets(layout, p0: int, p1: int):
    """`_ghost_interpolation` of particles p0 … p1 − 1 as `system.operators.Triplets`."""
    return Triplets(*_ghost_interpolation(layout, p0, p1))


def _assemble(dm, c, component, target, weight, row_s, entries=None) -> LocalContacts:
    """`LocalContacts` of the owned entries (contact c non-decreasing, its component, logical
    and storage target rows, weight), in the order given."""
    # c is non-decreasing: its distinct values, and each entry's place among them, without a
    # sort or a search (the count of the distinct values up to it)
    first = np.empty(c.size, dtype=bool)
    first[:1] = True
    np.not_equal(c[1:], c[:-1], out=first[1:])
    lc = c[first]
    force_index = np.cumsum(first, dtype=np.intp)
    force_index -= 1
    force_index *= 6
    force_index += component
    if lc.size:  # (the particles lc[0] … lc[-1] + 1 only are marked)
        mark = np.zeros(int(lc[-1]) - int(lc[0]) + 2, dtype=bool)
        mark[lc - lc[0]] = True
        mark[lc - lc[0] + 1] = True
        parts = np.nonzero(mark)[0] + lc[0]
    else:
        parts = np.zeros(0, dtype=np.intp)
    gdof = (3 * parts[:, None] + np.arange(3)).ravel()
    pos = np.searchsorted(parts, lc)
    consecutive = bool(lc.size and parts.size == lc.size + 1 and np.array_equal(pos, np.arange(lc.size)))
    row = row_s.astype(np.intp)
    row -= dm.r0
    idx3 = np.arange(3, dtype=pos.dtype)
    return LocalContacts(contacts=lc, row=row, target=target, weight=weight, force_index=force_index,
                         gathered=dm.storage_index(gdof),
                         alpha_index=None if consecutive else 3 * pos[:, None] + idx3,
                         beta_index=None if consecutive else 3 * (pos + 1)[:, None] + idx3,
                         nloc=dm.nloc, consecutive=consecutive, entries=entries)


def localize(cmap, dm) -> LocalContacts:
    """This rank's `LocalContacts` of the global `system.contactmap.ContactMap` ``cmap`` under
    the ownership of ``dm`` (the map's own arrays where the rank has all its entries): the
    oracle of `rank_contacts`."""
    row_s = dm.storage_index(cmap.row)
    own = dm.owned(row_s)
    if own.all():
        loc = np.arange(own.size, dtype=cmap.contact.dtype)
        return _assemble(dm, cmap.contact, cmap.component, cmap.row, cmap.weight, row_s, loc)
    loc = np.flatnonzero(own).astype(cmap.contact.dtype)
    return _assemble(dm, cmap.contact[loc], cmap.component[loc], cmap.row[loc], cmap.weight[loc], row_s[loc], loc)


def contact_interval(dm, layout):
    """(c_lo, c_hi), inclusive: the contacts whose force may reach a row this rank owns (module
    docstring), from its owned index ranges alone; None when none can."""
    ends = []
    a, b = dm.owned_range("P")
    if b > a:  # contacts i - 1 and i of the particles i with an owned dof
        ends += [a // 3 - 1, (b - 1) // 3]
    t0, t1 = _tilde_elements(layout)  # (only a ghost, in a B̃ element, sends forces to FE rows)
    for name in ("D", "Z") if t1 > t0 else ():
        a, b = dm.owned_range(name) if dm.sizes[name] else (0, 0)
        if b <= a:
            continue
        lo, hi = (a, b) if name == "D" else (int(dm.hat_dof(a)), int(dm.hat_dof(b - 1)) + 1)
        # the elements of FE dofs lo … hi - 1 (a corner dof is in the elements on both sides)
        e0 = max(lo // 4 - (1 if lo % 4 < 3 else 0), t0)
        e1 = min((hi - 1) // 4, t1 - 1)
        if e1 < e0:
            continue
        # the particles in [ξ_e0, ξ_e1+1] and one more at each end, and their two contacts
        pos = layout.positions  # (first centroid ≥ ξ_e0, first > ξ_e1+1: bisections)
        i0 = pos.first_particle_above(pos.node1(e0)) - 1
        i1 = pos.first_particle_above(pos.node1(e1 + 1), strict=True)
        ends += [i0 - 1, i1]
    if not ends:
        return None
    c_lo, c_hi = max(min(ends), 0), min(max(ends), dm.Np - 2)
    return (c_lo, c_hi) if c_hi >= c_lo else None


def _tilde_elements(layout):
    """[t0, t1): the B̃ elements (regions B̂, B̃, B̄ come in this order along x: one run,
    the node indices k_h … k_t − 1 of the layout's bounds)."""
    roles = layout.roles
    return (roles.kh, roles.kt) if roles.coupled else (0, 0)


def _ghost_interpolation(layout, p0: int, p1: int):
    """(rows, cols, vals): the ghost interpolation N_Q̂D̂, N_Q̂D (eqs. 74-77) of particles
    p0 … p1 - 1, i.e. the triplets of ``system.operators.interpolation_triplets(layout,
    roles=(GHOST,))`` whose particle is among them, in their order and with their numbers (each
    triplet is its particle's own: ξ = 2(x - x1)/h - 1 in the B̃ element holding the centroid)."""
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    if not layout.n_elements:
        return empty
    ghost = np.flatnonzero(layout.particle_role_in(p0, p1) == GHOST)
    pid = p0 + ghost
    t0, t1 = _tilde_elements(layout)
    if pid.size == 0 or t1 <= t0:
        return empty
    x = layout.xp_in(p0, p1)[ghost]
    e = np.clip(layout.element_of(x), t0, t1 - 1)
    x1, x2 = layout.positions.node(e), layout.positions.node(e + 1)
    xi = 2.0 * ((x - x1) / (x2 - x1)) - 1.0
    Nu, Nv = shape_u(xi), shape_v(xi)
    rows, cols, vals = [], [], []
    for c, dofs, kind, col in _INTERP:
        S = Nu if kind == "u" else Nv
        for d, k in zip(dofs, col):
            rows.append(3 * pid + c)
            cols.append(4 * e + d)
            vals.append(S[:, k])
    rows, cols, vals = np.concatenate(rows).astype(np.int64), np.concatenate(cols).astype(np.int64), np.concatenate(vals)
    keep = vals != 0.0
    return rows[keep], cols[keep], vals[keep]


def _targets(dm, layout, c_lo: int, c_hi: int):
    """(particle dof, logical row, coefficient) of every place the force on a dof of particles
    c_lo … c_hi + 1 goes, sorted by dof (stably: a ghost's free FE rows, then its Z rows), as
    `system.contactmap._targets` of the global map; None when no ghost is among them (then
    each free dof's force goes to its own row only)."""
    gr, gc, gv = _ghost_interpolation(layout, c_lo, c_hi + 2)
    if not gr.size:
        return None
    role = np.repeat(layout.particle_role_in(c_lo, c_hi + 2), 3)
    free = 3 * c_lo + np.flatnonzero((role == FREE_DE) | (role == FREE_HAT))
    fr = dm.fe_role_of(gc)
    m, z = fr == FE_FREE, fr == FE_PRESCRIBED
    tp = np.concatenate([free, gr[m], gr[z]])
    tr = np.concatenate([free, dm.fe_index(gc[m]), dm.z_index_of_fe(gc[z])])
    tw = np.concatenate([np.ones(free.size), gv[m], -gv[z]])
    order = np.argsort(tp, kind="stable")
    return tp[order], tr[order], tw[order]


def _entries(dm, layout, qhat, c_lo: int, c_hi: int):
    """(contact, component, logical target row, weight) of every entry of contacts c_lo … c_hi,
    in the global map's order (`system.contactmap.build_contact_map`: by contact, component,
    then target) and with its numbers (the same products, or none where it has none)."""
    idt = np.int32 if dm.n < np.iinfo(np.int32).max else np.int64
    p0, nlc = 3 * c_lo, c_hi - c_lo + 1  # the dofs of particles c_lo … c_hi + 1 from p0
    pc = (3 * np.arange(nlc, dtype=idt)[:, None] + np.arange(6, dtype=idt)).ravel()  # dof 3c + k of (c, k), - p0
    w = np.ones((nlc, 3))  # `Layout.contact_weights` of these contacts
    w[layout.contact_region_in(c_lo, c_hi + 1) != R_DE] = 1.0 - np.asarray(qhat, dtype=float)[None, :]
    t = _targets(dm, layout, c_lo, c_hi)
    if t is None:  # no ghosts: a free particle dof's force goes to its own row
        role = layout.particle_role_in(c_lo, c_hi + 2)
        rep = np.flatnonzero(np.repeat((role == FREE_DE) | (role == FREE_HAT), 3)[pc])
        contact, component = np.divmod(rep, 6)
        return ((contact + c_lo).astype(idt), component.astype(np.int8), (pc[rep] + p0).astype(idt),
                w[contact, component % 3])
    tp, tr, tw = t
    counts = np.bincount(tp - p0, minlength=3 * (nlc + 1))
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    nt = counts[pc]
    rep = np.repeat(np.arange(pc.size), nt)  # the (contact, component) of each entry
    tidx = starts[pc[rep]] + np.arange(rep.size) - np.repeat(np.cumsum(nt) - nt, nt)
    contact, component = np.divmod(rep, 6)
    weight = tw[tidx] * w[contact, component % 3]
    return (contact + c_lo).astype(idt), component.astype(np.int8), tr[tidx].astype(idt), weight


def rank_contacts(dm, layout, Nc: int, qhat) -> LocalContacts:
    """This rank's `LocalContacts` of the ``Nc`` contacts of ``layout`` with the coupling
    weights ``qhat`` (module docstring): the entries `localize` keeps of the global map, built
    from the rank's contact interval only."""
    iv = contact_interval(dm, layout) if Nc else None
    if iv is None:
        idt = np.int32 if dm.n < np.iinfo(np.int32).max else np.int64
        e = np.zeros(0, idt)
        return _assemble(dm, e, np.zeros(0, np.int8), e, np.zeros(0), np.zeros(0, np.int64))
    contact, component, target, weight = _entries(dm, layout, qhat, *iv)
    row_s = dm.storage_index(target)
    own = dm.owned(row_s)
    if own.all():  # (one rank: every entry, no copies)
        return _assemble(dm, contact, component, target, weight, row_s)
    return _assemble(dm, contact[own], component[own], target[own], weight[own], row_s[own])
