"""Regions of the overlap coupling and the energy weights (report §2.4.1-2.4.2, eqs. 110-121).

Along x the regions come in this order (figure 6, §2.4.4):

    B^DE  open window: free particles, no mesh            x <  mesh_start
    B̂     full overlap: free particles; nodes prescribed D̂ mesh_start ≤ x ≤ hat_end
    B̃     partial overlap: ghost particles; free nodes D   hat_end <  x ≤ tilde_end
    B̄     pure continuum: free nodes, no particles          tilde_end < x ≤ mesh_end

A particle belongs to the region holding its centroid, a contact to the region holding its
contact point (eqs. 114-117 use contact positions x_ε, x_δ).  A particle that sits on a
clamped FE node is fixed.  Nodes of B̂ elements are prescribed (D̂), except a clamped node,
which is neither D̂ nor part of the projection (docs/theory/formulation.md).

Energy weights (docs/theory/formulation.md, eqs. 114-119 "as printed"), per component c ∈ {u, v, θ}:
  * DE contacts: 1 in B^DE, (1 - q̂_c) in B̂ and B̃ (eq. 114-115);
  * FE elements: q̂_c in B̂, q̂_c + q̃_e in B̃ (eq. 119), 1 in B̄ (eq. 118);
  * every FE row additionally scaled by q̄_c (stiffness scaling of §2.4.3).
q̃_e = (h_e A^e - V_e)/(h_e A^e), V_e the particle volume inside element e and A^e = π r²
the area of the *rod's* cross-section (r = ``fe_radius``, §2.4.4); a q̃ outside [0, 1] (the
spheres inside an element fill more than its section) is a `LayoutError`.

A layout is made from scalars (`Layout.of_positions`: `model.positions.Positions`, the
scene's spacing and mesh pieces) or from given arrays (``xp``, ``nodes``: kept).  Its arrays
of global length — xp, nodes, the roles and regions, q̃ — are made on first use only
(the serial code and the readers not yet per rank); a rank reads its ranges instead
(``*_in(a, b)``, by index from the scalars: `Positions`, `Roles`, `layoutcheck.qtilde_terms`),
and checks its share with one collective (`check`, `model.layoutcheck`; per-rank.md §6
step 3).
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from mpdem_petsc.errors import LayoutError
from mpdem_petsc.model import layoutcheck
from mpdem_petsc.model.positions import (FE_CLAMPED, FE_FREE, FE_PRESCRIBED, FIXED, FREE_DE, FREE_HAT, GHOST, R_BAR,
                                         R_DE, R_HAT, R_TILDE, Positions, Roles, detect_positions, node_nearest,
                                         sphere_volume_in_slab)

__all__ = ["Layout", "FREE_DE", "FREE_HAT", "GHOST", "FIXED", "FE_PRESCRIBED",
           "FE_FREE", "FE_CLAMPED", "R_DE", "R_HAT", "R_TILDE", "R_BAR"]

_ARRAYS = ("xp", "nodes", "particle_role", "node_role", "element_region", "contact_region", "qtilde")


class Layout:
    """Geometry of a scene: particle centroids, mesh nodes, region bounds, roles, weights.

    ``Layout(xp, radius, nodes, ...)`` keeps the given arrays and checks them at once (as
    always); `of_positions` holds scalars only and is checked by `check` (the set-up's
    `system.dofmap.DofMap` calls it with the ranks' collective), or on the first read of a
    global array."""

    def __init__(self, xp=None, radius: float = 0.0, nodes=None, hat_end: float | None = None,
                 tilde_end: float | None = None, clamp_right: bool = True, coupled: bool = True,
                 fix_last_particle: bool = False, fe_radius: float | None = None, mass_split: str = "centroid",
                 positions: Positions | None = None):
        self.radius = radius  # sphere radius R
        self.hat_end, self.tilde_end = hat_end, tilde_end
        self.clamp_right, self.coupled, self.fix_last_particle = clamp_right, coupled, fix_last_particle
        self.fe_radius = fe_radius  # radius of the rod's cross-section (q̃); None: the sphere's
        self.mass_split = mass_split  # a sphere's kinetic-energy weight by its centroid or its volume (`system.mass`)
        if positions is None:
            self.__dict__["xp"] = np.asarray(xp, dtype=float)  # the given arrays, kept
            self.__dict__["nodes"] = np.asarray(nodes, dtype=float)
            positions = detect_positions(self.xp, self.nodes, radius, tilde_end)
        #: centroids and nodes by formula (or references to the given arrays)
        self.positions = positions
        self.checked = False
        self.roles = self._regions()
        if "xp" in self.__dict__:
            self.check()

    @classmethod
    def of_positions(cls, positions: Positions, radius: float, **kw) -> "Layout":
        """A layout from scalars: no array of global length until one is read."""
        return cls(radius=radius, positions=positions, **kw)

    # ------------------------------------------------------------------ geometry
    @property
    def n_particles(self) -> int:
        return self.positions.n_particles

    @property
    def n_elements(self) -> int:
        return max(self.positions.n_nodes - 1, 0)

    @cached_property
    def xp(self) -> np.ndarray:
        """Particle centroids (Np,): global length, made on first use."""
        return self.positions.particle(np.arange(self.n_particles))

    @cached_property
    def nodes(self) -> np.ndarray:
        """Corner nodes of the mesh (Ne+1,), empty when there is no mesh: made on first use."""
        return self.positions.node(np.arange(self.positions.n_nodes))

    @property
    def h(self) -> np.ndarray:
        return np.diff(self.nodes)

    @property
    def contact_points(self) -> np.ndarray:
        return 0.5 * (self.xp[:-1] + self.xp[1:])

    def _regions(self) -> Roles:
        """The region bounds as scalars (node indices k_h, k_t), checked: regions in order,
        bounds on mesh nodes."""
        pos, Np, Ne = self.positions, self.n_particles, self.n_elements
        if not (self.coupled and Np and Ne):
            return Roles.of_layout(self, pos)
        x0, xL = pos.node1(0), pos.node1(Ne)
        hat_end = xL if self.hat_end is None else float(self.hat_end)
        tilde_end = hat_end if self.tilde_end is None else float(self.tilde_end)
        if not (x0 < hat_end <= tilde_end <= xL):
            raise LayoutError(
                "regions out of order: need mesh_start < hat_end <= tilde_end <= mesh_end, got "
                f"{x0:g} < {hat_end:g} <= {tilde_end:g} <= {xL:g} m"
            )
        tol = 1e-9 * max(1.0, abs(x0), abs(xL)) if pos.nodes is None else 1e-9 * max(1.0, float(np.max(np.abs(pos.nodes))))
        for x, name in ((hat_end, "hat_end"), (tilde_end, "tilde_end")):
            k = node_nearest(pos, Ne, x)
            if abs(pos.node1(k) - x) > tol:
                raise LayoutError(
                    f"{name} = {x:g} m is not a mesh node; the mesh nodes span "
                    f"[{x0:g}, {xL:g}] m with h = {pos.node1(1) - x0:g} m"
                )
        self.hat_end, self.tilde_end = hat_end, tilde_end
        return Roles.of_layout(self, pos)

    def check(self, rank: int = 0, size: int = 1, allgather=None) -> None:
        """The layout's checks (`model.layoutcheck`): rank ``rank`` of ``size`` checks its
        share, ``allgather`` (a collective: list of every rank's report) combines them, and
        every rank raises the serial check's `LayoutError` or none."""
        report = layoutcheck.local_report(self, rank, size)
        layoutcheck.combine(self, allgather(report) if allgather is not None else [report])
        self.checked = True

    def _checked(self) -> None:
        if not self.checked:
            self.check()

    # ------------------------------------------------------------------ global arrays (first use)
    @cached_property
    def particle_role(self) -> np.ndarray:
        self._checked()
        return self.roles.particle(np.arange(self.n_particles))

    @cached_property
    def node_role(self) -> np.ndarray:
        self._checked()
        return self.roles.node(np.arange(self.positions.n_nodes))

    @cached_property
    def element_region(self) -> np.ndarray:
        self._checked()
        return self.roles.element(np.arange(self.n_elements))

    @cached_property
    def contact_region(self) -> np.ndarray:
        self._checked()
        return self.roles.contact(np.arange(max(self.n_particles - 1, 0)))

    @cached_property
    def qtilde(self) -> np.ndarray:
        """q̃ of every element (0 outside B̃), the global formula: the particle volume of
        every sphere in every B̃ element, summed over the spheres."""
        self._checked()
        qt = np.zeros(self.n_elements)
        tilde = np.nonzero(self.element_region == R_TILDE)[0]
        if tilde.size:
            a, b = self.nodes[tilde], self.nodes[tilde + 1]
            vol = sphere_volume_in_slab(self.xp[:, None], self.radius, a[None, :], b[None, :]).sum(axis=0)
            r_fe = self.radius if self.fe_radius is None else float(self.fe_radius)
            hA = (b - a) * np.pi * r_fe**2
            q = (hA - vol) / hA
            q[np.abs(q) <= 1e-12] = 0.0
            qt[tilde] = q
        return qt

    # ------------------------------------------------------------------ ranges (by index, no global array)
    def _cached(self, name, a, b):
        arr = self.__dict__.get(name)
        return None if arr is None else arr[a:b]

    def xp_in(self, a: int, b: int) -> np.ndarray:
        """Centroids of particles a … b − 1."""
        got = self._cached("xp", a, b)
        return self.positions.particle(np.arange(a, b)) if got is None else got

    def nodes_in(self, a: int, b: int) -> np.ndarray:
        """Nodes a … b − 1."""
        got = self._cached("nodes", a, b)
        return self.positions.node(np.arange(a, b)) if got is None else got

    def h_in(self, a: int, b: int) -> np.ndarray:
        """Lengths of elements a … b − 1."""
        return np.diff(self.nodes_in(a, b + 1))

    def particle_role_in(self, a: int, b: int) -> np.ndarray:
        got = self._cached("particle_role", a, b)
        return self.roles.particle(np.arange(a, b)) if got is None else got

    def node_role_in(self, a: int, b: int) -> np.ndarray:
        got = self._cached("node_role", a, b)
        return self.roles.node(np.arange(a, b)) if got is None else got

    def element_region_in(self, a: int, b: int) -> np.ndarray:
        got = self._cached("element_region", a, b)
        return self.roles.element(np.arange(a, b)) if got is None else got

    def contact_region_in(self, a: int, b: int) -> np.ndarray:
        got = self._cached("contact_region", a, b)
        return self.roles.contact(np.arange(a, b)) if got is None else got

    def qtilde_in(self, a: int, b: int) -> np.ndarray:
        """q̃ of elements a … b − 1 from their few spheres (bit-equal to `qtilde`)."""
        got = self._cached("qtilde", a, b)
        if got is not None:
            return got
        out = np.zeros(max(b - a, 0))
        e, qt = layoutcheck.qtilde_terms(self, a, b)[:2]
        out[e - a] = qt
        return out

    def element_of(self, x) -> np.ndarray:
        """``np.searchsorted(nodes, x, side="right") - 1`` (the element holding each x: −1
        left of the mesh, Ne at or right of its last node) from the nodes of x's span only."""
        x = np.asarray(x, dtype=float)
        pos = self.positions
        if pos.nodes is not None or "nodes" in self.__dict__ or not x.size:
            return np.searchsorted(self.nodes, x, side="right") - 1
        k0 = max(self._nodes_at_or_below(float(x.min())) - 1, 0)
        k1 = self._nodes_at_or_below(float(x.max()))
        return k0 + np.searchsorted(pos.node(np.arange(k0, max(k1, k0 + 1))), x, side="right") - 1

    def _nodes_at_or_below(self, v: float) -> int:
        lo, hi = 0, self.positions.n_nodes
        while lo < hi:
            mid = (lo + hi) // 2
            if self.positions.node1(mid) <= v:
                lo = mid + 1
            else:
                hi = mid
        return lo

    # ------------------------------------------------------------------ weights
    def contact_weights(self, qhat, a: int = 0, b: int | None = None):
        """(Nc, 3) weights of the contact force rows (f_x, f_y, ω) of contacts a … b − 1
        (all by default): 1 or 1 - q̂_c."""
        whole = b is None
        reg = self.contact_region if whole else self.contact_region_in(a, b)
        w = np.ones((reg.size, 3))
        w[reg != R_DE] = 1.0 - np.asarray(qhat, dtype=float)[None, :]
        return w

    def element_weights(self, qhat, a: int = 0, b: int | None = None):
        """(Ne, 3) energy weights of the FE rows per field (u, v, θ) of elements a … b − 1
        (all by default), before q̄."""
        qhat = np.asarray(qhat, dtype=float)
        whole = b is None
        reg = self.element_region if whole else self.element_region_in(a, b)
        w = np.ones((reg.size, 3))
        w[reg == R_HAT] = qhat
        tilde = reg == R_TILDE
        qt = self.qtilde if whole else self.qtilde_in(a, b)
        w[tilde] = qhat[None, :] + qt[tilde, None]
        return w
