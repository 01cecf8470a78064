"""Figures from results files, as the report draws them (figs. 4, 8-13).

    python -m mpdem_petsc.plot results/fig9.h5 [more.h5 ...]    → results/fig9.png …

Per file: q_x, q_y, ω along x for the particles and u, v, θ for the FE nodes (final step);
force–displacement of particle 1 and node 1 over the load path; for coupled scenes the
force split of particle 1 (weighted DE force and projected FE force, eq. 122).  A fig4
file shows the force–displacement curves of every mesh.  Needs matplotlib (extra `plot`).
"""

from __future__ import annotations

import json
import sys

import numpy as np


def _curves(ax_u, ax_v, g, label, style="-"):
    load = g["steps/load"][()]
    if "particles" in g:
        q = g["particles/q"][()]
        ax_u.plot(q[:, 0, 0] * 1e3, load[:, 0] / 1e3, "o" + style, ms=3, label=f"{label} particle 1")
        ax_v.plot(q[:, 0, 1] * 1e3, load[:, 1] / 1e3, "o" + style, ms=3, label=f"{label} particle 1")
    if "fe" in g:
        d = g["fe/d"][()]
        ax_u.plot(d[:, 0, 0] * 1e3, load[:, 0] / 1e3, "s--", ms=3, label=f"{label} node 1")
        ax_v.plot(d[:, 0, 1] * 1e3, load[:, 1] / 1e3, "s--", ms=3, label=f"{label} node 1")


def plot_file(path, out=None):
    import h5py
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = out or path.rsplit(".", 1)[0] + ".png"
    with h5py.File(path, "r") as h:
        scene = h.attrs["scene"]
        model = json.loads(h.attrs["parameters"]).get("model", scene)
        if model == "fig4":
            fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
            for name in h["runs"]:
                _curves(a1, a2, h["runs"][name], name[2:] + " el.")
            a1.set(xlabel="u at x = 0 [mm]", ylabel="Fx [kN]", title="axial")
            a2.set(xlabel="v at x = 0 [mm]", ylabel="Fy [kN]", title="transverse (Fx held)")
            for a in (a1, a2):
                a.legend(fontsize=7)
                a.grid(alpha=0.3)
            fig.suptitle("fig. 4: micropolar mixed FE, force vs displacement of node 1")
        else:
            fig, ax = plt.subplots(2, 3, figsize=(14, 7))
            names = ["q_x / u [mm]", "q_y / v [mm]", "ω / θ [mrad]"]
            scale = [1e3, 1e3, 1e3]
            if "particles" in h:
                xp = h["particles/x"][()] * 100
                q = h["particles/q"][-1]
                role = h["particles/role"][()]
                for k in range(3):
                    ax[0, k].plot(xp, q[:, k] * scale[k], "o-", ms=4, label="DE particles")
                    gh = role == 2
                    if gh.any():
                        ax[0, k].plot(xp[gh], q[gh, k] * scale[k], "x", color="k", ms=8, label="ghosts")
            if "fe" in h:
                xn = h["fe/x"][()] * 100
                d = h["fe/d"][-1]
                for k in range(3):
                    ax[0, k].plot(xn, d[:, k] * scale[k], "s--", ms=5, label="FE nodes")
            for k in range(3):
                ax[0, k].set(xlabel="x [cm]", ylabel=names[k])
                ax[0, k].legend(fontsize=7)
                ax[0, k].grid(alpha=0.3)
            _curves(ax[1, 0], ax[1, 1], h, "")
            ax[1, 0].set(xlabel="axial displacement [mm]", ylabel="Fx [kN]")
            ax[1, 1].set(xlabel="transverse displacement [mm]", ylabel="Fy [kN]")
            for a in ax[1, :2]:
                a.legend(fontsize=7)
                a.grid(alpha=0.3)
            a = ax[1, 2]
            if "particles" in h:
                fde = h["particles/f_de"][()][:, 0]
                ffe = h["particles/f_fe"][()][:, 0]
                load = h["steps/load"][()]
                s = np.arange(load.shape[0]) + 1
                a.plot(s, fde[:, 0] / 1e3, "o-", label="particle 1 DE (1-q̂)F_INT, x")
                a.plot(s, ffe[:, 0] / 1e3, "s-", label="particle 1 projected FE, x")
                a.plot(s, fde[:, 1] / 1e3, "o:", label="particle 1 DE, y")
                a.plot(s, ffe[:, 1] / 1e3, "s:", label="particle 1 projected FE, y")
                a.set(xlabel="load step", ylabel="force [kN]", title="force split (eq. 122)")
                a.legend(fontsize=7)
                a.grid(alpha=0.3)
            fig.suptitle(f"{scene}: final state (top), load path (bottom)")
        fig.tight_layout()
        fig.savefig(out, dpi=110)
        plt.close(fig)
    return out


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        sys.stderr.write("usage: python -m mpdem_petsc.plot FILE.h5 [FILE.h5 ...]\n")
        return 2
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        sys.stderr.write("mpdem_petsc.plot: error: matplotlib is not installed (pip install '.[plot]')\n")
        return 2
    for path in argv:
        print(plot_file(path))
    return 0


if __name__ == "__main__":
    sys.exit(main())
