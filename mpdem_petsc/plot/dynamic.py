"""Figures of a dynamic results file (-dynamics): the x–t picture and the energies.

    x–t       a space–time colour map of the velocity along the string and the rod (the
              packet's component: vx for u, vy for v, ω for theta): the spheres where there
              are spheres, the FE corner nodes beyond them; the region bounds as lines
    energies  kinetic energy and elastic energy above the preload's tangent plane (the
              energy of the motion, `system.energy.Energies.potential_excess`) of each model, their
              sum, the dissipated energy, against time (absolute values on the axis, no
              offset, from zero: round-off cannot look like a falling energy)
    regions   the energy of the motion (T + U above the preload) per region (B^DE, B̂, B̃,
              B̄): how a packet enters, crosses and leaves the overlap

`python -m mpdem_petsc.plot FILE.h5` draws these for a dynamic file (`plot.static.figure`).
"""

from __future__ import annotations

import json

import numpy as np

from mpdem_petsc.io.pieces import open_results
from mpdem_petsc.plot.figure import new_figure

_COMPONENT = {"u": (0, "axial velocity", "m/s"), "v": (1, "transverse velocity", "m/s"),
              "theta": (2, "rotation rate", "rad/s")}
_REGIONS = ("B$^{DE}$", "B̂", "B̃", "B̄")
_MODELS_WITH_REGIONS = ("full", "partial", "wave")  # the coupled scenes: their bounds are drawn


def read(path) -> dict:
    """The arrays the figures need from a dynamic results file."""

    with open_results(path) as h:
        if "time" not in h:
            raise ValueError(f"{path}: not a dynamic results file (no /time)")
        r = {"params": json.loads(h.attrs["parameters"]), "scene": h.attrs["scene"], "t": h["time"][()],
             "complete": bool(h.attrs["complete"])}
        for key, ds in (("p_x", "particles/x"), ("p_v", "particles/v"), ("fe_x", "fe/x"), ("fe_v", "fe/v"),
                        ("fe_region", "fe/region")):
            r[key] = h[ds][()] if ds in h else None
        e = h["energy"]
        for model in ("DE", "FE"):
            for kind in ("kinetic", "potential", "external_work", "dissipated", "potential_excess"):
                r[f"{model}_{kind}"] = e[model][kind][()]
        r["kinetic_by_region"] = e["kinetic_by_region"][()]
        r["excess_by_region"] = e["potential_excess_by_region"][()]
        r["balance"] = e["balance"][()]
    return r


def line_field(r, comp: int):
    """(x, field (T, n)): the spheres' values, then the FE nodes beyond the last sphere."""
    xs, fs = [], []
    if r["p_x"] is not None:
        xs.append(r["p_x"])
        fs.append(r["p_v"][:, :, comp])
    if r["fe_x"] is not None:
        beyond = r["fe_x"] > (r["p_x"][-1] if r["p_x"] is not None else -np.inf)
        xs.append(r["fe_x"][beyond])
        fs.append(r["fe_v"][:, beyond, comp])
    return np.concatenate(xs), np.concatenate(fs, axis=1)


def _bounds(r):
    """x of the region bounds (mesh start, B̂/B̃ and B̃/B̄ nodes) that lie inside the picture."""
    p = r["params"]
    out = []
    if r["fe_x"] is not None and r["p_x"] is not None:
        for k in ("mesh_start", "hat_end", "tilde_end"):
            if p.get(k) is not None and p["model"] in _MODELS_WITH_REGIONS:
                out.append(float(p[k]))
    return sorted(set(out))


def _spans(r):
    """[(x0, x1, name)] of the regions along the picture: B^DE before the mesh, then B̂, B̃,
    B̄ between the bounds (empty regions left out)."""
    b = _bounds(r)
    if not b:
        return []
    x, _ = line_field(r, 0)
    edges = [float(x[0])] + b + [float(x[-1])]
    names = ("B$^{DE}$", "B̂", "B̃", "B̄")[: len(edges) - 1] if len(b) == 3 else ("B$^{DE}$", "B̂", "B̄")[: len(edges) - 1]
    return [(a, c, n) for a, c, n in zip(edges[:-1], edges[1:], names) if c > a]


def _what(r) -> str:
    """What the picture runs along: the string, the rod, or both."""
    has_p, has_fe = r["p_x"] is not None, r["fe_x"] is not None
    if not has_p:
        return "the rod"
    if not has_fe:
        return "the string"
    if bool(np.any(r["fe_x"] > r["p_x"][-1])):
        return "the string, then the rod beyond it"
    return "the string (the rod under it: its spheres' values)"


def mark_regions(ax, r):
    """The region bounds as dashed lines and the regions' names just above the axes."""
    from matplotlib.transforms import blended_transform_factory

    tr = blended_transform_factory(ax.transData, ax.transAxes)
    for xb in _bounds(r):
        ax.axvline(xb * 100, color="0.3", lw=0.8, ls="--")
    lo, hi = ax.get_xlim()
    for a, c, name in _spans(r):
        a, c = max(a * 100, lo), min(c * 100, hi)
        if c - a > 0.06 * (hi - lo):  # (a region too narrow to name here is named in the zoom)
            ax.text(0.5 * (a + c), 1.01, name, transform=tr, ha="center", va="bottom", fontsize=7, color="0.25",
                    clip_on=False)


def draw_xt(ax, r, comp=None):
    """The x–t picture on ``ax``; returns the image (for a colour bar)."""
    comp = _COMPONENT.get(r["params"].get("pulse", "u"), _COMPONENT["u"]) if comp is None else comp
    x, f = line_field(r, comp[0])
    t = r["t"]
    lim = float(np.max(np.abs(f))) or 1.0
    im = ax.pcolormesh(x * 100, t * 1e3, f, cmap="RdBu_r", vmin=-lim, vmax=lim, shading="nearest",
                       rasterized=True)
    ax.set(xlabel="x [cm]", ylabel="t [ms]")
    ax.set_title(f"{comp[1]} [{comp[2]}]\nalong {_what(r)}", pad=14 if _bounds(r) else None)
    return im


def draw_energies(ax, r):
    """The wave's energies per model (kinetic, elastic above the preload's tangent plane), their
    sum and the dissipation, on an axis from zero without an offset."""
    t = r["t"] * 1e3
    total = np.zeros_like(t)
    for model, c in (("DE", "C0"), ("FE", "C1")):
        T, U = r[f"{model}_kinetic"], r[f"{model}_potential_excess"]
        total += T + U
        if np.any(T) or np.any(U):
            ax.plot(t, T, color=c, label=f"kinetic {model}")
            ax.plot(t, U, color=c, ls="--", label=f"elastic {model}")
    ax.plot(t, total, "k", lw=1.2, label="T + U")
    diss = r["DE_dissipated"] + r["FE_dissipated"]
    if np.any(diss):
        ax.plot(t, diss, "k:", lw=1, label="dissipated")
    ax.set(xlabel="t [ms]", ylabel="energy [J]")
    ax.set_title("energies of the motion\n(elastic: above the preload's tangent plane)", fontsize=9)
    ax.set_ylim(bottom=min(0.0, float(np.min(total))), top=1.4 * max(float(np.max(total)), 1e-300))
    ax.ticklabel_format(axis="y", style="sci", scilimits=(0, 0), useOffset=False)  # a scale, never an offset
    ax.legend(fontsize=6, loc="upper center", ncol=3, framealpha=0.9)
    ax.grid(alpha=0.3)


def draw_regions(ax, r):
    t = r["t"] * 1e3
    e = r["kinetic_by_region"] + r["excess_by_region"]
    for k, name in enumerate(_REGIONS):
        if np.any(e[:, k]):
            ax.plot(t, e[:, k], label=name)
    ax.set(xlabel="t [ms]", ylabel="energy [J]", title="energy of the motion\nby region")
    ax.set_ylim(min(0.0, float(np.min(e))), 1.1 * max(float(np.max(e)), 1e-300))  # from zero: round-off stays flat
    ax.ticklabel_format(axis="y", style="sci", scilimits=(0, 0), useOffset=False)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)


def overlap_window(r):
    """(x0, x1, t0, t1) [m, s] around the overlap of a coupled scene (B̂ and B̃, and twice their
    width on either side, within the picture) and the first visit of the motion's energy to
    the mesh regions; None where there is no overlap or it is the whole picture (a full
    overlap: a zoom would repeat the picture)."""
    b = _bounds(r)
    if not b or r["fe_x"] is None:
        return None
    x, _ = line_field(r, 0)
    width = 2.0 * (b[-1] - b[0]) if b[-1] > b[0] else r["fe_x"][-1] - b[0]  # the overlap, twice
    e = (r["kinetic_by_region"] + r["excess_by_region"])[:, 1:].sum(axis=1)
    t = r["t"]
    on = np.nonzero(e > 0.02 * e.max())[0] if e.max() > 0 else np.zeros(0, int)
    if on.size:
        k1 = on[0] + int(np.argmax(np.diff(on) > 1)) if np.any(np.diff(on) > 1) else on[-1]
        pad = 0.3 * (t[k1] - t[on[0]]) + 1e-30
        t0, t1 = max(t[0], t[on[0]] - pad), min(t[-1], t[k1] + pad)
    else:
        t0, t1 = t[0], t[-1]
    if not t1 > t0:  # (one frame in the mesh: the whole run)
        t0, t1 = t[0], t[-1]
    if b[0] <= float(x[0]):
        return None  # a full overlap: no B^DE before it, the overlap is the whole picture
    x0, x1 = max(b[0] - width, float(x[0])), min(b[-1] + width, float(x[-1]))  # never beyond the picture
    return x0, x1, t0, t1


def figure(path, figsize=(14, 4.6), zoom: bool = True):
    """The matplotlib Figure of a dynamic results file (nothing is written); with ``zoom`` and
    a coupled scene, a second x–t picture of the overlap."""

    r = read(path)
    win = overlap_window(r) if zoom else None
    fig = new_figure(figsize)
    axes = fig.subplots(1, 4 if win else 3, width_ratios=[1.3, 1.1, 1, 1] if win else [1.3, 1, 1])
    im = draw_xt(axes[0], r)
    mark_regions(axes[0], r)
    fig.colorbar(im, ax=axes[0], shrink=0.9)
    if win:
        draw_xt(axes[1], r)
        axes[1].set_xlim(win[0] * 100, win[1] * 100)
        axes[1].set_ylim(win[2] * 1e3, win[3] * 1e3)
        mark_regions(axes[1], r)
        axes[1].set_title("zoom on the overlap", pad=14)
    draw_energies(axes[-2], r)
    draw_regions(axes[-1], r)
    p = r["params"]
    fig.suptitle(f"{r['scene']}: dynamics ({p.get('pulse', 'none')} packet"
                 f"{', preloaded' if p.get('preload') else ''})" + ("" if r["complete"] else " — INCOMPLETE"))
    return fig


__all__ = ["read", "line_field", "draw_xt", "draw_energies", "draw_regions", "mark_regions",
           "overlap_window", "figure"]
