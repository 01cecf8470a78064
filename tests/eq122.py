"""An independent extended-precision solve of eq. 122 (full overlap, §2.4.3) and of the string
alone, in difference coordinates (issue 20, item 6).  Tests and bench only.

Shares no operator code with the solver: it reads the scene's *parameters* (the resolved
scene dict: materials, sizes, loads, q̂, q̄) and rebuilds everything else here with numpy —
positions, shape functions, the element's weak form, the L2 projection, the Hertz-Mindlin law
and its tangent, the sparse Jacobian.  Nothing is imported from `mpdem_petsc` but PETSc's
Python binding is used for one thing: the LU solve of the Newton correction.

The equations.  Q are the free spheres' (q_x, q_y, ω) (sphere N, on the clamp, is fixed), D
the FE dofs but the clamped node's, Λ a force on D (Λ = M⁻¹ K_w D eliminates to eq. 122):

    R_Q = Σ_ε (1 - q̂) f_ε(Q) + N Λ - F^EXT            (eq. 122: F_w^DE + B_D̂Qᵀ K_w D̂)
    R_D = k (Nᵀ (N D - Q))       = k (M D - Nᵀ Q)        (eq. 81: D = M⁻¹ Nᵀ Q)
    R_Λ = Nᵀ N Λ - K_w D                                  (K_w: eqs. 54-58, 118 with q̂ q̄)

Difference coordinates: every force is formed from differences of neighbouring unknowns, so
no absolute displacement ever multiplies a rounded coefficient and a rigid translation or a
rigid rotation of any state gives zero force to round-off of the *differences*:

* a contact from δn = q_x^α - q_x^β, δt = q_y^α - q_y^β + R(ω^α + ω^β), ω^α ± ω^β (eqs. 60-66);
* an element from its strains at the two Gauss points (u' = (u2 - u1)/h, γ = v' - θ with v'
  from v2 - v1 and v3 - v1, θ' = (θ2 - θ1)/h), the weak form of eqs. 39-40 integrated
  exactly (every integrand is of degree ≤ 2);
* the projection row of a sphere from its interpolation error written against the element's
  rigid motion r = (u1, v1 + θ1 (x - x1), θ1): e = N (d - r) - (q - r(x^α)), each term a
  difference (N reproduces r exactly, so this is N d - q).

The residual is evaluated in np.longdouble (x86-64: 64-bit mantissa, ε = 1.1e-19) from
extended-precision unknowns; the positions are the scene's float64 centres and nodes (the
data of the problem, taken as exact).  Newton from a closed-form start (the axial overlap of
Fx through every contact, the projection of that q_x, nothing transverse), with the
correction J⁻¹R solved in float64 by PETSc's LU (the unknowns ordered along x, natural
order: the matrix is banded): since the residual is
extended-precision, the iteration is iterative refinement and converges to the root of the
extended-precision residual whatever solves the correction, as long as it contracts.
"""

from __future__ import annotations

import numpy as np

LD = np.longdouble


class Eq122:
    """The full-overlap scene (model "full") or the string alone (model "string") of a
    resolved scene dict ``p`` (`mpdem_petsc.scene.resolve.resolve`), solved at its full load."""

    def __init__(self, p: dict, load_scale: float = 1.0):
        model = p["model"]
        if model not in ("full", "string"):
            raise ValueError(f"eq122 covers the full overlap and the string, not {model!r}")
        self.coupled = model == "full"
        Np = int(p["particles"])
        R = float(p["de_radius"])
        self.Np, self.R = Np, R
        # the data: centres (layouts: x_i = (i - 1) 2R) and equal elements over the mesh
        self.x = 2.0 * R * np.arange(Np, dtype=float)
        E, nu = LD(p["de_E"]), LD(p["de_nu"])
        self.E0 = E / (2 * (1 - nu * nu))
        self.R0 = LD(R) / 2
        mu = E / (2 * (1 + nu))
        self.k0 = 4 * mu / (2 - nu)
        self.k_roll = LD(p["de_B"]) * self.k0 * LD(R) ** LD(2.5)
        self.radius_law, self.moment_law = p["contact_radius"], p["contact_moment"]
        self.F = np.array([p["Fx"], p["Fy"], p["M"]], dtype=LD) * LD(load_scale)
        self.ks = float(p["de_E"]) * R  # a row scale for R_D (any positive number)
        if self.coupled:
            qhat, qbar = np.asarray(p["qhat"], float), np.asarray(p["qbar"], float)
            self.wc = (1 - qhat.astype(LD))  # contact weights (f_x, f_y, f_ω), all in B̂
            self.we = qhat.astype(LD) * qbar.astype(LD)  # element row weights (u, v, θ)
            Ne = int(p["elements"])
            self.nodes = np.linspace(float(p["mesh_start"]), float(p["mesh_end"]), Ne + 1)
            self.Ne = Ne
            fE, fnu, r = LD(p["fe_E"]), LD(p["fe_nu"]), LD(p["fe_radius"])
            lam = fE * fnu / ((1 + fnu) * (1 - 2 * fnu))
            fmu = fE / (2 * (1 + fnu))
            kap = LD(p["fe_kappa"]) * fmu
            gam = LD(p["fe_gamma"]) * LD(p["fe_ell"]) ** 2 * fmu
            pi = LD("3.14159265358979323846264338327950288")
            A, I = pi * r * r, pi * r**4 / 4
            self.EA = (lam + 2 * fmu + kap) * A
            self.GA = (fmu + kap) * A
            self.DI = (lam + 2 * fmu + kap) * I + gam * A
            self.KA = (kap if p["beam_form"] == "seed" else fmu + kap) * A
            if abs(self.nodes[-1] - self.x[-1]) > 1e-9 * max(1.0, abs(self.x[-1])):
                raise ValueError("full overlap: the last sphere must sit on the clamp")
            self._setup_fe()
        else:
            self.wc = np.ones(3, dtype=LD)
            self.Ne = 0
        self.nQ = 3 * (Np - 1)
        self.nD = 4 * self.Ne  # every FE dof but the clamped node's three
        self.n = self.nQ + 2 * self.nD
        self.order = self._spatial_order()

    def _spatial_order(self):
        """A permutation of the unknowns by position along x (ties: Λ, then D, then Q), so
        that LU in that order eliminates neighbours first (the matrix is banded)."""
        pos = [np.repeat(self.x[:-1], 3)]
        kind = [np.full(self.nQ, 2)]
        if self.coupled:
            X = np.empty(self.nD)
            for k in range(3):
                X[k::4] = self.nodes[:-1]
            X[3::4] = 0.5 * (self.nodes[:-1] + self.nodes[1:])
            pos += [X, X]
            kind += [np.ones(self.nD), np.zeros(self.nD)]
        pos, kind = np.concatenate(pos), np.concatenate(kind)
        return np.lexsort((np.arange(pos.size), kind, pos))  # slot → unknown

    # ---------------------------------------------------------------- geometry of the FE
    def _setup_fe(self):
        nodes, Ne = self.nodes, self.Ne
        xs = self.x[:-1]  # the free spheres (the last is fixed on the clamp)
        e = np.clip(np.searchsorted(nodes, xs, side="right") - 1, 0, Ne - 1)
        x1 = nodes[e].astype(LD)
        h = nodes[e + 1].astype(LD) - x1
        t = (xs.astype(LD) - x1) / h  # (x - x1)/h = (1 + ξ)/2
        xi = 2 * t - 1
        self.pe, self.pt, self.ph, self.pdx = e, t, h, xs.astype(LD) - x1
        self.Nu = np.stack([1 - t, t])  # N^u = N^θ (eq. 52), corners 1, 2
        self.Nv = np.stack([xi * (xi - 1) / 2, xi * (xi + 1) / 2, 1 - xi * xi])  # eq. 53: 1, 2, middle
        self.h = nodes[1:].astype(LD) - nodes[:-1].astype(LD)
        # element dofs: corner a → 4a + (u, v, θ), middle of e → 4e + 3 (nodal order)
        self.edofs = 4 * np.arange(Ne)[:, None] + np.arange(7)[None, :]  # u1 v1 θ1 v3 u2 v2 θ2

    # ---------------------------------------------------------------- unknowns
    def split(self, x):
        """(P (Np, 3) with the fixed sphere's zeros, d (4 Ne + 3) with the clamp's zeros, Λ)."""
        P = np.zeros((self.Np, 3), dtype=x.dtype)
        P[:-1] = x[: self.nQ].reshape(-1, 3)
        d = np.zeros(self.nD + 3 if self.coupled else 0, dtype=x.dtype)
        lam = np.zeros_like(d)
        if self.coupled:
            d[: self.nD] = x[self.nQ : self.nQ + self.nD]
            lam[: self.nD] = x[self.nQ + self.nD :]
        return P, d, lam

    # ---------------------------------------------------------------- the contact law (60-66)
    def contact(self, P):
        """(δn, δt, ω^α+ω^β, ω^α-ω^β) and the forces (6, Nc) from differences of P."""
        a, b = P[:-1], P[1:]
        dn = a[:, 0] - b[:, 0]
        ws = a[:, 2] + b[:, 2]
        wd = a[:, 2] - b[:, 2]
        dt = (a[:, 1] - b[:, 1]) + LD(self.R) * ws if P.dtype == LD else (a[:, 1] - b[:, 1]) + self.R * ws
        return dn, dt, ws, wd

    def forces(self, P):
        dn, dt, ws, wd = self.contact(P)
        if np.any(dn <= 0):
            return None
        sq = np.sqrt(dn)
        a = sq if self.radius_law == "seed" else np.sqrt(self.R0) * sq
        fx = LD(4) / 3 * self.E0 * np.sqrt(self.R0) * dn * sq
        fy = self.k0 * a * dt
        Rl = LD(self.R)
        if self.moment_law == "seed":
            fa = self.k_roll * ws + Rl * fy
            fb = -fa
        else:
            fa = self.k_roll * wd + Rl * fy
            fb = -self.k_roll * wd + Rl * fy
        return np.stack([fx, fy, fa, -fx, -fy, fb])

    def contact_tangent(self, P):
        """(Nc, 6, 6) ∂f/∂(q^α, q^β) of `forces` (chain rule through δn, δt, ω sums)."""
        dn, dt, ws, wd = (np.asarray(v, dtype=float) for v in self.contact(P))
        R = self.R
        E0, R0, k0, kr = float(self.E0), float(self.R0), float(self.k0), float(self.k_roll)
        sq = np.sqrt(dn)
        a = sq if self.radius_law == "seed" else np.sqrt(R0) * sq
        da = 0.5 / sq if self.radius_law == "seed" else 0.5 * np.sqrt(R0) / sq
        g_dn = np.array([1.0, 0, 0, -1.0, 0, 0])
        g_dt = np.array([0, 1.0, R, 0, -1.0, R])
        g_ws = np.array([0, 0, 1.0, 0, 0, 1.0])
        g_wd = np.array([0, 0, 1.0, 0, 0, -1.0])
        dfx = (2 * E0 * np.sqrt(R0) * sq)[:, None] * g_dn
        dfy = (k0 * da * dt)[:, None] * g_dn + (k0 * a)[:, None] * g_dt
        if self.moment_law == "seed":
            dfa = kr * g_ws + R * dfy
            dfb = -dfa
        else:
            dfa = kr * g_wd + R * dfy
            dfb = -kr * g_wd + R * dfy
        return np.stack([dfx, dfy, dfa, -dfx, -dfy, dfb], axis=1)

    # ---------------------------------------------------------------- the element (39-40, 54-58)
    def element_forces(self, d):
        """(Ne, 7) K_w d element by element, from the element's strains (module docstring)."""
        de = d[self.edofs]
        u1, v1, t1, v3, u2, v2, t2 = de.T
        one = LD(1) if d.dtype == LD else 1.0
        h = self.h if d.dtype == LD else self.h.astype(float)
        EA, GA, DI, KA = (c if d.dtype == LD else float(c) for c in (self.EA, self.GA, self.DI, self.KA))
        wu, wv, wt = (c if d.dtype == LD else float(c) for c in self.we)
        g = np.zeros(de.shape, dtype=d.dtype)
        N_ax = EA * (u2 - u1) / h
        g[:, 0] = -wu * N_ax
        g[:, 4] = wu * N_ax
        m = DI * (t2 - t1) / h
        g[:, 2] = -wt * m
        g[:, 6] = wt * m
        g3 = one / np.sqrt(3 * one)
        for xg in (-g3, g3):  # 2-point Gauss, weight 1, dx = (h/2) dξ
            dv = (2 / h) * ((xg + one / 2) * (v2 - v1) - 2 * xg * (v3 - v1))  # v' (eq. 53)
            th = t1 + (1 + xg) / 2 * (t2 - t1)
            gam = dv - th
            s = wv * (h / 2) * GA * gam
            s = s * (2 / h)  # B^v = (2/h)[ξ - ½, ξ + ½, -2ξ] on (v1, v2, v3)
            g[:, 1] += (xg - one / 2) * s
            g[:, 5] += (xg + one / 2) * s
            g[:, 3] += (-2 * xg) * s
            c = -wt * (h / 2) * KA * gam  # κ_θ A (θ - v')
            g[:, 2] += (1 - xg) / 2 * c
            g[:, 6] += (1 + xg) / 2 * c
        return g

    def _scatter(self, vals, rows, n):
        out = np.zeros(n, dtype=vals.dtype)
        np.add.at(out, rows.ravel(), vals.ravel())
        return out

    def interpolation_error(self, P, d):
        """(3, Np-1) N d - q at every free sphere, against the element's rigid motion."""
        e, t, h, dx = self.pe, self.pt, self.ph, self.pdx
        D = d[self.edofs[e]]
        u1, v1, t1, v3, u2, v2, t2 = D.T
        q = P[:-1]
        N2v, N3v = self.Nv[1], self.Nv[2]
        eu = t * (u2 - u1) - (q[:, 0] - u1)
        ev = N2v * ((v2 - v1) - t1 * h) + N3v * ((v3 - v1) - t1 * (h / 2)) - ((q[:, 1] - v1) - t1 * dx)
        et = t * (t2 - t1) - (q[:, 2] - t1)
        return np.stack([eu, ev, et])

    def interpolate(self, lam):
        """(3, Np-1) N Λ at every free sphere (Λ a force: no rigid motion to remove)."""
        L = lam[self.edofs[self.pe]]
        Nu, Nv = self.Nu, self.Nv
        return np.stack([Nu[0] * L[:, 0] + Nu[1] * L[:, 4],
                         Nv[0] * L[:, 1] + Nv[1] * L[:, 5] + Nv[2] * L[:, 3],
                         Nu[0] * L[:, 2] + Nu[1] * L[:, 6]])

    def transpose(self, c):
        """Nᵀ c for per-sphere values c (3, Np-1): onto the 4 Ne + 3 FE dofs."""
        rows = self.edofs[self.pe]
        Nu, Nv = self.Nu, self.Nv
        v = np.stack([Nu[0] * c[0], Nv[0] * c[1], Nu[0] * c[2], Nv[2] * c[1], Nu[1] * c[0], Nv[1] * c[1],
                      Nu[1] * c[2]], axis=1)
        return self._scatter(v, rows, 4 * self.Ne + 3)

    # ---------------------------------------------------------------- residual
    def residual(self, x):
        """R(x) in extended precision (module docstring); None outside the Hertz domain."""
        x = np.asarray(x, dtype=LD)
        P, d, lam = self.split(x)
        f = self.forces(P)
        if f is None:
            return None
        w = np.concatenate([self.wc, self.wc])
        f = f * w[:, None]
        rP = np.zeros((self.Np, 3), dtype=LD)
        rP[:-1] += f[0:3].T
        rP[1:] += f[3:6].T
        if self.coupled:
            rP[:-1] += self.interpolate(lam).T
        rP[0] -= self.F
        out = [rP[:-1].ravel()]
        if self.coupled:
            rD = LD(self.ks) * self.transpose(self.interpolation_error(P, d))
            g = self._scatter(self.element_forces(d), self.edofs, 4 * self.Ne + 3)
            rL = self.transpose(self.interpolate(lam)) - g
            out += [rD[: self.nD], rL[: self.nD]]
        return np.concatenate(out)

    # ---------------------------------------------------------------- Jacobian
    def jacobian_triplets(self, x):
        """(rows, cols, vals) of ∂R/∂x at x, float64 (own assembly, duplicates to be summed)."""
        P, _, _ = self.split(np.asarray(x, dtype=LD))
        Nc = self.Np - 1
        nQ = self.nQ
        k = self.contact_tangent(P) * np.concatenate([self.wc, self.wc]).astype(float)[None, :, None]
        dofs = np.concatenate([3 * np.arange(Nc)[:, None] + np.arange(3), 3 * np.arange(1, Nc + 1)[:, None]
                               + np.arange(3)], axis=1)  # (Nc, 6) particle dofs
        rr = np.broadcast_to(dofs[:, :, None], k.shape).ravel()
        cc = np.broadcast_to(dofs[:, None, :], k.shape).ravel()
        vv = k.ravel()
        keep = (rr < nQ) & (cc < nQ)  # the fixed sphere's dofs are not unknowns
        rows, cols, vals = [rr[keep]], [cc[keep]], [vv[keep]]
        del rr, cc, vv, k, keep
        if self.coupled:
            nD = self.nD
            # N: sphere dof (3α + c) × FE dof
            e = self.pe
            ed = self.edofs[e]
            Nu, Nv = self.Nu.astype(float), self.Nv.astype(float)
            a3 = 3 * np.arange(Nc)
            Nr = np.concatenate([a3, a3, a3 + 1, a3 + 1, a3 + 1, a3 + 2, a3 + 2])
            Nc_ = np.concatenate([ed[:, 0], ed[:, 4], ed[:, 1], ed[:, 5], ed[:, 3], ed[:, 2], ed[:, 6]])
            Nv_ = np.concatenate([Nu[0], Nu[1], Nv[0], Nv[1], Nv[2], Nu[0], Nu[1]])
            ok = Nc_ < nD
            Nr, Nc_, Nv_ = Nr[ok], Nc_[ok], Nv_[ok]
            # M = NᵀN: pairs of entries of the same sphere row
            order = np.argsort(Nr, kind="stable")
            Nr, Nc_, Nv_ = Nr[order], Nc_[order], Nv_[order]
            start = np.searchsorted(Nr, Nr, side="left")
            stop = np.searchsorted(Nr, Nr, side="right")
            Mr, Mc, Mv = [], [], []
            for j in range(3):
                idx = start + j
                ok = idx < stop
                Mr.append(Nc_[ok])
                Mc.append(Nc_[idx[ok]])
                Mv.append(Nv_[ok] * Nv_[idx[ok]])
            Mr, Mc, Mv = np.concatenate(Mr), np.concatenate(Mc), np.concatenate(Mv)
            oD, oL = nQ, nQ + nD
            rows += [Nr, oD + Nc_, oD + Mr, oL + Mr]
            cols += [oL + Nc_, Nr, oD + Mc, oL + Mc]
            vals += [Nv_, -self.ks * Nv_, self.ks * Mv, Mv]
            # -K_w: columns of the element force map, one local unit vector at a time
            for j in range(7):
                unit = np.zeros(4 * self.Ne + 3)
                g = None
                cj = self.edofs[:, j]
                # the j-th column of every element's stiffness at once (elements do not share
                # a local dof j... they share corners: evaluate even and odd elements apart)
                for parity in (0, 1):
                    sel = np.arange(parity, self.Ne, 2)
                    unit[:] = 0.0
                    unit[cj[sel]] = 1.0
                    g = self.element_forces(unit)[sel]  # (n_sel, 7)
                    r = self.edofs[sel]
                    c = np.broadcast_to(cj[sel][:, None], r.shape)
                    ok = (r < nD) & (c < nD)
                    rows.append(oL + r[ok])
                    cols.append(oD + c[ok])
                    vals.append(-g[ok])
        return np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)

    # ---------------------------------------------------------------- start and Newton
    def start(self):
        """The closed-form start: every contact at the overlap of Fx, q_x summed from the
        clamp, its projection on the mesh, nothing transverse."""
        Fx = float(self.F[0])
        dn = (3 * Fx / (4 * float(self.E0) * np.sqrt(float(self.R0)))) ** (2.0 / 3.0)
        x = np.zeros(self.n, dtype=LD)
        qx = dn * np.arange(self.Np - 1, 0, -1, dtype=float)
        x[0 : self.nQ : 3] = qx
        if self.coupled:
            # u at the nodes: the same linear field (N reproduces it), v = θ = 0
            d = np.zeros(4 * self.Ne + 3)
            xe = self.x[-1]
            d[0::4] = dn * (xe - self.nodes) / (2 * self.R)
            x[self.nQ : self.nQ + self.nD] = d[: self.nD]
        return x

    def _matrix(self, trip, slot):
        """A PETSc AIJ matrix (rows and columns in the spatial order ``slot``) of triplets,
        duplicates summed, built as CSR with numpy (a few bytes an entry: PETSc's COO
        maps cost ~16 more); returns it and the arrays it is made on."""
        from petsc4py import PETSc

        n = self.n
        rows, cols, vals = trip
        trip.clear()  # (the only references left are these names: each goes when used)
        key = slot[rows]
        del rows
        key *= n
        key += slot[cols]
        del cols
        order = np.argsort(key)
        key = key[order]
        vals = vals[order]
        del order
        first = np.empty(key.size, dtype=bool)
        first[0] = True
        np.not_equal(key[1:], key[:-1], out=first[1:])
        starts = np.flatnonzero(first)
        del first
        data = np.add.reduceat(vals, starts)
        del vals
        key = key[starts]
        del starts
        r = key // n
        indices = (key - r * n).astype(PETSc.IntType)
        del key
        indptr = np.zeros(n + 1, dtype=PETSc.IntType)
        np.cumsum(np.bincount(r, minlength=n), out=indptr[1:])
        del r
        A = PETSc.Mat().createAIJWithArrays((n, n), (indptr, indices, data), comm=PETSc.COMM_SELF)
        A.assemble()
        return A, (indptr, indices, data)

    def solve(self, x0=None, max_iterations: int = 40, solver: str | None = None):
        """Newton / iterative refinement from ``x0`` (default `start`).  Returns the state
        (np.longdouble) and the residual norms (∞-norm over ‖F‖) of the iterations."""
        from petsc4py import PETSc

        x = self.start() if x0 is None else np.array(x0, dtype=LD)
        Fn = float(np.max(np.abs(self.F.astype(float))))
        norms = []
        A = None
        ksp = PETSc.KSP().create(comm=PETSc.COMM_SELF)
        ksp.setType("preonly")
        pc = ksp.getPC()
        pc.setType("lu")
        packages = solver or "petsc"
        pc.setFactorSolverType(packages)
        if packages == "petsc":
            pc.setFactorOrdering("natural")  # on the spatial order (`_spatial_order`)
        slot = np.empty(self.n, dtype=np.int64)
        slot[self.order] = np.arange(self.n)  # unknown → slot
        best = np.inf
        stall = 0
        try:
            for it in range(max_iterations):
                r = self.residual(x)
                rn = float(np.max(np.abs(r))) / Fn
                norms.append(rn)
                if rn < 0.5 * best:
                    stall = 0
                else:
                    stall += 1
                best = min(best, rn)
                if stall >= 2 and rn < 1e-12:
                    break
                if A is None or rn > 1e-7:  # near the root the last factorization is kept
                    ksp.reset()  # (frees the last factor before the next matrix is built)
                    if A is not None:
                        A.destroy()
                    A, keep = self._matrix(list(self.jacobian_triplets(x)), slot)
                    ksp.setOperators(A)
                    pc.setType("lu")
                    pc.setFactorSolverType(packages)
                    if packages == "petsc":
                        pc.setFactorOrdering("natural")
                b, dx = A.createVecLeft(), A.createVecRight()
                b.setArray(r.astype(float)[self.order])
                ksp.solve(b, dx)
                if ksp.getConvergedReason() < 0:
                    raise RuntimeError(f"eq122: the LU solve of the correction failed ({ksp.getConvergedReason()})")
                step = np.empty(self.n, dtype=LD)
                step[self.order] = dx.getArray()
                b.destroy()
                dx.destroy()
                # keep every overlap positive (the Hertz domain): a damped step if needed
                lam = LD(1)
                for _ in range(30):
                    trial = x - lam * step
                    if self.residual(trial) is not None:
                        break
                    lam /= 2
                x = trial
        finally:
            ksp.destroy()
            if A is not None:
                A.destroy()
        return x, norms

    # ---------------------------------------------------------------- in the project's terms
    def fields(self, x):
        """The solution as the project reports it: particles (Np, 3) and FE dofs (4 Ne + 3,
        node-major u, v, θ, middle v), np.longdouble, fixed and clamped dofs zero."""
        P, d, _ = self.split(np.asarray(x, dtype=LD))
        return P, d
