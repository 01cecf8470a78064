"""Where a layout's particles and nodes are and what role each plays, by index from scalars
(docs/design/per-rank.md §3): `Positions` computes centroids and mesh nodes elementwise with
the global code's floats (`scene.geometry`), `Roles` the roles and regions of particles,
nodes, elements and contacts by the rules of `model.regions.Layout` — so any range of them
is made without an array of global length.  Numpy only (below `system.rankmap`, which
orders the unknowns with them).

The roles (results contract /particles/role, /fe/role) and regions are defined here and
re-exported by `model.regions`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Positions", "detect_positions", "entity_ranges", "node_nearest", "Roles", "sphere_volume_in_slab", "FREE_DE", "FREE_HAT",
           "GHOST", "FIXED", "FE_PRESCRIBED", "FE_FREE", "FE_CLAMPED", "R_DE", "R_HAT", "R_TILDE", "R_BAR"]

# particle roles (results contract /particles/role)
FREE_DE, FREE_HAT, GHOST, FIXED = 0, 1, 2, 3
# FE dof roles (results contract /fe/role): per corner node
FE_PRESCRIBED, FE_FREE, FE_CLAMPED = 0, 1, 2
# element / contact regions
R_DE, R_HAT, R_TILDE, R_BAR = 0, 1, 2, 3


def sphere_volume_in_slab(center, radius, a, b):
    """Volume of spheres (centres on the x axis) inside the slabs a ≤ x ≤ b (broadcasting)."""
    lo = np.clip(np.asarray(a, float) - center, -radius, radius)
    hi = np.clip(np.asarray(b, float) - center, -radius, radius)
    F = lambda t: np.pi * (radius**2 * t - t**3 / 3.0)  # noqa: E731
    return np.where(hi > lo, F(hi) - F(lo), 0.0)


@dataclass(frozen=True)
class Positions:
    """Particle centroids and mesh nodes computed elementwise, with the global code's floats.

    From scalars: ``spacing`` D (x_i = D·i, `scene.geometry.string`) and ``pieces``, the mesh
    as node-disjoint pieces (k0, count, start, step, last): ξ_k = (k − k0)·step + start for
    k0 ≤ k < k0 + count, the piece's last node ``last`` when it is not NaN (`np.linspace`
    sets its end exactly; the window's arange piece has none).  A layout that no formula
    reproduces bit for bit keeps its arrays instead (``xp``, ``nodes``: references to the
    `Layout`'s own, the fallback of `detect_positions`)."""

    n_particles: int
    n_nodes: int
    spacing: float | None = None
    pieces: tuple = ()
    xp: np.ndarray | None = None
    nodes: np.ndarray | None = None

    @property
    def from_scalars(self) -> bool:
        """True when no global array is held (every position by formula)."""
        return self.xp is None and self.nodes is None

    def particle(self, i) -> np.ndarray:
        i = np.asarray(i, dtype=np.int64)
        if self.xp is not None:
            return self.xp[i]
        return self.spacing * i.astype(float)

    def particle1(self, i: int) -> float:
        """`particle` of one index, in Python floats (the same IEEE operations)."""
        return float(self.xp[i]) if self.xp is not None else self.spacing * float(i)

    def node1(self, k: int) -> float:
        if self.nodes is not None:
            return float(self.nodes[k])
        for k0, count, start, step, last in self.pieces:
            if k < k0 + count:
                return last if k == k0 + count - 1 and last == last else float(k - k0) * step + start
        raise IndexError(k)

    def fe1(self, j: int) -> float:
        k, c = divmod(j, 4)
        return self.node1(k) if c < 3 else 0.5 * (self.node1(k) + self.node1(k + 1))

    def first_particle_above(self, x: float, strict: bool = False) -> int:
        """The first particle index i with x_i ≥ x (x_i > x when ``strict``): a bisection
        over the increasing centroids (Np when none)."""
        lo, hi = 0, self.n_particles
        while lo < hi:
            mid = (lo + hi) // 2
            p = self.particle1(mid)
            if p > x or (p == x and not strict):
                hi = mid
            else:
                lo = mid + 1
        return lo


    def node(self, k) -> np.ndarray:
        k = np.asarray(k, dtype=np.int64)
        if self.nodes is not None:
            return self.nodes[k]
        if len(self.pieces) == 1:  # one linspace or arange over every node
            _, count, start, step, last = self.pieces[0]
            out = k.astype(float) * step + start
            return np.where(k == count - 1, last, out) if last == last else out
        out = np.empty(k.shape)
        for k0, count, start, step, last in self.pieces:
            on = (k >= k0) & (k < k0 + count)
            out[on] = (k[on] - k0).astype(float) * step + start
            if last == last:  # not NaN: the linspace's end, exact
                out[k == k0 + count - 1] = last
        return out

    def fe(self, j) -> np.ndarray:
        """Position of FE dof(s) j: corner node ⌊j/4⌋ for j mod 4 < 3, else the element's middle."""
        j = np.asarray(j, dtype=np.int64)
        k = j // 4
        mid = j % 4 == 3
        x = np.array(self.node(k), dtype=float)
        x[mid] = 0.5 * (x[mid] + self.node(k[mid] + 1))
        return x


def _pieces_candidates(nodes: np.ndarray, D: float, tilde_end):
    """Mesh descriptions to try, from a few of the node values: one linspace (beam, full,
    partial, wave meshes), one arange, the window's arange piece up to the B̃ end's node
    then a linspace to the clamp (`scene.geometry.window`)."""
    m = nodes.size
    nan = float("nan")
    a, b = float(nodes[0]), float(nodes[-1])
    yield ((0, m, a, (b - a) / (m - 1), b),)
    h = round((float(nodes[1]) - a) / D) * D if D > 0 else float(nodes[1]) - a
    yield ((0, m, a, h, nan),)
    if tilde_end is not None:
        kt = int(np.argmin(np.abs(nodes - tilde_end)))
        if 0 < kt < m - 1:
            t = float(nodes[kt])
            yield ((0, kt, a, h, nan), (kt, m - kt, t, (b - t) / (m - 1 - kt), b))


def detect_positions(xp: np.ndarray, nodes: np.ndarray, radius: float, tilde_end=None) -> Positions:
    """The `Positions` of given centroid and node arrays: the formulas of `scene.geometry`
    whose floats reproduce them bit for bit (found by comparing with the arrays), or, for
    arrays no formula reproduces (random or hand-made test layouts), references to them."""
    D = 2.0 * float(radius)
    Np, Nn = xp.size, nodes.size
    spacing, xp_kept = None, xp
    if D > 0 and np.array_equal(xp, D * np.arange(Np, dtype=float)):
        spacing, xp_kept = D, None
    pieces, nodes_kept = (), nodes
    if Nn >= 2:
        for cand in _pieces_candidates(nodes, D, tilde_end):
            trial = Positions(0, Nn, pieces=cand)
            if all(p[3] > 0 for p in cand) and np.array_equal(trial.node(np.arange(Nn)), nodes):
                pieces, nodes_kept = cand, None
                break
    elif Nn == 0:
        nodes_kept = None
    return Positions(Np, Nn, spacing, pieces, xp_kept, nodes_kept)


def node_nearest(pos: Positions, Ne: int, x: float) -> int:
    """The node nearest x (the argmin over the nodes, first on a tie), by bisection (kept
    node arrays: their argmin)."""
    if pos.nodes is not None:
        return int(np.argmin(np.abs(pos.nodes - x)))
    lo, hi = 0, Ne + 1
    while lo < hi:  # the first node ≥ x
        mid = (lo + hi) // 2
        if pos.node1(mid) < x:
            lo = mid + 1
        else:
            hi = mid
    cand = [k for k in (lo - 1, lo) if 0 <= k <= Ne]
    return min(cand, key=lambda k: abs(pos.node1(k) - x))


@dataclass(frozen=True)
class Roles:
    """Roles and regions by index (per-rank.md §3; the rules of `model.regions.Layout`), from the
    layout's scalars and `Positions`: each an elementwise function of the index, for the
    owned and ghost ranges of a rank.  τ = 1e-9·max(1, |ξ_Ne|), `Layout`'s tolerance."""

    pos: Positions
    Ne: int
    coupled: bool  # coupled, with particles and elements: the overlap regions exist
    clamp_right: bool
    fix_last: bool
    kh: int = 0
    kt: int = 0
    x0: float = 0.0
    hat_end: float = 0.0
    tilde_end: float = 0.0
    xL: float = 0.0
    tol: float = 0.0

    @classmethod
    def of_layout(cls, layout, pos: Positions) -> "Roles":
        Ne = layout.n_elements
        coupled = bool(layout.coupled and layout.n_particles and Ne)
        base = dict(pos=pos, Ne=Ne, coupled=coupled, clamp_right=layout.clamp_right,
                    fix_last=layout.fix_last_particle)
        if not coupled:
            return cls(**base)
        x0, xL = pos.node1(0), pos.node1(Ne)
        hat, tilde = float(layout.hat_end), float(layout.tilde_end)
        return cls(**base, kh=node_nearest(pos, Ne, hat), kt=node_nearest(pos, Ne, tilde), x0=x0, hat_end=hat,
                   tilde_end=tilde, xL=xL, tol=1e-9 * max(1.0, abs(xL)))

    def _overlap(self, x, inner, outer):
        """inner where x0 − τ ≤ x ≤ hat_end + τ, outer where hat_end + τ < x ≤ tilde_end + τ."""
        t = self.tol
        out = np.full(x.shape, -1, dtype=np.int64)
        out[(x >= self.x0 - t) & (x <= self.hat_end + t)] = inner
        out[(x > self.hat_end + t) & (x <= self.tilde_end + t)] = outer
        return out

    def particle(self, i) -> np.ndarray:
        """FREE_DE, FREE_HAT, GHOST or FIXED of particle(s) i."""
        i = np.asarray(i, dtype=np.int64)
        role = np.full(i.shape, FREE_DE, dtype=np.int64)
        if self.fix_last:
            role[i == self.pos.n_particles - 1] = FIXED
        if self.coupled:
            x = self.pos.particle(i)
            r = self._overlap(x, FREE_HAT, GHOST)
            role[r >= 0] = r[r >= 0]
            if self.clamp_right:
                role[np.abs(x - self.xL) <= self.tol] = FIXED
        return role

    def node(self, k) -> np.ndarray:
        """FE_PRESCRIBED (k ≤ k_h), FE_CLAMPED (k = Ne, clamped) or FE_FREE of node(s) k."""
        k = np.asarray(k, dtype=np.int64)
        role = np.where(self.coupled & (k <= self.kh), FE_PRESCRIBED, FE_FREE)
        return np.where(self.clamp_right & (k == self.Ne), FE_CLAMPED, role)

    def element(self, e) -> np.ndarray:
        """R_HAT (e < k_h), R_TILDE (k_h ≤ e < k_t) or R_BAR of element(s) e."""
        e = np.asarray(e, dtype=np.int64)
        if not self.coupled:
            return np.full(e.shape, R_BAR, dtype=np.int64)
        return np.where(e < self.kh, R_HAT, np.where(e < self.kt, R_TILDE, R_BAR))

    def contact(self, c) -> np.ndarray:
        """R_DE, R_HAT or R_TILDE of contact(s) c, by its point ½(x_c + x_{c+1})."""
        c = np.asarray(c, dtype=np.int64)
        if not self.coupled:
            return np.full(c.shape, R_DE, dtype=np.int64)
        r = self._overlap(0.5 * (self.pos.particle(c) + self.pos.particle(c + 1)), R_HAT, R_TILDE)
        return np.where(r >= 0, r, R_DE)


def entity_ranges(P, D, Np: int, Ne: int) -> dict:
    """entity → [lo, hi): the particles, contacts, FE corner nodes and elements of a rank
    owning the field-local ranges P = [aP, bP) of P and D = [aD, bD) of Ď, by the owners of
    per-rank.md §3 (particle i: dof 3i; node k: FE dof 4k; element e: FE dof 4e + 3; contact
    ε: particle ε).  Over the ranks each entity's ranges partition its index range."""
    (aP, bP), (aD, bD) = P, D
    Nc, Nn = max(Np - 1, 0), Ne + 1 if Ne else 0
    i0, i1 = -(-aP // 3), -(-bP // 3)
    return {"particles": (i0, i1), "contacts": (min(i0, Nc), min(i1, Nc)),
            "nodes": (min(-(-aD // 4), Nn), min(-(-bD // 4), Nn)),
            "elements": (max(-(-(aD - 3) // 4), 0), max(-(-(bD - 3) // 4), 0)) if Ne else (0, 0)}
