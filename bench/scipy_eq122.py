"""A plain scipy.sparse solve of eq. 122 (full overlap, §2.4.3): the baseline of bench part l
(issue 22).  Float64 throughout, Newton with a fresh Jacobian and a fresh sparse LU
(`scipy.sparse.linalg.splu`, SuperLU with its default COLAMD ordering) every iteration, along
the report's load path (Fx in ``load_steps`` increments, then Fy with Fx held).

    python bench/scipy_eq122.py solve N [NE] [LOAD_STEPS] [ANSWER.npz]
        solves the scene of `python -m mpdem_petsc -scene full -particles N -elements NE
        -load_steps LOAD_STEPS` (NE default (N - 1) / 5, LOAD_STEPS default the preset's) and
        prints one line "SCIPY {json}" (set-up and solve seconds, Newton iterations, final
        residuals); with ANSWER.npz it saves the answer of every load step there.
    python bench/scipy_eq122.py compare ANSWER.npz RESULTS.h5
        prints "COMPARE {json}": for every field (qx, qy, ω of every particle; u, v, θ, v_mid of
        every node) the largest difference of every recorded load step, relative to the
        field's largest magnitude in the results file; it refuses files of another scene.

Nothing is imported from `mpdem_petsc`, not even at run time: the scene's parameters are read
from the preset file (mpdem_petsc/scene/presets/full.toml, data) with the sizes given, the
geometry is §2.4.3's (sphere i at (i - 1) 2R, sphere N on the clamp, Ne equal elements over
[0, x_N]).  The formulation is tests/eq122.py's (itself independent of the solver): unknowns
x = [Q, D, Λ] — Q the free spheres' (q_x, q_y, ω) (sphere N is fixed), D the FE dofs but the
clamped node's, Λ a force on D —

    R_Q = Σ_ε (1 - q̂) f_ε(Q) + N Λ - F^EXT
    R_D = k_s (Nᵀ (N D - Q))
    R_Λ = Nᵀ N Λ - K_w D                              (K_w: eqs. 54-58, 118 with q̂ q̄)

every force from differences of neighbouring unknowns (a contact from δn, δt, ω sums; an
element from its strains; an interpolation error against the element's rigid motion), here
in float64 (tests/eq122.py evaluates the same residual in np.longdouble).  Everything is
vectorised numpy; the Jacobian is assembled as COO triplets (the linear part once, the
contacts' 6 × 6 tangents every iteration) and converted to CSR by scipy.
"""

from __future__ import annotations

import json
import os
import sys
import time
import tomllib

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

HERE = os.path.dirname(os.path.abspath(__file__))
PRESET = os.path.join(os.path.dirname(HERE), "mpdem_petsc", "scene", "presets", "full.toml")
FIELDS = ("qx", "qy", "omega", "u", "v", "theta", "v_mid")


def scene(N: int, Ne: int | None = None, load_steps: int | None = None) -> dict:
    """The preset's parameters (flattened) with N spheres, Ne elements over [0, x_N]."""
    with open(PRESET, "rb") as f:
        t = tomllib.load(f)
    p = {k: v for sec in ("loads", "fe", "de", "coupling") for k, v in t.get(sec, {}).items()}
    p.update(particles=int(N), elements=int(Ne if Ne else (N - 1) // 5))
    if load_steps:
        p["load_steps"] = int(load_steps)
    p["mesh_start"], p["mesh_end"] = 0.0, 2.0 * p["de_radius"] * (N - 1)
    return p


class FullOverlap:
    """Eq. 122 of scene ``p`` in float64: residual, Jacobian, Newton along the load path."""

    def __init__(self, p: dict):
        N, Ne, R = p["particles"], p["elements"], float(p["de_radius"])
        self.N, self.Ne, self.R = N, Ne, R
        self.x = 2.0 * R * np.arange(N)
        E, nu = p["de_E"], p["de_nu"]
        self.E0, self.R0 = E / (2 * (1 - nu * nu)), R / 2
        self.k0 = 4 * (E / (2 * (1 + nu))) / (2 - nu)
        self.kr = p["de_B"] * self.k0 * R**2.5
        self.seed_radius, self.seed_moment = p["contact_radius"] == "seed", p["contact_moment"] == "seed"
        self.ks = E * R  # the scale of the R_D rows
        qhat = np.asarray(p["qhat"], float)
        self.wc = 1.0 - qhat
        self.we = qhat * np.asarray(p["qbar"], float)
        fE, fnu, r = p["fe_E"], p["fe_nu"], p["fe_radius"]
        lam, mu = fE * fnu / ((1 + fnu) * (1 - 2 * fnu)), fE / (2 * (1 + fnu))
        kap, gam = p["fe_kappa"] * mu, p["fe_gamma"] * p["fe_ell"] ** 2 * mu
        A, I = np.pi * r * r, np.pi * r**4 / 4
        self.EA, self.GA = (lam + 2 * mu + kap) * A, (mu + kap) * A
        self.DI = (lam + 2 * mu + kap) * I + gam * A
        self.KA = (kap if p["beam_form"] == "seed" else mu + kap) * A
        self.nodes = np.linspace(p["mesh_start"], p["mesh_end"], Ne + 1)
        self.h = np.diff(self.nodes)
        self.nQ, self.nD = 3 * (N - 1), 4 * Ne
        self.n = self.nQ + 2 * self.nD
        # each free sphere's element and its local coordinate
        xs = self.x[:-1]
        e = np.clip(np.searchsorted(self.nodes, xs, side="right") - 1, 0, Ne - 1)
        self.pe, self.ph, self.pdx = e, self.h[e], xs - self.nodes[e]
        t = self.pdx / self.ph
        xi = 2 * t - 1
        self.pt = t
        self.Nu = np.stack([1 - t, t])
        self.Nv = np.stack([xi * (xi - 1) / 2, xi * (xi + 1) / 2, 1 - xi * xi])
        # element dofs u1 v1 θ1 v3 u2 v2 θ2: corner a at 4a + (0, 1, 2), the middle of e at 4e + 3
        self.edofs = 4 * np.arange(Ne)[:, None] + np.arange(7)[None, :]
        self.F = np.array([p["Fx"], p["Fy"], p["M"]], float)
        self.J_lin = self._linear_jacobian()

    # ------------------------------------------------------------------ pieces of the residual
    def split(self, x):
        P = np.zeros((self.N, 3))
        P[:-1] = x[: self.nQ].reshape(-1, 3)
        d = np.zeros(self.nD + 3)
        lam = np.zeros(self.nD + 3)
        d[: self.nD] = x[self.nQ : self.nQ + self.nD]
        lam[: self.nD] = x[self.nQ + self.nD :]
        return P, d, lam

    def kinematics(self, P):
        a, b = P[:-1], P[1:]
        ws = a[:, 2] + b[:, 2]
        return a[:, 0] - b[:, 0], a[:, 1] - b[:, 1] + self.R * ws, ws, a[:, 2] - b[:, 2]

    def contact_forces(self, P):
        """(6, N - 1) forces on (α, β) of every contact, or None if an overlap is ≤ 0."""
        dn, dt, ws, wd = self.kinematics(P)
        if np.any(dn <= 0):
            return None
        sq = np.sqrt(dn)
        a = sq if self.seed_radius else np.sqrt(self.R0) * sq
        fx = 4.0 / 3.0 * self.E0 * np.sqrt(self.R0) * dn * sq
        fy = self.k0 * a * dt
        if self.seed_moment:
            fa = self.kr * ws + self.R * fy
            fb = -fa
        else:
            fa = self.kr * wd + self.R * fy
            fb = -self.kr * wd + self.R * fy
        return np.stack([fx, fy, fa, -fx, -fy, fb])

    def contact_tangent(self, P):
        """(N - 1, 6, 6): ∂(forces on α, β)/∂(q^α, q^β)."""
        dn, dt, _, _ = self.kinematics(P)
        R, sq = self.R, np.sqrt(dn)
        a = sq if self.seed_radius else np.sqrt(self.R0) * sq
        da = 0.5 / sq if self.seed_radius else 0.5 * np.sqrt(self.R0) / sq
        g_dn = np.array([1.0, 0, 0, -1.0, 0, 0])
        g_dt = np.array([0, 1.0, R, 0, -1.0, R])
        g_w = np.array([0, 0, 1.0, 0, 0, 1.0]) if self.seed_moment else np.array([0, 0, 1.0, 0, 0, -1.0])
        dfx = (2 * self.E0 * np.sqrt(self.R0) * sq)[:, None] * g_dn
        dfy = (self.k0 * da * dt)[:, None] * g_dn + (self.k0 * a)[:, None] * g_dt
        dfa = self.kr * g_w + R * dfy
        dfb = -dfa if self.seed_moment else -self.kr * g_w + R * dfy
        return np.stack([dfx, dfy, dfa, -dfx, -dfy, dfb], axis=1)

    def element_forces(self, de):
        """(Ne, 7) K_w d of every element from its element dofs ``de`` (Ne, 7): strains at two
        Gauss points (exact: every integrand is of degree ≤ 2)."""
        u1, v1, t1, v3, u2, v2, t2 = de.T
        h = self.h
        wu, wv, wt = self.we
        g = np.zeros(de.shape)
        n_ax = self.EA * (u2 - u1) / h
        g[:, 0], g[:, 4] = -wu * n_ax, wu * n_ax
        m = self.DI * (t2 - t1) / h
        g[:, 2], g[:, 6] = -wt * m, wt * m
        for xg in (-1 / np.sqrt(3.0), 1 / np.sqrt(3.0)):
            dv = (2 / h) * ((xg + 0.5) * (v2 - v1) - 2 * xg * (v3 - v1))
            gam = dv - (t1 + (1 + xg) / 2 * (t2 - t1))
            s = wv * self.GA * gam  # (h/2) GA γ · (2/h)
            g[:, 1] += (xg - 0.5) * s
            g[:, 5] += (xg + 0.5) * s
            g[:, 3] += -2 * xg * s
            c = -wt * (h / 2) * self.KA * gam
            g[:, 2] += (1 - xg) / 2 * c
            g[:, 6] += (1 + xg) / 2 * c
        return g

    def interpolation_error(self, P, d):
        """(3, N - 1) N d - q at every free sphere, written against the element's rigid motion."""
        u1, v1, t1, v3, u2, v2, t2 = d[self.edofs[self.pe]].T
        q, t, h, dx = P[:-1], self.pt, self.ph, self.pdx
        eu = t * (u2 - u1) - (q[:, 0] - u1)
        ev = self.Nv[1] * ((v2 - v1) - t1 * h) + self.Nv[2] * ((v3 - v1) - t1 * (h / 2)) - ((q[:, 1] - v1) - t1 * dx)
        et = t * (t2 - t1) - (q[:, 2] - t1)
        return np.stack([eu, ev, et])

    def interpolate(self, lam):
        L = lam[self.edofs[self.pe]]
        Nu, Nv = self.Nu, self.Nv
        return np.stack([Nu[0] * L[:, 0] + Nu[1] * L[:, 4], Nv[0] * L[:, 1] + Nv[1] * L[:, 5] + Nv[2] * L[:, 3],
                         Nu[0] * L[:, 2] + Nu[1] * L[:, 6]])

    def transpose(self, c):
        """Nᵀ c of per-sphere values c (3, N - 1) onto the 4 Ne + 3 FE dofs."""
        Nu, Nv = self.Nu, self.Nv
        v = np.stack([Nu[0] * c[0], Nv[0] * c[1], Nu[0] * c[2], Nv[2] * c[1], Nu[1] * c[0], Nv[1] * c[1],
                      Nu[1] * c[2]], axis=1)
        return np.bincount(self.edofs[self.pe].ravel(), v.ravel(), minlength=self.nD + 3)

    def residual(self, x, load):
        P, d, lam = self.split(x)
        f = self.contact_forces(P)
        if f is None:
            return None
        f *= np.tile(self.wc, 2)[:, None]
        rP = np.zeros((self.N, 3))
        rP[:-1] += f[:3].T
        rP[1:] += f[3:].T
        rP[:-1] += self.interpolate(lam).T
        rP[0] -= load
        rD = self.ks * self.transpose(self.interpolation_error(P, d))
        g = np.bincount(self.edofs.ravel(), self.element_forces(d[self.edofs]).ravel(), minlength=self.nD + 3)
        rL = self.transpose(self.interpolate(lam)) - g
        return np.concatenate([rP[:-1].ravel(), rD[: self.nD], rL[: self.nD]])

    # ------------------------------------------------------------------ Jacobian
    def _linear_jacobian(self):
        """The constant blocks: N (R_Q by Λ), -k_s Nᵀ and k_s M (R_D), M and -K_w (R_Λ)."""
        nQ, nD, nF = self.nQ, self.nD, self.nD + 3
        a3 = 3 * np.arange(self.N - 1)
        ed = self.edofs[self.pe]
        rows = np.concatenate([a3, a3, a3 + 1, a3 + 1, a3 + 1, a3 + 2, a3 + 2])
        cols = np.concatenate([ed[:, 0], ed[:, 4], ed[:, 1], ed[:, 5], ed[:, 3], ed[:, 2], ed[:, 6]])
        vals = np.concatenate([self.Nu[0], self.Nu[1], self.Nv[0], self.Nv[1], self.Nv[2], self.Nu[0], self.Nu[1]])
        Nm = sp.csr_matrix((vals, (rows, cols)), shape=(nQ, nF))[:, :nD]
        M = (Nm.T @ Nm).tocsr()
        # K_w column by column: the element force of a unit local dof j
        Kr, Kc, Kv = [], [], []
        for j in range(7):
            unit = np.zeros((self.Ne, 7))
            unit[:, j] = 1.0
            Kr.append(self.edofs)
            Kc.append(np.broadcast_to(self.edofs[:, j : j + 1], (self.Ne, 7)))
            Kv.append(self.element_forces(unit))
        K = sp.csr_matrix((np.concatenate(Kv).ravel(), (np.concatenate(Kr).ravel(), np.concatenate(Kc).ravel())),
                          shape=(nF, nF))[:nD, :nD]
        return sp.bmat([[None, None, Nm], [-self.ks * Nm.T, self.ks * M, None], [None, -K, M]], format="csr")

    def jacobian(self, x):
        P, _, _ = self.split(x)
        k = self.contact_tangent(P) * np.tile(self.wc, 2)[None, :, None]
        c = np.arange(self.N - 1)
        dofs = np.concatenate([3 * c[:, None] + np.arange(3), 3 * (c + 1)[:, None] + np.arange(3)], axis=1)
        rr = np.broadcast_to(dofs[:, :, None], k.shape).ravel()
        cc = np.broadcast_to(dofs[:, None, :], k.shape).ravel()
        keep = (rr < self.nQ) & (cc < self.nQ)  # the fixed sphere's dofs are no unknowns
        Jc = sp.csr_matrix((k.ravel()[keep], (rr[keep], cc[keep])), shape=(self.n, self.n))
        return self.J_lin + Jc

    # ------------------------------------------------------------------ Newton
    def start(self, Fx):
        """Every contact at the overlap of Fx, q_x summed from the clamp, its projection."""
        dn = (3 * Fx / (4 * self.E0 * np.sqrt(self.R0))) ** (2.0 / 3.0)
        x = np.zeros(self.n)
        x[0 : self.nQ : 3] = dn * np.arange(self.N - 1, 0, -1)
        d = np.zeros(self.nD + 3)
        d[0::4] = dn * (self.x[-1] - self.nodes) / (2 * self.R)
        x[self.nQ : self.nQ + self.nD] = d[: self.nD]
        return x

    def newton(self, x, load, max_iterations=40):
        """Newton from x at ``load``: until ‖R‖∞ ≤ 1e-13 ‖F‖∞, or once it is below 1e-6 ‖F‖∞
        (the quadratic phase) and stops halving: the float64 floor of the residual, which grows
        with N (≈ 3e-11 at 10⁴, 3e-10 at 10⁵, 3e-9 at 10⁶).  A step that would open a contact
        is halved."""
        Fn = float(np.max(np.abs(load)))
        best, its = np.inf, 0
        r = self.residual(x, load)
        for its in range(max_iterations + 1):
            rn = float(np.max(np.abs(r))) / Fn
            if rn <= 1e-13 or (rn <= 1e-6 and rn > 0.5 * best):
                break
            best = min(best, rn)
            if its == max_iterations:
                raise RuntimeError(f"Newton did not converge: ‖R‖/‖F‖ = {rn:.2e}")
            dx = splu(self.jacobian(x).tocsc()).solve(r)
            step = 1.0
            for _ in range(40):
                trial = x - step * dx
                rt = self.residual(trial, load)
                if rt is not None:
                    break
                step /= 2
            x, r = trial, rt
        return x, its, rn

    def solve(self, steps):
        """The load path (Fx in ``steps`` increments, then Fy and M with Fx held): the state,
        iterations and final ‖R‖/‖F‖ of every step."""
        Fx, Fy, M = self.F
        path = [np.array([Fx * k / steps, 0.0, 0.0]) for k in range(1, steps + 1)]
        if Fy != 0.0 or M != 0.0:
            path += [np.array([Fx, Fy * k / steps, M * k / steps]) for k in range(1, steps + 1)]
        x = self.start(path[0][0])
        out = []
        for load in path:
            x, its, rn = self.newton(x, load)
            out.append((load, x.copy(), its, rn))
        return out

    def fields(self, x):
        """Particles (N, 3) and FE dofs (4 Ne + 3: node-major u, v, θ, middle v), zeros on the
        fixed sphere and the clamp."""
        P, d, _ = self.split(x)
        return P, d


def solve_main(argv):
    N = int(argv[0])
    Ne = int(argv[1]) if len(argv) > 1 and int(argv[1]) > 0 else None
    steps = int(argv[2]) if len(argv) > 2 and int(argv[2]) > 0 else None
    t0 = time.perf_counter()
    p = scene(N, Ne, steps)
    prob = FullOverlap(p)
    t1 = time.perf_counter()
    res = prob.solve(int(p["load_steps"]))
    t2 = time.perf_counter()
    if len(argv) > 3:
        P = np.stack([prob.fields(x)[0] for _, x, _, _ in res])
        D = np.stack([prob.fields(x)[1] for _, x, _, _ in res])
        np.savez(argv[3], load=np.stack([r[0] for r in res]), P=P, D=D,
                 parameters=json.dumps(p))
    print("SCIPY" + json.dumps(dict(N=N, elements=p["elements"], load_steps=p["load_steps"], unknowns=prob.n,
                                    setup=t1 - t0, solve=t2 - t1, its=[r[2] for r in res],
                                    residual=[r[3] for r in res])), flush=True)


def field_split(P, D):
    """The seven fields of a state: P (N, 3), D (4 Ne + 3, node-major u, v, θ, middle v)."""
    return dict(qx=P[:, 0], qy=P[:, 1], omega=P[:, 2], u=D[0::4], v=D[1::4], theta=D[2::4], v_mid=D[3::4])


def compare_main(argv):
    """Differences of the scipy answer (npz) against an mpdem_petsc results file, per field and
    recorded load step, relative to the field's largest magnitude in the results file."""
    import h5py

    a = np.load(argv[0])
    p = json.loads(str(a["parameters"]))
    with h5py.File(argv[1], "r") as f:
        q = f["particles/q"][:]
        d = f["fe/d"][:]
        vm = f["fe/v_mid"][:]
        load = f["steps/load"][:]
        theirs = json.loads(f.attrs["parameters"])
    def same(a, b):
        if isinstance(a, str) or isinstance(b, str):
            return a == b
        return np.allclose(np.asarray(a, float), np.asarray(b, float), rtol=1e-14, atol=0)

    bad = [k for k, v in p.items() if k in theirs and not same(theirs[k], v)]
    if bad or q.shape[1] != p["particles"] or vm.shape[1] != p["elements"]:
        raise SystemExit(f"compare: another scene ({bad or 'sizes'})")
    if load.shape != a["load"].shape or not np.allclose(load, a["load"], rtol=1e-12):
        raise SystemExit(f"compare: other load steps ({load.tolist()} against {a['load'].tolist()})")
    per_step = []
    for s in range(load.shape[0]):
        Dm = np.zeros_like(a["D"][s])
        Dm[0::4], Dm[1::4], Dm[2::4] = d[s][:, 0], d[s][:, 1], d[s][:, 2]
        Dm[3::4] = vm[s]
        mine, ref = field_split(a["P"][s], a["D"][s]), field_split(q[s], Dm)
        per_step.append({k: float(np.max(np.abs(mine[k] - ref[k])) / max(np.max(np.abs(ref[k])), 1e-300))
                         for k in FIELDS})
    worst = {k: max(e[k] for e in per_step) for k in FIELDS}
    print("COMPARE" + json.dumps(dict(per_step=per_step, max=worst, final=per_step[-1])))


if __name__ == "__main__":
    {"solve": solve_main, "compare": compare_main}[sys.argv[1]](sys.argv[2:])
