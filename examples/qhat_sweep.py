"""Sweep the energy factor q̂ of the full overlap (fig. 9 scene) and plot what it changes.

    python examples/qhat_sweep.py [--out qhat_sweep.png]

For q̂ = q̂^u = q̂^v = q̂^θ from 0 to 0.8 it solves the fig9 scene through the Python API and
plots particle 1's axial and transverse displacement and the split of its axial force into
the weighted DE force (1-q̂)F^INT and the projected FE force (eq. 122): at q̂ = 0 the DE
carries everything (fig. 10), at fig. 9's q̂^u = 0.65 the report reads 6.3 / 3.6 kN.
"""

import argparse

import numpy as np

from mpdem_petsc import solve


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="qhat_sweep.png")
    args = ap.parse_args()
    qs = np.linspace(0.0, 0.8, 9)  # from q̂ ≈ 0.85 on, contact 4 would need tension (README)
    rows = []
    for q in qs:
        rr = solve("fig9", qhat=(q, q, q), load_steps=2, quiet=True).runs[0]
        p1 = rr.particles_q[-1, 0]
        rows.append((q, p1[0], p1[1], rr.particles_f_de[-1, 0, 0], rr.particles_f_fe[-1, 0, 0], int(rr.iterations.sum())))
    print("| q̂ | qx₁ [mm] | qy₁ [mm] | DE axial [kN] | FE axial [kN] | Newton its |")
    print("|---:|---:|---:|---:|---:|---:|")
    for q, qx, qy, fde, ffe, its in rows:
        print(f"| {q:.1f} | {qx * 1e3:.4f} | {qy * 1e3:.4f} | {fde / 1e3:.3f} | {ffe / 1e3:.3f} | {its} |")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    r = np.array(rows)
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    a.plot(r[:, 0], r[:, 1] * 1e3, "o-", label="q_x particle 1")
    a.plot(r[:, 0], r[:, 2] * 1e3 * 10, "s-", label="10 × q_y particle 1")
    a.set(xlabel="q̂ (all components)", ylabel="displacement [mm]")
    a.legend()
    b.plot(r[:, 0], r[:, 3] / 1e3, "o-", label="(1-q̂) F^INT (DE)")
    b.plot(r[:, 0], r[:, 4] / 1e3, "s-", label="q̂ BᵀKBQ (projected FE)")
    b.plot(r[:, 0], (r[:, 3] + r[:, 4]) / 1e3, "k--", label="sum = Fx")
    b.set(xlabel="q̂", ylabel="axial force on particle 1 [kN]")
    b.legend()
    for ax in (a, b):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(args.out)


if __name__ == "__main__":
    main()
