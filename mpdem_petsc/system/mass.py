"""Mass and rotary inertia of the coupled system and the kinetic-energy partition (report eqs.
42-48, 91-92, 103-113).  Plain numpy builders, no PETSc.

DE (eq. 91: "M^Q is a mass and rotary inertia matrix (not given in section 2.3)").  Sphere α
of radius R and density ρ_DE carries, on its dofs (q_x, q_y, ω),

    m = ρ_DE (4/3) π R³,   I_p = (2/5) m R²                     (a diagonal mass by nature)

FE (eqs. 42-48; Q = 0 for the circular section, so m^{uθ} = m^{θu} = 0).  Element e of
length h, area A, second moment I, density ρ_FE, in the nodal order [u1, v1, θ1, v3, u2, v2, θ2]:

    m^{uu,e}  = ∫ ρA Nᵘᵀ Nᵘ dx    = ρAh/6  [[2, 1], [1, 2]]                    (42)
    m^{vv,e}  = ∫ ρA Nᵛᵀ Nᵛ dx    = ρAh/30 [[4, -1, 2], [-1, 4, 2], [2, 2, 16]] (43; corner 1, corner 2, middle)
    m^{θθ1,e} = ∫ ρI Nᶿᵀ Nᶿ dx    = ρIh/6  [[2, 1], [1, 2]]                    (44, 47)
    m^{θθ2,e} = ∫ ρA j Nᶿᵀ Nᶿ dx  = ρAjh/6 [[2, 1], [1, 2]]                    (48)

Eq. 48 prints ρ j without the area; it is read with A, as the stiffness blocks of the same
equation (γA, κA) and as units demand: ρ j A per unit length is a rotary inertia per length
(kg·m).  j is the micro-inertia of the micropolar continuum (m²); we take j = ℓ²/10, the
(2/5)R² of a sphere of diameter ℓ (the report's ℓ = 1 cm is the grain diameter 2R), so a
continuum of the spheres' density carries their rotary inertia per unit mass
(docs/design/decisions/mass.md MA-2).  The lumped variant (``-fe_mass lumped``) takes row sums: h/2, h/2 for
u and θ, h/6, h/6, 2h/3 for v (all positive, Simpson's weights).

Partition of the kinetic energy (eqs. 110-113, regions of `model.regions`), one weight per
particle and per element:

    particles   1 in B^DE (M^{DE,Q}),  1 - r̂ in B̂ (M̂^Q, eq. 111) and for the ghosts in B̃
                (M^Q̂, eq. 110)
    elements    r̂⟨m^e⟩ in B̂ (M̂^D̂, eq. 112),  r̂⟨m^e⟩ + r̃_e m^e in B̃ (M̃, eq. 112-113),
                m^e in B̄ (M̄^D, eq. 113)

⟨m^e⟩ is the homogenised mass of the particles (docs/design/decisions/mass.md MA-4 to MA-8): r̂ = 1 is "full
continuum homogenization of the underlying particle kinetic energy", so ⟨·⟩ acts on the
particles' mass, not on the rod's.  Element e of B̂ ∪ B̃ receives the mass M_e and rotary
inertia J_e of the spheres it homogenises (`homogenized_inertia`: each sphere whose weight
drops by r̂ is shared among the overlap elements by its volume in each) as a uniform line
density M_e/h_e, J_e/h_e, spread by the element's own shape functions:

    ⟨m^{u,e}⟩ = M_e/6 [[2, 1], [1, 2]],  ⟨m^{v,e}⟩ = M_e/30 [[4, -1, 2], [-1, 4, 2], [2, 2, 16]],
    ⟨m^{θ,e}⟩ = J_e/6 [[2, 1], [1, 2]]        (eqs. 42-48 with ρA → M_e/h_e, ρ(I+Aj) → J_e/h_e)

or their row sums with ``-fe_mass lumped``.  Every field's block sums to M_e (J_e), so
r̂⟨m^e⟩ carries exactly the r̂ share the spheres lost: for every r̂ ∈ [0, 1] and every ρ_FE the
total mass is that of the (moving) spheres plus the rod outside them (B̄ and the fraction r̃_e
of each B̃ element), and the same for the rotary inertia.  r̃^e = q̃_e is the volume fraction
of element e outside the spheres (eq. 113's "non-overlapping continuum part"): the rod's
own mass there, not scaled by r̂.  When the rod has the spheres' line density and every
element holds whole spheres' worth of volume (the wave scene, `-mass_split volume`),
⟨m^e⟩ = m^e to round-off.

The weighted masses are `MassModel`: a (Np, 3) particle mass per dof and the (Ne, 7, 7)
weighted element blocks; T = ½ Σ m_p v_p² + ½ Σ_e v_eᵀ m_e v_e is its kinetic energy
(`system.energy`).

The coupled equations of motion (eqs. 108-109) carry these masses through the same B
operators as the forces.  In the augmented system of `system.problem` (x = [P, Ď, Z]) that means:
the inertial force of every particle dof goes where its contact force goes
(`system.contactmap._targets`: a free dof to its own row, a ghost dof through N_Q̂Dᵀ to the free FE
rows and through -N_Q̂D̂ᵀ to the Z rows), and the FE inertial force M_w Ď̈ goes where K_w Ď
goes (free FE rows +, prescribed rows to their Z row with -, clamped rows nowhere).
`augmented_mass_triplets` is that operator M_aug; eliminating the linear rows gives back the
reduced masses of eqs. 108-109 with their cross terms B_D̂Qᵀ M^D̂ B_D̂Q … (never formed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpdem_petsc.model.element import MicropolarSection, element_dofs
from mpdem_petsc.model.inertia import (
    LINEAR_BLOCK,
    QUADRATIC_BLOCK,
    T_DOFS,
    U_DOFS,
    V_DOFS,
    element_mass,
    row_sum_lumped,
    sphere_mass,
)
from mpdem_petsc.model.regions import (
    FE_FREE,
    FE_PRESCRIBED,
    FIXED,
    FREE_HAT,
    GHOST,
    R_BAR,
    R_DE,
    R_HAT,
    R_TILDE,
    Layout,
    sphere_volume_in_slab,
)
from mpdem_petsc.system.contactmap import _targets
from mpdem_petsc.system.operators import Triplets


def particle_mass_weights(layout: Layout, rhat: float, span=None) -> np.ndarray:
    """(Np,) kinetic-energy weight of each particle (eqs. 110-111): 1 in B^DE, 1 - r̂ for the
    free particles in B̂ and the ghosts in B̃, 0 for a fixed particle (it does not move).

    ``layout.mass_split == "volume"`` (`-mass_split volume`, docs/design/decisions/waves.md WA-3): the weight
    of the region averaged over the sphere's volume, Σ_r (V_r/V) w_r with w = 1 in B^DE, 1 - r̂
    in B̂ ∪ B̃, 0 in B̄ (whose mass the elements carry).  It differs from the centroid's only
    for a sphere cut by a region bound: one centred on mesh_start gets 1 - r̂/2, one centred on
    tilde_end (1 - r̂)/2, so that no half sphere's mass is counted twice or missed.
    ``span`` (a, b): the particles a … b − 1 only, by range (each weight is its sphere's own)."""
    a, b = (0, layout.n_particles) if span is None else span
    role = layout.particle_role if span is None else layout.particle_role_in(a, b)
    w = np.ones(role.size)
    if layout.mass_split == "volume" and layout.coupled and layout.n_elements and role.size:
        V = 4.0 / 3.0 * np.pi * layout.radius**3
        x0 = layout.positions.node1(0)
        xt = float(layout.positions.node1(layout.n_elements) if layout.tilde_end is None else layout.tilde_end)
        xp = layout.xp if span is None else layout.xp_in(a, b)
        f_de = sphere_volume_in_slab(xp, layout.radius, -np.inf, x0) / V
        f_ov = sphere_volume_in_slab(xp, layout.radius, x0, xt) / V
        for f in (f_de, f_ov):  # whole spheres exactly (round-off of the cap formula)
            f[np.abs(f) <= 1e-12] = 0.0
            f[np.abs(f - 1.0) <= 1e-12] = 1.0
        w = f_de + (1.0 - rhat) * f_ov
    else:
        w[(role == FREE_HAT) | (role == GHOST)] = 1.0 - rhat
    w[role == FIXED] = 0.0
    return w


def element_mass_weights(layout: Layout, rhat: float, span=None) -> np.ndarray:
    """(Ne,) weight of each element's own mass m^e (eqs. 112-113): 0 in B̂ (its kinetic energy
    there is the particles', homogenised: `homogenized_inertia`), r̃_e in B̃ (r̃_e = q̃_e, the
    volume fraction outside the spheres), 1 in B̄.  ``rhat`` does not enter: r̂ weighs ⟨m^e⟩.
    ``span`` (a, b): the elements a … b − 1 only, by range (q̃ bit-equal: `Layout.qtilde_in`)."""
    reg = layout.element_region if span is None else layout.element_region_in(*span)
    qt = layout.qtilde if span is None else layout.qtilde_in(*span)
    w = np.ones(reg.size)
    w[reg == R_HAT] = 0.0
    tilde = reg == R_TILDE
    w[tilde] = qt[tilde]
    return w


def homogenized_share(layout: Layout) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The spheres the overlap elements homogenise (eqs. 110-113, docs/design/decisions/mass.md MA-4 to MA-8):
    triplets (particle α, element e, s_αe) with s_αe the fraction of sphere α's mass and rotary
    inertia that ⟨m^e⟩ carries.  Σ_e s_αe = c_α, the share of α's kinetic energy that r̂ moves
    to the continuum: the particle weight is a_α - r̂ c_α (`particle_mass_weights`), so c_α =
    w_α(r̂=0) - w_α(r̂=1) — 1 for a free sphere of B̂ or a ghost with `-mass_split centroid`, its
    volume fraction inside B̂ ∪ B̃ with `volume`, 0 for a fixed sphere.  c_α is shared among the
    overlap elements in proportion to the sphere's volume inside each (a sphere centred on a
    node: half to each side; the one centred on mesh_start, by centroid: all of it to the first
    element).  Vectorised over spheres; the loop runs over the few elements one sphere spans."""
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    Np, Ne = layout.n_particles, layout.n_elements
    if not (layout.coupled and Np and Ne):
        return empty
    c = particle_mass_weights(layout, 0.0) - particle_mass_weights(layout, 1.0)
    alpha = np.nonzero(c > 0.0)[0]
    if not alpha.size:
        return empty
    nodes, R = layout.nodes, float(layout.radius)
    n_ov = int(np.count_nonzero(layout.element_region != R_BAR))  # B̂ ∪ B̃: elements 0 … n_ov-1
    x = layout.xp[alpha]
    lo = np.clip(np.searchsorted(nodes, x - R, side="right") - 1, 0, n_ov - 1)
    hi = np.clip(np.searchsorted(nodes, x + R, side="left") - 1, 0, n_ov - 1)
    P, E, V = [], [], []
    for off in range(int(np.max(hi - lo)) + 1):
        e = lo + off
        ok = e <= hi
        e = np.minimum(e, n_ov - 1)
        vol = np.where(ok, sphere_volume_in_slab(x, R, nodes[e], nodes[e + 1]), 0.0)
        P.append(alpha)
        E.append(e)
        V.append(vol)
    P, E, V = np.concatenate(P), np.concatenate(E), np.concatenate(V)
    total = np.bincount(P, weights=V, minlength=Np)
    keep = V > 0.0
    P, E, V = P[keep], E[keep], V[keep]
    return P, E, c[P] * V / total[P]


def homogenized_inertia(layout: Layout, m: float, Ip: float) -> tuple[np.ndarray, np.ndarray]:
    """(M_e, J_e) of every element (Ne,): the mass and rotary inertia of the spheres (each of
    mass ``m``, rotary inertia ``Ip``) that ⟨m^e⟩ homogenises (`homogenized_share`); zero in B̄."""
    Ne = layout.n_elements
    _, e, s = homogenized_share(layout)
    share = np.bincount(e, weights=s, minlength=Ne) if Ne else np.zeros(0)
    return m * share, Ip * share


def homogenized_mass(layout: Layout, m: float, Ip: float, lumped: bool = False) -> np.ndarray:
    """⟨m^e⟩ (Ne, 7, 7) in the nodal dof order: the homogenised M_e, J_e (`homogenized_inertia`)
    as a uniform line density spread by the element's shape functions, i.e. eqs. 42-48 with
    ρA h → M_e and ρ(I + Aj) h → J_e (module docstring); ``lumped``: its row sums."""
    M, J = homogenized_inertia(layout, m, Ip)
    out = np.zeros((M.size, 7, 7))
    for dofs, block, amount in ((U_DOFS, LINEAR_BLOCK, M), (V_DOFS, QUADRATIC_BLOCK, M), (T_DOFS, LINEAR_BLOCK, J)):
        idx = np.array(dofs)
        out[:, idx[:, None], idx[None, :]] = amount[:, None, None] * block
    return row_sum_lumped(out) if lumped else out


@dataclass
class MassModel:
    """The partitioned masses of a scene: ``particle`` (Np, 3) the weighted mass of every
    particle dof (m, m, I_p times its weight), ``dofs`` (Ne, 7) and ``blocks`` (Ne, 7, 7) the
    weighted element masses, and the unweighted ones for reference.  Built for a rank's part
    (`mass_model`'s ``part``), the arrays hold the particles p0 … and elements e0 … of the part
    only; ``nP``, ``nD``, `fe_times`, `times` and `total` are the whole scene's (serial)."""

    layout: Layout
    particle: np.ndarray
    dofs: np.ndarray
    blocks: np.ndarray
    particle_unweighted: np.ndarray
    blocks_unweighted: np.ndarray
    #: (m, m, I_p) of one sphere (every sphere's, unweighted; zeros without spheres)
    sphere: np.ndarray = None
    #: the first particle and element of the arrays (a rank's part, `system.operators.rank_part`; 0: all)
    p0: int = 0
    e0: int = 0

    @property
    def nP(self) -> int:
        return self.particle.size

    @property
    def nD(self) -> int:
        return 4 * self.dofs.shape[0] + 3 if self.dofs.shape[0] else 0

    def fe_times(self, V) -> np.ndarray:
        """M_w V for an FE vector V (nD,), element by element."""
        if not self.nD:
            return np.zeros(0)
        f = np.einsum("eab,eb->ea", self.blocks, np.asarray(V, dtype=float)[self.dofs])
        return np.bincount(self.dofs.ravel(), weights=f.ravel(), minlength=self.nD)

    def times(self, v_logical, nP: int, nD: int) -> np.ndarray:
        """The physical mass times a logical velocity (P and Ď blocks; Z gets 0)."""
        out = np.zeros(np.size(v_logical))
        out[:nP] = self.particle.ravel() * v_logical[:nP]
        if nD:
            out[nP:nP + nD] = self.fe_times(v_logical[nP:nP + nD])
        return out

    def total(self) -> dict:
        """Total translational mass (u and v) and rotary inertia (θ) of the partition (kg, kg,
        kg·m²): Σ weighted particle masses + Σ weighted element masses (a rigid motion's)."""
        out = {}
        for c, (name, loc) in enumerate((("u", U_DOFS), ("v", V_DOFS), ("theta", T_DOFS))):
            idx = np.array(loc)
            fe = float(self.blocks[:, idx[:, None], idx[None, :]].sum()) if self.blocks.size else 0.0
            out[name] = float(self.particle[:, c].sum()) + fe
        return out


def mass_model(layout: Layout, radius: float | None, rho_de: float, section: MicropolarSection | None,
               rho_fe: float, rhat: float = 0.0, lumped: bool = False, part=None) -> MassModel:
    """The `MassModel` of a layout: spheres of ``radius`` and density ``rho_de``, the rod of
    ``section`` and density ``rho_fe`` (consistent or ``lumped`` element mass), kinetic-energy
    factor ``rhat`` (r̂, eqs. 110-113): element blocks r̂⟨m^e⟩ + w_e m^e (`homogenized_mass`,
    `element_mass_weights`).  ``part`` (`system.operators.RankPart`): the arrays of its
    particles and elements only (a rank's; None: every one)."""
    Np, Ne = layout.n_particles, layout.n_elements
    m = Ip = 0.0
    if Np:
        m, Ip = sphere_mass(radius, rho_de)
    sphere = np.array([m, m, Ip])
    if part is not None:
        return _part_mass_model(layout, part, sphere, section, rho_fe, rhat, lumped)
    mp = np.zeros((Np, 3))
    if Np:
        mp[:] = (m, m, Ip)
    me = element_mass(section, layout.h, rho_fe, lumped) if Ne else np.zeros((0, 7, 7))
    wp = particle_mass_weights(layout, rhat) if Np else np.zeros(0)
    blocks = me * element_mass_weights(layout, rhat)[:, None, None] if Ne else me
    if Ne and Np and rhat != 0.0:
        blocks = blocks + rhat * homogenized_mass(layout, m, Ip, lumped)
    return MassModel(layout, mp * wp[:, None], element_dofs(Ne), blocks, mp, me, sphere)


def _part_mass_model(layout: Layout, part, sphere, section, rho_fe, rhat, lumped) -> MassModel:
    """`mass_model` for a rank's part (particles p0 … p1 − 1, elements e0 … e1 − 1): every
    number the one of the whole scene's model (each is particle- or element-wise; the weights
    and the homogenised masses are computed on the whole layout, then cut)."""
    (p0, p1), (e0, e1) = part.particles, part.elements
    Np, Ne = layout.n_particles, layout.n_elements
    mp = np.zeros((p1 - p0, 3))
    mp[:] = sphere
    wp = particle_mass_weights(layout, rhat, (p0, p1)) if Np else np.zeros(0)
    me = element_mass(section, layout.h_in(e0, e1), rho_fe, lumped) if Ne else np.zeros((0, 7, 7))
    blocks = me * element_mass_weights(layout, rhat, (e0, e1))[:, None, None] if Ne else me
    if Ne and Np and rhat != 0.0:
        blocks = blocks + rhat * homogenized_mass(layout, sphere[0], sphere[2], lumped)[e0:e1]
    dofs = 4 * np.arange(e0, e1)[:, None] + np.arange(7)[None, :]
    return MassModel(layout, mp * wp[:, None], dofs, blocks, mp, me, sphere, p0, e0)


def augmented_mass_triplets(dm, mass: MassModel, G: Triplets) -> Triplets:
    """M_aug in the logical numbering of x = [P, Ď, Z] (module docstring): the inertial force
    of each particle dof at the rows its contact force reaches (``system.contactmap._targets``),
    M_w Ď̈ at the rows K_w Ď reaches.  Rows without mass (ghost, fixed, prescribed, clamped)
    get none: they are the algebraic constraints of the augmented system.  With a part's
    masses (`mass_model`'s ``part``) the triplets of its particles and elements: every row of
    the rank whole (its part holds every particle and element that reaches its rows)."""

    rows, cols, vals = [], [], []
    if dm.Np:
        mp = mass.particle.ravel()
        q0, q1 = 3 * mass.p0, 3 * mass.p0 + mp.size  # (a rank's part: its particles' dofs only)
        span = None if (q0, q1) == (0, dm.nP) else (q0, q1)
        if dm.Ne and G.rows.size:
            tp, tr, tw = _targets(dm, G, span)
        else:
            tp = dm.free_particle_dofs(span)
            tr, tw = tp, np.ones(tp.size)
        if (q0, q1) != (0, dm.nP):
            inside = (tp >= q0) & (tp < q1)
            tp, tr, tw = tp[inside], tr[inside], tw[inside]
        mt = mp[tp - q0]
        keep = mt != 0.0
        rows.append(tr[keep])
        cols.append(tp[keep])
        vals.append((tw * mt)[keep])
    if dm.Ne:
        r = np.broadcast_to(mass.dofs[:, :, None], mass.blocks.shape).ravel()
        c = np.broadcast_to(mass.dofs[:, None, :], mass.blocks.shape).ravel()
        v = mass.blocks.ravel()
        nz = v != 0.0
        r, c, v = r[nz], c[nz], v[nz]
        role = dm.fe_role_of(r)
        free = role == FE_FREE
        rows.append(dm.fe_index(r[free]))
        cols.append(dm.fe_index(c[free]))
        vals.append(v[free])
        hat = role == FE_PRESCRIBED
        rows.append(dm.z_index_of_fe(r[hat]))
        cols.append(dm.fe_index(c[hat]))
        vals.append(-v[hat])
        # clamped rows get nothing (algebraic rows k_s Ď)
    if not rows:
        return Triplets.empty()
    return Triplets(np.concatenate(rows).astype(np.int64), np.concatenate(cols).astype(np.int64),
                    np.concatenate(vals))


def particle_regions(layout: Layout, span=None) -> np.ndarray:
    """(Np,) region of each particle's kinetic energy: B^DE, B̂ (free and fixed), B̃ (ghosts);
    ``span`` (a, b): particles a … b − 1 only, by range."""
    role = layout.particle_role if span is None else layout.particle_role_in(*span)
    reg = np.full(role.size, R_DE, dtype=np.int64)
    reg[(role == FREE_HAT) | (role == FIXED)] = R_HAT
    reg[role == GHOST] = R_TILDE
    if not layout.n_elements:
        reg[:] = R_DE
    return reg


__all__ = ["particle_mass_weights", "element_mass_weights", "homogenized_share", "homogenized_inertia",
           "homogenized_mass", "MassModel", "mass_model", "augmented_mass_triplets", "particle_regions"]
