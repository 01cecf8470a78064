"""Where every contact force goes: the nonlinear rows F_w^DE(P) of the augmented system.

Contact ε (0 ≤ ε < Nc) joins sphere α = ε and sphere β = ε + 1; its force vector
f_ε = (f_x^α, f_y^α, f_ω^α, f_x^β, f_y^β, f_ω^β) (eq. 62, `model.contact.HertzMindlin.forces`)
acts on the six particle dofs ``ContactMap.dofs[ε]``.  Weighted by the contact's energy
weight w (1 in B^DE, 1 - q̂_c in B̂ and B̃; eqs. 114-115), it lands in these rows of x = [P, Ď, Z]:

    free particle dof q         + w f            (F_w^DE,Q of R^Q, eq. 122 / 125)
    ghost particle dof q̂        + w N f  on each free FE dof D it interpolates   (N_Q̂Dᵀ F_w^DE,Q̂, eq. 126)
                                - w N f  on the Z row of each D̂ dof               (-N_Q̂D̂ᵀ F_w^DE,Q̂, Z rows)
    fixed particle dof          nowhere (its row is k_s P)

`ContactMap` lists these contributions as *entries* (one per contact component and target
row) for every contact: the serial oracle (`global_contact_map`); a rank builds only its share,
the entries whose target rows it owns with the particle values it reads
(`system.localcontacts.LocalContacts`, `rank_contacts`), never the whole map.  Residual rows: ``bincount(row, weight·f.ravel()[force_index])``;
Jacobian rows: weight × the tangent entries of that force component (`ContactJacobian`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpdem_petsc.model.contact import TANGENT_COL, TANGENT_ROW
from mpdem_petsc.model.regions import FE_FREE, FE_PRESCRIBED
from mpdem_petsc.system.localcontacts import LocalContacts

__all__ = ["Kinematics", "contact_kinematics", "ContactMap", "build_contact_map", "global_contact_map",
           "ContactJacobian"]


#: up to this many missing direct entries are counted one by one (else a binary search)
_FEW_MISSING = 16
#: contacts per block of the Jacobian's refill (their 28 entries stay in cache: ~1 MB)
_BLOCK = 4096


def _chunks(n: int, size: int = 1 << 16):
    for a in range(0, n, size):
        yield a, min(a + size, n)


#: the rows of the (28, nl) tangent entries of each force component (TANGENT_ROW is sorted)
_SPANS = [(int(np.searchsorted(TANGENT_ROW, c)), int(np.searchsorted(TANGENT_ROW, c, side="right")))
          for c in range(6)]


@dataclass
class Kinematics:
    """Relative kinematics of contacts (eqs. 60-61): normal overlap δn, tangential
    displacement δt, rotation sum ω^α+ω^β and difference ω^α-ω^β."""

    dn: np.ndarray
    dt: np.ndarray
    wsum: np.ndarray
    wdiff: np.ndarray


def contact_kinematics(law, P) -> Kinematics:
    """Kinematics of every contact from the (Np, 3) particle states P (serial, absolute)."""
    return Kinematics(*law.kinematics(P[:-1], P[1:]))


@dataclass(frozen=True)
class ContactMap:
    """Every contribution of a contact force to the residual, in logical numbering.

    Entry t adds ``weight[t] * f[contact[t], component[t]]`` to row ``row[t]`` of x = [P, Ď, Z];
    entries are sorted by contact, then component, then target (``force_index`` increasing).
    """

    #: (Nc, 6) the logical particle dofs of α's then β's (q_x, q_y, ω): the columns of a
    #: contact's tangent, and the dofs its force acts on
    dofs: np.ndarray
    #: (T,) the contact of each entry (non-decreasing)
    contact: np.ndarray
    #: (T,) which of the six components of f_ε (0-2 on α, 3-5 on β)
    component: np.ndarray
    #: (T,) the logical row the entry adds to (a free particle dof, a free FE dof or a Z row)
    row: np.ndarray
    #: (T,) energy weight of the contact (eqs. 114-115) × the target coefficient (1, ±N)
    weight: np.ndarray

    @property
    def Nc(self) -> int:
        return self.dofs.shape[0]

    @property
    def force_index(self) -> np.ndarray:
        """(T,) index of each entry's force component in ``f.ravel()`` for f of shape (Nc, 6)."""
        return 6 * self.contact + self.component

    @property
    def column_dofs(self) -> np.ndarray:
        """(T, 6) logical particle dofs of the tangent row of every entry."""
        return self.dofs[self.contact]


def _targets(dm, G, span=None):
    """(particle dof, logical row, coefficient) of every place a particle dof's force goes
    (module docstring); G: the ghost interpolation triplets N_Q̂D̂, N_Q̂D; ``span`` (a, b): the
    free dofs in it only (G then of its particles: the same entries, in the same order)."""
    free = dm.free_particle_dofs(span)
    tp, tr, tw = [free], [free], [np.ones(free.size)]
    if dm.Ne and G.rows.size:
        role = dm.fe_role_of(G.cols)
        m = role == FE_FREE
        tp.append(G.rows[m])
        tr.append(dm.fe_index(G.cols[m]))
        tw.append(G.vals[m])
        m = role == FE_PRESCRIBED
        tp.append(G.rows[m])
        tr.append(dm.z_index_of_fe(G.cols[m]))
        tw.append(-G.vals[m])
    tp, tr, tw = np.concatenate(tp), np.concatenate(tr), np.concatenate(tw)
    order = np.argsort(tp, kind="stable")
    return tp[order], tr[order], tw[order]


def build_contact_map(dm, Nc: int, contact_weights, G) -> ContactMap:
    """The `ContactMap` of ``Nc`` contacts with (Nc, 3) energy weights ``contact_weights``
    (`Layout.contact_weights`) and the ghost interpolation G."""
    idt = np.int32 if dm.n < np.iinfo(np.int32).max else np.int64
    if not Nc:
        e = np.zeros(0, idt)
        return ContactMap(np.zeros((0, 6), idt), e, np.zeros(0, np.int8), e, np.zeros(0))
    c = np.arange(Nc, dtype=idt)
    dofs = np.concatenate([3 * c[:, None] + np.arange(3, dtype=idt), 3 * (c[:, None] + 1) + np.arange(3, dtype=idt)],
                          axis=1)
    if not (dm.Ne and G.rows.size):  # no ghosts: a free particle dof's force goes to its own row
        free = np.zeros(dm.nP, dtype=bool)
        free[dm.free_particle_dofs()] = True
        pc = dofs.ravel()
        rep = np.flatnonzero(free[pc])
        contact, component = np.divmod(rep, 6)
        weight = contact_weights[contact, component % 3]
        return ContactMap(dofs, contact.astype(idt), component.astype(np.int8), pc[rep].astype(idt), weight)
    tp, tr, tw = _targets(dm, G)
    counts = np.bincount(tp, minlength=dm.nP)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    pc = dofs.ravel()
    nt = counts[pc]  # targets of every (contact, component)
    rep = np.repeat(np.arange(pc.size), nt)  # its force index, once per target
    within = np.arange(rep.size) - np.repeat(np.cumsum(nt) - nt, nt)
    tidx = starts[pc[rep]] + within
    contact, component = np.divmod(rep, 6)
    weight = tw[tidx] * contact_weights[contact, component % 3]
    return ContactMap(dofs, contact.astype(idt), component.astype(np.int8), tr[tidx].astype(idt), weight)


def global_contact_map(pb) -> ContactMap:
    """The whole `ContactMap` of a `system.problem.CoupledProblem` (global length, built anew on
    each call and not kept): the serial oracle of `system.localcontacts.rank_contacts`, and the
    replicated axial problem's (`system.admissible`) and the extended-precision reference's
    (`system.reference`, serial) entries."""
    weights = pb.layout.contact_weights(pb.qhat) if pb.Nc else np.zeros((0, 3))
    return build_contact_map(pb.dofmap, pb.Nc, weights, pb.G_ghost)


class _DirectBlock:
    """The direct contact contributions as a lazy block of `la.aij.csr_pattern`: entry k of
    contact c, k-major (the (28, nl) order of the tangent entries), those with a row only."""

    def __init__(self, d_row, colP, size):
        self.d_row, self.colP, self.size = d_row, colP, int(size)

    def band(self):
        """(min, max) of col - row over the contributions (per tangent entry, its two dofs)."""
        lo, hi = None, None
        for k in range(28):
            r, c = self.d_row[TANGENT_ROW[k]], self.colP[TANGENT_COL[k]]
            ok = r >= 0
            if ok.any():
                d = c[ok] - r[ok]
                lo = int(d.min()) if lo is None else min(lo, int(d.min()))
                hi = int(d.max()) if hi is None else max(hi, int(d.max()))
        return lo, hi

    def chunks(self, size):
        """(rows, cols) of the contributions, in order, at most ``size`` at a time."""
        nl = self.d_row.shape[1]
        for k in range(28):
            r, c = self.d_row[TANGENT_ROW[k]], self.colP[TANGENT_COL[k]]
            for a in range(0, nl, size):
                rr, cc = r[a : a + size], c[a : a + size]
                ok = rr >= 0
                yield (rr, cc) if ok.all() else (rr[ok], cc[ok])


def _value_sources(order, missing, nd: int, nl: int) -> np.ndarray:
    """Where each contribution (numbered in its order; the first `nd` direct, then the ghost
    values) reads its value: direct ones in the (28, nl) entries, skipping the `missing` entry
    numbers; ghost values after the 28 nl entries."""
    src = order.copy()
    if missing.size or nd < src.size:
        # the j-th direct contribution is entry j + #missing before it; the ghost values
        # follow the 28 nl entries
        m = missing - np.arange(missing.size)
        for a, b in _chunks(src.size):
            s = src[a:b]
            d = s < nd
            if m.size > _FEW_MISSING:
                s[d] += np.searchsorted(m, s[d], side="right").astype(s.dtype)
            elif m.size:  # a few (a fixed end, a rank boundary): one pass each
                sd = s[d]
                inc = np.zeros_like(sd)
                for mi in m:
                    inc += sd >= mi
                s[d] = sd + inc
            s[~d] += 28 * nl - nd
    return src


class ContactJacobian:
    """Where this rank's contact tangents go in the Jacobian: its contact rows, as
    contributions to a CSR pattern (`la.aij.csr_pattern`) and, once the pattern is made,
    which value goes to which slot of its value array (`fill`).

    Tangent entries are the 28 that are not identically zero (`model.contact.TANGENT_ROW`,
    `TANGENT_COL`), stored (28, nl) for the nl local contacts.  A *direct* entry of the map
    (its force component lands on the particle dof itself: a free particle, coefficient 1)
    adds ``w · k[e, c]`` to (its row, dof column e); there is at most one per (contact,
    component), so these are the (28, nl) entries times the (6, nl) direct weights in place.
    The others (a ghost's force carried to FE and Z rows with ±N) are listed one by one with
    their weight.  `fill` works a block of contacts at a time (their entries stay in cache)
    and puts the values in slot order: each contact slot is assigned its value, or the sum of
    the two values of a slot two contacts share (a particle's own 3×3 block), gathered from the
    block's entries and scattered into increasing slots; nothing is zeroed first and nothing
    is scattered at random."""

    def __init__(self, local: LocalContacts, dm):
        nl = local.contacts.size
        self.nl = nl
        lc, comp = np.divmod(local.force_index, 6)
        direct = local.target < dm.nP
        idt = np.int32 if dm.n < np.iinfo(np.int32).max else np.int64
        d_row = np.full((6, nl), -1, dtype=idt)
        d_row[comp[direct], lc[direct]] = local.row[direct]
        #: (6, nl) weight of the direct entry of each (component, contact); 0 where none
        self.weight = np.zeros((6, nl))
        self.weight[comp[direct], lc[direct]] = local.weight[direct]
        # the six particle dofs 3c … 3c + 5 of contact c (α's then β's): the tangent's columns
        colP = np.ascontiguousarray(dm.storage_index(3 * local.contacts[:, None] + np.arange(6)).T, dtype=idt)
        # the (k, contact) without a direct entry (a fixed or ghost particle's components,
        # another rank's rows), flat in the (28, nl) entries: few, so kept as a list
        missing = [np.flatnonzero(d_row[c] < 0) for c in range(6)]
        self._missing = np.sort(np.concatenate([k * nl + missing[TANGENT_ROW[k]] for k in range(28)]))
        self._d_row, self._colP = d_row, colP  # (until `contributions` has generated them)
        # the residual's direct part: per component, the rows (and the contacts that have one)
        self._res_direct = [(d_row[c], None) if not missing[c].size else
                            (d_row[c][d_row[c] >= 0], np.flatnonzero(d_row[c] >= 0).astype(idt)) for c in range(6)]
        # the other entries, one tangent row each: entry t × its component's 2 or 6 columns
        g = np.flatnonzero(~direct)
        gr, gc, gs, gw = [], [], [], []
        for c in range(6):
            t = g[comp[g] == c]
            ks = np.flatnonzero(TANGENT_ROW == c)
            gr.append(np.repeat(local.row[t], ks.size))
            gc.append(colP[TANGENT_COL[ks][None, :], lc[t][:, None]].ravel())
            gs.append((ks[None, :] * nl + lc[t][:, None]).ravel())
            gw.append(np.repeat(local.weight[t], ks.size))
        self._grows, self._gcols = np.concatenate(gr), np.concatenate(gc)
        #: the ghost values: weight × unweighted entry ``gsrc`` of the (28, nl) entries
        self.gsrc, self.gweight = np.concatenate(gs), np.concatenate(gw)
        self.n_direct = 28 * nl - self._missing.size
        # the residual's other part: entry t adds weight · f[comp, contact] to its row
        self._res_ghost = (local.row[g], local.weight[g], comp[g] * nl + lc[g]) if g.size else None
        self.nloc = local.nloc

    def residual(self, law, kin) -> np.ndarray:
        """The owned rows' contact part Σ weight·f at contact kinematics kin (the same sums as
        `LocalContacts.residual`, in the same order: a row's contributions are added
        together, then returned), forces as (6, nl) rows."""
        f = law.force_rows(kin.dn, kin.dt, kin.wsum, kin.wdiff)
        out = np.zeros(self.nloc)
        for c, (rows, has) in enumerate(self._res_direct):
            if has is None:
                out[rows] += self.weight[c] * f[c]
            elif rows.size:
                out[rows] += self.weight[c, has] * f[c, has]
        if self._res_ghost is not None:
            rows, w, fi = self._res_ghost
            out += np.bincount(rows, w * f.ravel()[fi], minlength=self.nloc)
        return out

    def contributions(self):
        """The blocks of the contact rows for `la.aij.csr_pattern` (local storage rows,
        storage columns): the direct entries, generated chunk by chunk (`_DirectBlock`),
        then the others (handed over: asked once)."""
        out = [_DirectBlock(self._d_row, self._colP, self.n_direct), (self._grows, self._gcols)]
        del self._d_row, self._colP, self._grows, self._gcols
        return out

    def bind(self, order, ss):
        """The contributions (`contributions`, numbered in their order) sorted by slot, and
        their slots (`la.aij.Pattern.order`, `order_slot`)."""
        src = _value_sources(order, self._missing, self.n_direct, self.nl)
        del self._missing
        # runs of equal slots (ss is sorted): one, two or more values
        first = np.empty(ss.size, dtype=bool)
        first[:1] = True
        np.not_equal(ss[1:], ss[:-1], out=first[1:])
        nxt = np.zeros(ss.size, dtype=bool)  # a run's second value
        nxt[1:] = first[:-1] & ~first[1:]
        last = np.empty(ss.size, dtype=bool)  # a run's last value
        last[-1:] = True
        last[:-1] = first[1:]
        single = first & last
        slot1, src1 = ss[single], src[single]
        del single
        pair = np.roll(nxt, -1)  # the first of a run of two or more
        slot2, src2a, src2b = ss[pair], src[pair], src[nxt]
        more = ~(first | nxt)  # any further values (a ghost's FE row gathers many)
        slot3, src3 = ss[more], src[more]
        del first, nxt, last, pair, more, ss, src
        nl, NE, B = self.nl, 28 * self.nl, _BLOCK
        self.block = B
        # direct values by blocks of B particle rows: a direct value of entry k of contact c
        # is in the row of particle c (α: k < 14) or c + 1 (β), so block b (particles bB …
        # (b+1)B - 1, in increasing slots) reads the entries of contacts bB - 1 … (b+1)B - 1
        # only (its window, column c - bB + 1), which stay in cache
        nb = (nl + B) // B

        def blocked(src):
            k, c = np.divmod(src, nl)
            blk = (c + (k >= 14)) // B
            col = c - blk * B + 1
            ok = (src < NE) & (col >= 0) & (col <= B)
            return blk, k * (B + 1) + col, ok

        blk1, loc1, d1 = blocked(src1)
        blk2, loc2a, d2 = blocked(src2a)
        blk2b, loc2b, d2b = blocked(src2b)
        d2 &= d2b & (blk2b == blk2)
        del blk2b, d2b
        #: per block: the slots with one value and with two (a particle's own 3×3 block, from
        #: its two contacts), and where those values are in the block's entries
        self.slot1, self.src1 = slot1[d1], loc1[d1].astype(slot1.dtype)
        self.slot2 = slot2[d2]
        self.src2a, self.src2b = loc2a[d2].astype(slot1.dtype), loc2b[d2].astype(slot1.dtype)
        blk1, blk2 = blk1[d1], blk2[d2]
        del loc1, loc2a, loc2b
        # blocks are non-decreasing in slot order when the particles are in storage order
        # (they are, `system.dofmap.spatial_order`); otherwise sorted here, slots staying in order
        if np.any(np.diff(blk1) < 0):
            o = np.argsort(blk1, kind="stable")
            self.slot1, self.src1, blk1 = self.slot1[o], self.src1[o], blk1[o]
        if np.any(np.diff(blk2) < 0):
            o = np.argsort(blk2, kind="stable")
            self.slot2, self.src2a, self.src2b, blk2 = self.slot2[o], self.src2a[o], self.src2b[o], blk2[o]
        self.bound1 = np.searchsorted(blk1, np.arange(nb + 1))
        self.bound2 = np.searchsorted(blk2, np.arange(nb + 1))
        del blk1, blk2
        # the rest (ghost values; anything unusual): from the global value list of `_values`
        rest = [(slot1[~d1], src1[~d1], None), (slot2[~d2], src2a[~d2], src2b[~d2]), (slot3, src3, "add")]
        self.rest = [(s_, a_, b_) for s_, a_, b_ in rest if s_.size]
        self._all_entries = any(np.any(a_ < NE) or (isinstance(b_, np.ndarray) and np.any(b_ < NE))
                                for _, a_, b_ in self.rest)

    def bind_slots(self, kept) -> bool:
        """As `bind`, from the slots of the contributions in contribution order (`la.band`):
        the direct ones laid out by blocks by construction (`_direct_layout`), the ghost ones
        kept as the rest.  False (nothing changed) when the direct slots are not the serial
        chain's (then `bind` is the way)."""
        lay = _direct_layout(kept[: self.n_direct], self._missing, self.nl)
        if lay is None:
            return False
        del self._missing
        self.block = _BLOCK
        self.slot1, self.src1, self.bound1, self.slot2, self.src2a, self.src2b, self.bound2 = lay
        g = kept[self.n_direct :]
        self.rest, self._all_entries = [], False
        if g.size:
            # a ghost's FE and Z rows gather many values: the first of each slot assigned, the
            # others added in contribution order (the sums of `bind`'s runs)
            _, first = np.unique(g, return_index=True)
            other = np.ones(g.size, dtype=bool)
            other[first] = False
            src = 28 * self.nl + np.arange(g.size)
            self.rest.append((g[first], src[first], None))
            if other.any():
                self.rest.append((g[other], src[other], "add"))
        return True

    def _values(self, law, kin) -> np.ndarray:
        """The values the `rest` reads: the (28, nl) weighted entries (only when some of the
        rest is direct) then the ghost values (weight × unweighted entry)."""
        nl = self.nl
        if self._all_entries:
            v = np.empty(28 * nl + self.gsrc.size)
            k = law.tangent_entries(kin.dn, kin.dt, out=v[: 28 * nl].reshape(28, nl))
            if self.gsrc.size:
                np.multiply(self.gweight, v[self.gsrc], out=v[28 * nl :])
            for c, (a, b) in enumerate(_SPANS):
                k[a:b] *= self.weight[c]
            return v
        # only ghost values: the entries of the ghosts' contacts (offset by the 28 nl entries)
        cg, inv = np.unique(self.gsrc % nl, return_inverse=True)
        kg = law.tangent_entries(kin.dn[cg], kin.dt[cg])
        return self.gweight * kg[self.gsrc // nl, inv]

    def fill(self, out: np.ndarray, law, kin):
        """Every contact slot of the value array ``out`` at contact kinematics kin, a block of
        contacts at a time: its tangent entries (`model.contact.HertzMindlin.tangent_entries`) times
        the direct weights, gathered into increasing slots."""
        nl, B = self.nl, self.block
        kb = np.empty((28, B + 1))
        flat = kb.ravel()
        for b in range(len(self.bound1) - 1):
            w0, c1 = max(b * B - 1, 0), min((b + 1) * B, nl)
            j0 = w0 - (b * B - 1)  # block 0 has no contact before it: column 0 unused
            k = law.tangent_entries(kin.dn[w0:c1], kin.dt[w0:c1], out=kb[:, j0 : j0 + c1 - w0])
            for c, (a, e) in enumerate(_SPANS):
                k[a:e] *= self.weight[c, w0:c1]
            i, j = self.bound1[b], self.bound1[b + 1]
            out[self.slot1[i:j]] = flat[self.src1[i:j]]
            i, j = self.bound2[b], self.bound2[b + 1]
            if j > i:
                out[self.slot2[i:j]] = flat[self.src2a[i:j]] + flat[self.src2b[i:j]]
        if self.rest:
            v = self._values(law, kin)
            off = 0 if self._all_entries else 28 * nl
            for s_, a_, b_ in self.rest:
                if b_ is None:
                    out[s_] = v[a_ - off]
                elif isinstance(b_, str):
                    np.add.at(out, s_, v[a_ - off])
                else:
                    out[s_] = v[a_ - off] + v[b_ - off]

    def slots(self) -> np.ndarray:
        """Every contact slot (each once)."""
        return np.concatenate([self.slot1, self.slot2] + [s_ for s_, _, b_ in self.rest if not isinstance(b_, str)])


#: the own-block tangent entries of sphere α (row and column α's) and their β twins (row
#: and column β's): entry _PAIR_A[i] of contact c and _PAIR_B[i] of contact c - 1 are the
#: same slot (particle c's own 3×3 block, from its two contacts)
_PAIR_A = np.flatnonzero((TANGENT_ROW < 3) & (TANGENT_COL < 3))
_PAIR_B = np.array([int(np.flatnonzero((TANGENT_ROW == TANGENT_ROW[k] + 3) & (TANGENT_COL == TANGENT_COL[k] + 3))[0])
                    for k in _PAIR_A])


def _direct_layout(ds, missing, nl: int):
    """`ContactJacobian.fill`'s blocks from the direct contributions' slots ``ds`` (their
    order: the (28, nl) entries, k-major, without ``missing``): (slot1, src1, bound1, slot2,
    src2a, src2b, bound2).  Block b holds the rows of particles bB … bB + B - 1; a value of
    entry k of contact c sits in column c - bB + 1 of the block's (28, B + 1) window and
    belongs to the block of its row's particle, c (α, k < 14) or c + 1 (β).  Every layout is
    written from that, block-major, k-major in a block: no sort.  None when the slots are not
    the chain's (a pair of twins in different slots, a twin missing)."""
    B = _BLOCK
    sdt = ds.dtype
    S = np.full(28 * nl, -1, dtype=sdt)
    have = np.ones(28 * nl, dtype=bool)
    have[missing] = False
    S[have] = ds
    S = S.reshape(28, nl)
    del have
    a, b = S[_PAIR_A, 1:], S[_PAIR_B, :-1]  # twins: contact c (α) and c - 1 (β)
    if not np.array_equal(a, b):
        return None
    nb = (nl + B) // B
    # G[b, k, j]: the slot of value j of entry k in block b (contact bB + j, or bB + j - 1
    # for β), from S shifted by one column and cut into blocks: views, no index arrays
    pad = np.full((28, nb * B + 1), -1, dtype=sdt)
    pad[:, 1 : nl + 1] = S
    del S
    beta = np.arange(28) >= 14
    G = np.where(beta[:, None, None], pad[:, : nb * B].reshape(28, nb, B),
                 pad[:, 1 : nb * B + 1].reshape(28, nb, B)).transpose(1, 0, 2)
    del pad
    kk = np.arange(28)[None, :, None]
    c = (np.arange(nb) * B)[:, None, None] + np.arange(B)[None, None, :] - beta[None, :, None]
    is_a = np.isin(kk, _PAIR_A)
    twin_a = is_a & (c >= 1)  # paired with its β twin of contact c - 1
    twin_b = np.isin(kk, _PAIR_B) & (c <= nl - 2)  # the β twin (read with the α one)
    del c
    have = G >= 0
    single = have & ~twin_a & ~twin_b
    pair = have & twin_a
    del have, twin_a, twin_b
    src = np.broadcast_to((kk * (B + 1) + np.arange(B)[None, None, :] + 1 - beta[None, :, None]), G.shape)
    kb = np.zeros(28, dtype=np.int64)
    kb[_PAIR_A] = _PAIR_B
    srcb = np.broadcast_to(kb[None, :, None] * (B + 1) + np.arange(B)[None, None, :], G.shape)
    slot1, src1 = G[single], src[single].astype(sdt)
    slot2, src2a, src2b = G[pair], src[pair].astype(sdt), srcb[pair].astype(sdt)
    bound1 = np.concatenate([[0], np.cumsum(np.count_nonzero(single.reshape(nb, -1), axis=1))])
    bound2 = np.concatenate([[0], np.cumsum(np.count_nonzero(pair.reshape(nb, -1), axis=1))])
    return slot1, src1, bound1, slot2, src2a, src2b, bound2
