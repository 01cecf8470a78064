"""The layout's checks and q̃ per range (docs/design/per-rank.md §6 step 3): what
`model.regions.Layout` refuses, computed over one rank's share of the particles and elements
from its scalars, and combined over the ranks by one collective of a few scalars per rank
(`combine`), with the messages of the serial check.

The checks, in the order the first failing one is reported (as the serial code always did):
a particle in the pure continuum B̄; centroids not increasing; no free particle in B̂; a q̃
outside [0, 1] (eq. 119's q̃_e = (h_e A^e − V_e)/(h_e A^e), §2.4.4); a B̂ element with fewer
free centroids than unknown v dofs (M_D̂D̂ = NᵀN singular, eqs. 123-124).

q̃ of an element range from its few spheres (those whose slab volume is nonzero, found by
bisection over the centroids) equals the global formula's to the bit: the global code sums
a (Np × n_B̃) array over its particles, zeros included, which numpy does row by row
(sequentially) when n_B̃ ≥ 2, and by its pairwise summation along the one column when
n_B̃ = 1; a zero term is exact in either, so the sequential sum of the few (a cumsum) is the
same number for n_B̃ ≥ 2, and `_pairwise` reproduces numpy's pairwise sum of the virtual
Np-long column (blocks of 8 accumulators up to 128 terms, halves at multiples of 8 above)
from the few nonzero terms at their global indices for n_B̃ = 1.  Tested bit-equal
(tests/model/test_layout_ranges.py).
"""

from __future__ import annotations

import numpy as np

from mpdem_petsc.errors import LayoutError
from mpdem_petsc.model.positions import FE_CLAMPED, FREE_HAT, sphere_volume_in_slab

__all__ = ["share", "qtilde_terms", "local_report", "combine"]


def share(n: int, rank: int, size: int) -> tuple[int, int]:
    """The even split [n·r/size, n·(r + 1)/size) of n entities (which rank checks what)."""
    return n * rank // size, n * (rank + 1) // size


def _pairwise(vals, idx, off: int, n: int) -> float:
    """numpy's pairwise sum (`pairwise_sum_DOUBLE`) of a virtual array of length n starting at
    global index ``off``, zero except at the sorted indices ``idx`` (values ``vals``)."""
    lo, hi = np.searchsorted(idx, [off, off + n])
    if lo == hi:
        return 0.0
    if n < 8:
        r = 0.0
        for v in vals[lo:hi]:
            r += v
        return r
    if n <= 128:
        acc, m = [0.0] * 8, n - n % 8
        for j in range(lo, hi):
            if idx[j] - off < m:
                acc[(idx[j] - off) % 8] += vals[j]
        res = ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]))
        for j in range(lo, hi):
            if idx[j] - off >= m:
                res += vals[j]
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return _pairwise(vals, idx, off, n2) + _pairwise(vals, idx, off + n2, n - n2)


def qtilde_terms(layout, e0: int, e1: int):
    """(q̃, V, a, b, hA) of the B̃ elements among e0 … e1 − 1 (their indices first): V the
    particle volume inside [a, b], hA = h π r_fe² the rod's (module docstring: equal to the
    global formula to the bit)."""
    roles, pos = layout.roles, layout.positions
    e = np.arange(max(e0, roles.kh), min(e1, roles.kt)) if roles.coupled else np.arange(0)
    if not e.size:
        z = np.zeros(0)
        return e, z, z, z, z, z
    a, b = pos.node(e), pos.node(e + 1)
    R, Np = float(layout.radius), layout.n_particles
    if pos.xp is None:  # increasing centroids by formula: the spheres reaching into [a_0, b_last]
        i0 = max(pos.first_particle_above(float(a[0]) - R) - 1, 0)
        i1 = min(pos.first_particle_above(float(b[-1]) + R, strict=True) + 1, Np)
    else:
        i0, i1 = 0, Np
    x = pos.particle(np.arange(i0, i1))
    part = sphere_volume_in_slab(x[:, None], R, a[None, :], b[None, :])
    if roles.kt - roles.kh == 1:  # the global sum is numpy's pairwise sum over Np rows
        nz = np.flatnonzero(part[:, 0])
        vol = np.array([0.0 + _pairwise(part[nz, 0], i0 + nz, 0, Np)])
    else:
        vol = np.cumsum(part, axis=0)[-1] if part.shape[0] else np.zeros(e.size)
    r_fe = float(layout.radius if layout.fe_radius is None else layout.fe_radius)
    hA = (b - a) * np.pi * r_fe**2
    qt = (hA - vol) / hA
    qt[np.abs(qt) <= 1e-12] = 0.0  # spheres that fill the rod's volume exactly (round-off)
    return e, qt, vol, a, b, hA


def _rank_deficient(layout, e0: int, e1: int):
    """(e, count, need) of the first B̂ element among e0 … e1 − 1 with fewer distinct free
    centroids than unknown v dofs, or None: each B̂ element needs 3 (fewer next to a clamped
    node), a centroid on a node serving both elements."""
    roles, pos = layout.roles, layout.positions
    Ne, e1 = layout.n_elements, min(e1, roles.kh)
    if not roles.coupled or e1 <= e0:
        return None
    tol = 1e-9 * max(1.0, abs(roles.xL))
    klo, khi = max(e0 - 1, 0), min(e1 + 1, Ne)
    xs = pos.node(np.arange(klo, khi + 1))
    if pos.xp is None:
        i0 = pos.first_particle_above(float(xs[e0 - klo]) - 2 * tol)
        i1 = pos.first_particle_above(float(xs[e1 - klo]) + 2 * tol, strict=True)
    else:
        i0, i1 = 0, layout.n_particles
    i = np.arange(i0, i1)
    free = pos.particle(i[roles.particle(i) == FREE_HAT])
    e = np.clip(klo + np.searchsorted(xs, free, side="right") - 1, 0, Ne - 1)
    count = np.zeros(e1 - e0, dtype=np.int64)
    on_left = (np.abs(free - xs[np.clip(e - klo, 0, xs.size - 1)]) <= tol) & (e > 0)
    on_right = (np.abs(free - xs[np.clip(e + 1 - klo, 0, xs.size - 1)]) <= tol) & (e < Ne - 1)
    for el in (e, e[on_left] - 1, e[on_right] + 1):  # a centroid on a node serves both elements
        el = el[(el >= e0) & (el < e1)]
        count += np.bincount(el - e0, minlength=e1 - e0)
    k = np.arange(e0, e1 + 1)
    clamped = roles.node(k) == FE_CLAMPED
    need = 3 - clamped[:-1].astype(int) - clamped[1:].astype(int)
    bad = np.flatnonzero(count < need)
    return None if not bad.size else (e0 + int(bad[0]), int(count[bad[0]]), int(need[bad[0]]))


def local_report(layout, rank: int = 0, size: int = 1) -> dict:
    """What rank ``rank`` of ``size`` finds on its share (`share`) of the particles and
    elements: a few scalars per check (module docstring)."""
    roles, pos = layout.roles, layout.positions
    out = dict(beyond=None, unordered=False, free_hat=False, qt=None, rmin2=-np.inf, deficient=None)
    if not roles.coupled:
        return out
    i0, i1 = share(layout.n_particles, rank, size)
    tol = roles.tol
    lo = max(i0 - 1, 0)
    x = pos.particle(np.arange(lo, i1))
    beyond = np.flatnonzero(x[i0 - lo :] > roles.tilde_end + tol)
    out["beyond"] = i0 + int(beyond[0]) if beyond.size else None
    out["unordered"] = bool(np.any(np.diff(x) <= 0))
    out["free_hat"] = bool(np.any(roles.particle(np.arange(i0, i1)) == FREE_HAT))
    e0, e1 = share(layout.n_elements, rank, size)
    e, qt, vol, a, b, hA = qtilde_terms(layout, e0, e1)
    if e.size:
        out["rmin2"] = float(np.max(vol / (np.pi * (b - a))))
        bad = np.flatnonzero((qt < 0.0) | (qt > 1.0))
        if bad.size:
            k = int(bad[np.argmin(qt[bad])])
            out["qt"] = (float(qt[k]), int(e[k]), float(a[k]), float(b[k]), float(vol[k]), float(hA[k]))
    out["deficient"] = _rank_deficient(layout, e0, e1)
    return out


def combine(layout, reports: list) -> None:
    """Raise the first failing check of the ranks' ``reports`` (rank order does not matter)
    with the serial check's message; return when every check passes."""
    roles = layout.roles
    beyond = [r["beyond"] for r in reports if r["beyond"] is not None]
    if beyond:
        i = min(beyond)
        raise LayoutError(
            f"particle {i + 1} at x = {layout.positions.particle1(i):g} m lies in the pure continuum B-bar "
            f"(x > tilde_end = {roles.tilde_end:g} m): ghosts must lie inside the mesh overlap"
        )
    if any(r["unordered"] for r in reports):
        raise LayoutError("particle centroids must increase along x")
    if roles.coupled and not any(r["free_hat"] for r in reports):
        raise LayoutError(
            f"no free particle lies in the full overlap B-hat [{roles.x0:g}, {roles.hat_end:g}] m: "
            "the L2 projection onto the prescribed nodes needs particles there"
        )
    qts = [r["qt"] for r in reports if r["qt"] is not None]
    if qts:
        qt, e, a, b, vol, hA = min(qts, key=lambda t: (t[0], t[1]))
        r_fe = float(layout.radius if layout.fe_radius is None else layout.fe_radius)
        r_min = float(np.sqrt(max(r["rmin2"] for r in reports)))
        raise LayoutError(
            f"q-tilde = {qt:.4g} in B-tilde element {e + 1} [{a:g}, {b:g}] m is outside [0, 1]: "
            f"the spheres there (de_radius = {layout.radius:g} m, volume {vol:.4g} m^3) exceed the rod's "
            f"volume h*pi*fe_radius^2 = {hA:.4g} m^3 (fe_radius = {r_fe:g} m); allowed: "
            f"fe_radius >= {r_min:.4g} m for this layout"
        )
    bad = [r["deficient"] for r in reports if r["deficient"] is not None]
    if bad:
        k, count, need = min(bad)
        pos = layout.positions
        raise LayoutError(
            f"B-hat element {k + 1} [{pos.node1(k):g}, {pos.node1(k + 1):g}] m holds "
            f"{count} free particle centroid(s); the L2 projection needs at least "
            f"{need} there (M_DhatDhat would be singular)"
        )
