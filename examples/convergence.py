"""Convergence study of the micropolar mixed element against the exact cantilever (§2.2.4).

    python examples/convergence.py [--form seed|symmetric]

Prints a markdown table: tip errors of u, v, θ, L2 errors of u, v, θ and observed rates for
meshes of 2, 5, 10, 20, 40, 80 elements (§2.2.4 parameters, Fx = Fy = 1 kN).
"""

import argparse

import numpy as np

from mpdem_petsc import solve
from mpdem_petsc.model.element import shape_u, shape_v
from mpdem_petsc.model.exact import CantileverSolution
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.scene.runs import section_of

MESHES = (2, 5, 10, 20, 40, 80)


def l2_errors(ex, nodes, D, npts=5):
    """L2 errors of u, v, θ by Gauss quadrature on every element (vectorized)."""
    xg, wg = np.polynomial.legendre.leggauss(npts)
    a, b = nodes[:-1], nodes[1:]
    h = b - a
    x = 0.5 * (a + b)[:, None] + 0.5 * h[:, None] * xg[None, :]
    Nu, Nv = shape_u(xg), shape_v(xg)
    u = D[0::4][:, None]
    u_h = u[:-1] * Nu[None, :, 0] + u[1:] * Nu[None, :, 1]
    t = D[2::4][:, None]
    t_h = t[:-1] * Nu[None, :, 0] + t[1:] * Nu[None, :, 1]
    v = D[1::4]
    vm = D[3::4]
    v_h = v[:-1, None] * Nv[None, :, 0] + v[1:, None] * Nv[None, :, 1] + vm[:, None] * Nv[None, :, 2]
    w = 0.5 * h[:, None] * wg[None, :]
    err = lambda fh, f: float(np.sqrt(np.sum(w * (fh - f) ** 2)))  # noqa: E731
    return err(u_h, ex.u(x)), err(v_h, ex.v(x)), err(t_h, ex.theta(x))


def study(form="seed"):
    p = resolve("beam", dict(beam_form=form))
    ex = CantileverSolution(section_of(p), p["mesh_end"] - p["mesh_start"], p["Fx"], p["Fy"], p["M"], form)
    rows = []
    for ne in MESHES:
        res = solve("beam", elements=ne, load_steps=1, beam_form=form)
        rr = res.runs[0]
        D = rr.fe_dofs[-1]
        nodes = rr.layout.nodes
        tip = (D[0] - ex.u(0.0), D[1] - ex.v(0.0), D[2] - ex.theta(0.0))
        rows.append((ne, nodes[1] - nodes[0], tip, l2_errors(ex, nodes, D)))
    return ex, rows


def rates(rows, k, which):
    out = [float("nan")]
    for (n0, h0, t0, l0), (n1, h1, t1, l1) in zip(rows[:-1], rows[1:]):
        e0 = abs((t0 if which == "tip" else l0)[k])
        e1 = abs((t1 if which == "tip" else l1)[k])
        out.append(np.log(e0 / e1) / np.log(h0 / h1) if e0 > 0 and e1 > 0 else float("nan"))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--form", default="seed", choices=("seed", "symmetric"))
    ap.add_argument("--plot", default=None, help="write the convergence figure (PNG) here")
    args = ap.parse_args()
    form = args.form
    ex, rows = study(form)
    rt = rates(rows, 1, "tip")
    rv, rth = rates(rows, 1, "l2"), rates(rows, 2, "l2")
    print(f"form {form}: exact tip v = {ex.v(0.0):.6e} m, tip θ = {ex.theta(0.0):.6e} rad, tip u = {ex.u(0.0):.6e} m")
    print("| Ne | tip u err | tip v err | rate | tip θ err | L2 u | L2 v | rate | L2 θ | rate |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for i, (ne, h, tip, l2) in enumerate(rows):
        print(f"| {ne} | {tip[0]:.1e} | {tip[1]:.3e} | {rt[i]:.3f} | {tip[2]:.1e} | {l2[0]:.1e} | {l2[1]:.3e} | {rv[i]:.3f} | {l2[2]:.3e} | {rth[i]:.3f} |")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        h = np.array([r[1] for r in rows])
        # relative errors (one dimensionless axis): the tip error over |v(0)|, an L2 error over
        # the exact field's L2 norm on [0, L] (Gauss, 200 points)
        xg, wg = np.polynomial.legendre.leggauss(200)
        L = float(rows[0][1]) * MESHES[0]
        xq, wq = 0.5 * L * (xg + 1.0), 0.5 * L * wg
        nv, nt = (float(np.sqrt(np.sum(wq * f(xq) ** 2))) for f in (ex.v, ex.theta))
        tip = [abs(r[2][1]) / abs(ex.v(0.0)) for r in rows]
        fig, ax = plt.subplots(figsize=(6, 4.2))
        ax.loglog(h * 100, [r[3][1] / nv for r in rows], "s-", label="v: ‖v_h - v‖ / ‖v‖ (L2)")
        ax.loglog(h * 100, [r[3][2] / nt for r in rows], "^-", ms=4, label="θ: ‖θ_h - θ‖ / ‖θ‖ (L2)")
        # (the tip error nearly equals θ's: open markers on top, so neither hides the other)
        ax.loglog(h * 100, tip, "o--", ms=9, mfc="none", mew=1.5, label="tip v: |v_h(0) - v(0)| / |v(0)|",
                  zorder=3)
        ax.loglog(h * 100, tip[0] * (h / h[0]) ** 2, "k:", label="slope 2")
        ax.set_xticks(h * 100)
        ax.set_xticklabels([f"{x:g}" for x in h * 100])
        ax.minorticks_off()
        ax.set(xlabel="element length h [cm] (L = 20 cm)", ylabel="relative error",
               title=f"mixed micropolar element ({form} form), cantilever of §2.2.4")
        ax.legend()
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
        print(args.plot)


if __name__ == "__main__":
    main()
