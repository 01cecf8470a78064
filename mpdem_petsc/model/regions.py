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
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mpdem_petsc.errors import LayoutError

__all__ = ["sphere_volume_in_slab", "Layout", "FREE_DE", "FREE_HAT", "GHOST", "FIXED", "FE_PRESCRIBED",
           "FE_FREE", "FE_CLAMPED", "R_DE", "R_HAT", "R_TILDE", "R_BAR"]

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


@dataclass
class Layout:
    """Geometry of a scene: particle centroids, mesh nodes, region bounds, roles, weights."""

    xp: np.ndarray  # particle centroids (Np,)
    radius: float  # sphere radius R
    nodes: np.ndarray  # corner nodes of the mesh (Ne+1,), empty when there is no mesh
    hat_end: float | None = None
    tilde_end: float | None = None
    clamp_right: bool = True
    coupled: bool = True
    fix_last_particle: bool = False  # string alone: the last sphere is fixed
    fe_radius: float | None = None  # radius of the rod's cross-section (q̃); None: the sphere's
    mass_split: str = "centroid"  # a sphere's kinetic-energy weight by its centroid or its volume (`system.mass`)
    # derived
    particle_role: np.ndarray = field(init=False)
    node_role: np.ndarray = field(init=False)
    element_region: np.ndarray = field(init=False)
    contact_region: np.ndarray = field(init=False)
    qtilde: np.ndarray = field(init=False)

    def __post_init__(self):
        self.xp = np.asarray(self.xp, dtype=float)
        self.nodes = np.asarray(self.nodes, dtype=float)
        self._classify()

    # ------------------------------------------------------------------ geometry
    @property
    def n_particles(self) -> int:
        return self.xp.size

    @property
    def n_elements(self) -> int:
        return max(self.nodes.size - 1, 0)

    @property
    def h(self) -> np.ndarray:
        return np.diff(self.nodes)

    @property
    def contact_points(self) -> np.ndarray:
        return 0.5 * (self.xp[:-1] + self.xp[1:])

    def _node_index(self, x, name):
        """Index of the mesh node at x (a region bound must be a node)."""
        tol = 1e-9 * max(1.0, float(np.max(np.abs(self.nodes))))
        k = int(np.argmin(np.abs(self.nodes - x)))
        if abs(self.nodes[k] - x) > tol:
            raise LayoutError(
                f"{name} = {x:g} m is not a mesh node; the mesh nodes span "
                f"[{self.nodes[0]:g}, {self.nodes[-1]:g}] m with h = {self.h[0]:g} m"
            )
        return k

    def _classify(self):
        Np, Ne = self.n_particles, self.n_elements
        self.particle_role = np.full(Np, FREE_DE, dtype=np.int64)
        self.contact_region = np.full(max(Np - 1, 0), R_DE, dtype=np.int64)
        self.element_region = np.full(Ne, R_BAR, dtype=np.int64)
        self.node_role = np.full(Ne + 1 if Ne else 0, FE_FREE, dtype=np.int64)
        self.qtilde = np.zeros(Ne)
        if Ne and self.clamp_right:
            self.node_role[-1] = FE_CLAMPED
        if Np and self.fix_last_particle:
            self.particle_role[-1] = FIXED
        if not (self.coupled and Np and Ne):
            return
        x0, xL = self.nodes[0], self.nodes[-1]
        hat_end = xL if self.hat_end is None else float(self.hat_end)
        tilde_end = hat_end if self.tilde_end is None else float(self.tilde_end)
        if not (x0 < hat_end <= tilde_end <= xL):
            raise LayoutError(
                "regions out of order: need mesh_start < hat_end <= tilde_end <= mesh_end, got "
                f"{x0:g} < {hat_end:g} <= {tilde_end:g} <= {xL:g} m"
            )
        kh = self._node_index(hat_end, "hat_end")
        kt = self._node_index(tilde_end, "tilde_end")
        self.hat_end, self.tilde_end = hat_end, tilde_end
        self.element_region[:kh] = R_HAT
        self.element_region[kh:kt] = R_TILDE
        tol = 1e-9 * max(1.0, abs(xL))
        xp = self.xp
        role = self.particle_role
        role[(xp >= x0 - tol) & (xp <= hat_end + tol)] = FREE_HAT
        role[(xp > hat_end + tol) & (xp <= tilde_end + tol)] = GHOST
        beyond = np.nonzero(xp > tilde_end + tol)[0]
        if beyond.size:
            i = int(beyond[0])
            raise LayoutError(
                f"particle {i + 1} at x = {xp[i]:g} m lies in the pure continuum B-bar "
                f"(x > tilde_end = {tilde_end:g} m): ghosts must lie inside the mesh overlap"
            )
        if np.any(np.diff(xp) <= 0):
            raise LayoutError("particle centroids must increase along x")
        if self.clamp_right:
            on_clamp = np.abs(xp - xL) <= tol
            role[on_clamp] = FIXED
        if not np.any(role == FREE_HAT):
            raise LayoutError(
                f"no free particle lies in the full overlap B-hat [{x0:g}, {hat_end:g}] m: "
                "the L2 projection onto the prescribed nodes needs particles there"
            )
        # node roles: corner nodes of B-hat elements are prescribed (D-hat)
        self.node_role[: kh + 1] = FE_PRESCRIBED
        if self.clamp_right:
            self.node_role[-1] = FE_CLAMPED
        # contacts by contact point
        xc = self.contact_points
        creg = self.contact_region
        creg[(xc >= x0 - tol) & (xc <= hat_end + tol)] = R_HAT
        creg[(xc > hat_end + tol) & (xc <= tilde_end + tol)] = R_TILDE
        # q-tilde: particle volume fraction of every B-tilde element
        tilde = np.nonzero(self.element_region == R_TILDE)[0]
        if tilde.size:
            a, b = self.nodes[tilde], self.nodes[tilde + 1]
            vol = sphere_volume_in_slab(xp[:, None], self.radius, a[None, :], b[None, :]).sum(axis=0)
            r_fe = self.radius if self.fe_radius is None else float(self.fe_radius)
            hA = (b - a) * np.pi * r_fe**2  # h^e A^e: the rod's volume over the element
            qt = (hA - vol) / hA
            qt[np.abs(qt) <= 1e-12] = 0.0  # spheres that fill the rod's volume exactly (round-off)
            bad = np.nonzero((qt < 0.0) | (qt > 1.0))[0]
            if bad.size:
                k = int(bad[np.argmin(qt[bad])])
                e = int(tilde[k])
                r_min = float(np.sqrt(np.max(vol / (np.pi * (b - a)))))
                raise LayoutError(
                    f"q-tilde = {qt[k]:.4g} in B-tilde element {e + 1} [{a[k]:g}, {b[k]:g}] m is outside [0, 1]: "
                    f"the spheres there (de_radius = {self.radius:g} m, volume {vol[k]:.4g} m^3) exceed the rod's "
                    f"volume h*pi*fe_radius^2 = {hA[k]:.4g} m^3 (fe_radius = {r_fe:g} m); allowed: "
                    f"fe_radius >= {r_min:.4g} m for this layout"
                )
            self.qtilde[tilde] = qt
        self._check_projection_rank()

    def _check_projection_rank(self):
        """M_D̂D̂ = NᵀN is nonsingular iff the free particles determine every D̂ field.

        Sufficient and, element by element, necessary: each B̂ element needs as many distinct
        free-particle centroids as it has unknown v dofs (3, fewer next to a clamped node),
        so that the quadratic v (and the linear u, θ) of that element is fixed by them.
        """
        hat_el = np.nonzero(self.element_region == R_HAT)[0]
        Ne = self.n_elements
        free = self.xp[self.particle_role == FREE_HAT]  # strictly increasing: all distinct
        tol = 1e-9 * max(1.0, abs(self.nodes[-1]))
        e = np.clip(np.searchsorted(self.nodes, free, side="right") - 1, 0, Ne - 1)
        count = np.bincount(e, minlength=Ne)
        on_left_node = (np.abs(free - self.nodes[e]) <= tol) & (e > 0)
        count += np.bincount(e[on_left_node] - 1, minlength=Ne)  # a centroid on a node serves both
        on_right_node = (np.abs(free - self.nodes[e + 1]) <= tol) & (e < Ne - 1)
        count += np.bincount(e[on_right_node] + 1, minlength=Ne)
        clamped = self.node_role == FE_CLAMPED
        need = 3 - clamped[:-1].astype(int) - clamped[1:].astype(int)
        bad = hat_el[count[hat_el] < need[hat_el]]
        if bad.size:
            k = int(bad[0])
            raise LayoutError(
                f"B-hat element {k + 1} [{self.nodes[k]:g}, {self.nodes[k + 1]:g}] m holds "
                f"{int(count[k])} free particle centroid(s); the L2 projection needs at least "
                f"{int(need[k])} there (M_DhatDhat would be singular)"
            )

    # ------------------------------------------------------------------ weights
    def contact_weights(self, qhat):
        """(Nc, 3) weights of the contact force rows (f_x, f_y, f_ω): 1 or 1 - q̂_c."""
        w = np.ones((self.contact_region.size, 3))
        ov = self.contact_region != R_DE
        w[ov] = 1.0 - np.asarray(qhat, dtype=float)[None, :]
        return w

    def element_weights(self, qhat):
        """(Ne, 3) energy weights of the FE rows per field (u, v, θ), before q̄."""
        qhat = np.asarray(qhat, dtype=float)
        w = np.ones((self.n_elements, 3))
        reg = self.element_region
        w[reg == R_HAT] = qhat
        tilde = reg == R_TILDE
        w[tilde] = qhat[None, :] + self.qtilde[tilde, None]
        return w
