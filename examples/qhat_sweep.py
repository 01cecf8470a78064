"""Sweep the energy factor q̂ of the full overlap (fig. 9 scene) and plot what it changes.

    python examples/qhat_sweep.py [--out qhat_sweep.png]

For q̂ = q̂^u = q̂^v = q̂^θ from 0 to 0.8 it solves the fig9 scene through the Python API and
plots particle 1's axial and transverse displacement and the split of its axial force into
the weighted DE force (1-q̂)F^INT and the projected FE force (eq. 122): at q̂ = 0 the DE
carries everything (fig. 10), at fig. 9's q̂^u = 0.65 the report reads 6.3 / 3.6 kN.  The
figure's title names the scene and its sizes and loads (`figure`).
"""

import argparse

import numpy as np

from mpdem_petsc import solve


def sweep(qs=np.linspace(0.0, 0.8, 9)):  # from q̂ ≈ 0.85 on, contact 4 would need tension (decision VA-1)
    """Rows (q̂, qx₁, qy₁, DE axial force, FE axial force, Newton its) and the parameters of
    the scene solved (the last one's: every row shares them but q̂)."""
    rows, p = [], None
    for q in qs:
        res = solve("fig9", qhat=(q, q, q), load_steps=2, quiet=True)
        rr, p = res.runs[0], res.parameters
        p1 = rr.particles_q[-1, 0]
        rows.append((q, p1[0], p1[1], rr.particles_f_de[-1, 0, 0], rr.particles_f_fe[-1, 0, 0], int(rr.iterations.sum())))
    return np.array(rows, float), p


def figure(rows, p):
    """The matplotlib Figure of a sweep (nothing written): its title says which scene it is."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    r = np.asarray(rows, float)
    fig = Figure(figsize=(10, 4.4), layout="constrained")
    FigureCanvasAgg(fig)
    a, b = fig.subplots(1, 2)
    fig.suptitle(f"scene {p['scene']} (full overlap, §2.4.4): {p['particles']} spheres over {p['elements']} "
                 f"elements, Fx = {p['Fx'] / 1e3:g} kN, Fy = {p['Fy'] / 1e3:g} kN at particle 1 (x = 0); "
                 "q̂ = q̂^u = q̂^v = q̂^θ", fontsize=9)
    a.plot(r[:, 0], r[:, 1] * 1e3, "o-", label="q_x particle 1")
    a.plot(r[:, 0], r[:, 2] * 1e3 * 10, "s-", label="10 × q_y particle 1")
    a.set(xlabel="q̂ (all components)", ylabel="displacement of particle 1 [mm]")
    a.legend()
    b.plot(r[:, 0], r[:, 3] / 1e3, "o-", label="(1-q̂) F^INT (DE)")
    b.plot(r[:, 0], r[:, 4] / 1e3, "s-", label="q̂ BᵀKBQ (projected FE)")
    b.plot(r[:, 0], (r[:, 3] + r[:, 4]) / 1e3, "k--", label="sum = Fx")
    b.set(xlabel="q̂ (all components)", ylabel="axial force on particle 1 [kN]")
    b.legend()
    for ax in (a, b):
        ax.grid(alpha=0.3)
        ax.axvline(0.65, color="0.5", lw=0.8, ls=":")  # the fig9 preset's q̂^u (the report's fig. 9)
        ax.text(0.65, 0.5, "fig. 9's q̂^u = 0.65 ", transform=ax.get_xaxis_transform(), fontsize=7, color="0.35",
                rotation=90, va="center", ha="right")
    return fig


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="qhat_sweep.png")
    args = ap.parse_args()
    rows, p = sweep()
    print("| q̂ | qx₁ [mm] | qy₁ [mm] | DE axial [kN] | FE axial [kN] | Newton its |")
    print("|---:|---:|---:|---:|---:|---:|")
    for q, qx, qy, fde, ffe, its in rows:
        print(f"| {q:.1f} | {qx * 1e3:.4f} | {qy * 1e3:.4f} | {fde / 1e3:.3f} | {ffe / 1e3:.3f} | {int(its)} |")
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return
    figure(rows, p).savefig(args.out, dpi=110)
    print(args.out)


if __name__ == "__main__":
    main()
