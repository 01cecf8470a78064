"""Figures from results files, as the report draws them (figs. 4, 8-13).

    python -m mpdem_petsc.plot results/fig9.h5 [more.h5 ...]    → results/fig9.png …

`figure(path)` returns the matplotlib Figure of a results file without writing anything
(rendered with the Agg canvas, no pyplot state); `plot_file(path)` writes it as a PNG.

Per file, top row: q_x, q_y, ω of the particles and u, v, θ of the FE nodes along x (last
recorded step; ghosts marked ×; in a partial overlap the regions B̂, B̃, B̄ shaded and named
above the panel).  The FE field between the nodes is drawn with its shape functions
(`fe_field`: u, θ linear, v quadratic with the middle node, eqs. 52-53), so that the
ghosts, which carry it, sit on the curve.  Legends sit above the data.  Bottom
row: force against displacement over the load path, from the unloaded state (0, 0), for the
loaded particle 1 and for the FE node the report compares it with, each labelled with its position (the first FE node is at
x = 0 in a full overlap, at the start of the mesh, x = 4 cm, in §2.4.4's partial overlap,
where the particle at the same position is drawn too).  Coupled full-overlap scenes (figs. 9
and 10) get a third panel, the force split of eq. 122: particle 1's weighted DE force and
projected FE force, which add up to the applied load.  Where a closed form exists (the
cantilever of §2.2: beam, fig4, the rod of fig8; the glued string: string, the string of
fig8) it is drawn as "exact".  fig4 shows the force–displacement curves of every mesh,
ordered by the number of elements.  A file whose run did not complete (attribute
``complete`` false) is titled "incomplete: N of M steps".  Needs matplotlib (extra `plot.static`).
"""

from __future__ import annotations

import json

import numpy as np

from mpdem_petsc.io.pieces import open_results
from mpdem_petsc.model.element import shape_u, shape_v
from mpdem_petsc.model.exact import CantileverSolution, StringSolution
from mpdem_petsc.plot.dynamic import figure as dynamic_figure
from mpdem_petsc.plot.figure import new_figure
from mpdem_petsc.scene.runs import law_of, section_of

__all__ = ["planned_targets", "steps_reached", "read_results", "fe_field", "figure"]

_REGION_STYLE = {0: ("B$^{DE}$", "tab:blue"), 1: ("B̂", "tab:green"), 2: ("B̃", "tab:orange"),
                 3: ("B̄", "tab:gray")}  # open window, full overlap, partial overlap, continuum
_EXACT = dict(color="k", lw=1.2, zorder=5)  # drawn over the FE curves it is compared with


# ---------------------------------------------------------------------- reading a file
def planned_targets(p: dict) -> np.ndarray:
    """The load path a scene plans (as `solvers.loadpath.load_path`): Fx in ``load_steps`` increments,
    then Fy and M with Fx held (only when Fy or M is nonzero).  Shape (M, 3)."""
    n = int(p["load_steps"])
    Fx, Fy, M = float(p["Fx"]), float(p.get("Fy", 0.0)), float(p.get("M", 0.0))
    k = np.arange(1, n + 1) / n
    rows = [np.column_stack([Fx * k, 0 * k, 0 * k])]
    if Fy != 0.0 or M != 0.0:
        rows.append(np.column_stack([np.full(n, Fx), Fy * k, M * k]))
    return np.vstack(rows)


def steps_reached(load: np.ndarray, targets: np.ndarray) -> int:
    """How many planned targets the recorded loads reached (sub-steps of a cut step are
    recorded too, but are not targets)."""
    load = np.asarray(load, float).reshape(-1, 3)
    if not load.size:
        return 0
    tol = 1e-9 * max(float(np.abs(targets).max()), 1e-300)
    hit = np.abs(load[:, None, :] - targets[None, :, :]).max(axis=-1) <= tol
    return int(hit.any(axis=0).sum())


def _read_group(g, load=None) -> dict:
    r = {"load": g["steps/load"][()].reshape(-1, 3) if "steps" in g else load}
    if "particles" in g:
        for k in ("x", "role", "q", "f_de", "f_fe"):
            r["p_" + k] = g["particles/" + k][()]
    if "fe" in g:
        for k in ("x", "d", "region"):
            r["fe_" + k] = g["fe/" + k][()]
        r["fe_v_mid"] = g["fe/v_mid"][()] if "fe/v_mid" in g else None
    return r


def read_results(path) -> dict:
    """What the figures need from a results file, as plain arrays."""

    with open_results(path) as h:
        p = json.loads(h.attrs["parameters"])
        out = {
            "scene": str(h.attrs["scene"]),
            "params": p,
            "model": p.get("model", str(h.attrs["scene"])),
            "complete": bool(h.attrs.get("complete", True)),
            "error": str(h.attrs["error"]) if "error" in h.attrs else "",
            "root": _read_group(h),
            "runs": {},
        }
        if "runs" in h:
            for name, g in h["runs"].items():
                out["runs"][name] = _read_group(g, out["root"]["load"])
        if out["model"] == "fig8" and "fe" in out["runs"]:
            out["root"]["fe_load"] = out["runs"]["fe"]["load"]
    return out


def _status(res) -> tuple[bool, int, int]:
    """(complete, steps reached, steps planned) over every run of the file."""
    targets = planned_targets(res["params"])
    model, p = res["model"], res["params"]
    nruns = len(p.get("meshes", ())) if model == "fig4" else 2 if model == "fig8" else 1
    loads = [r["load"] for r in res["runs"].values()] if res["runs"] else [res["root"]["load"]]
    reached = sum(steps_reached(ld, targets) for ld in loads if ld is not None)
    return res["complete"], reached, nruns * len(targets)


def _title(res, what: str) -> str:
    complete, n, m = _status(res)
    if complete:
        return f"{res['scene']}: {what}"
    title = f"{res['scene']}: incomplete: {n} of {m} steps (last recorded step shown)"
    if res["error"]:
        err = res["error"]
        title += "\n" + (err if len(err) <= 110 else err[:107] + "...")
    return title


# ---------------------------------------------------------------------- closed forms
def _cantilever(p, load):
    """The §2.2 cantilever under one load row.  The q̄ row scaling multiplies every u, v, θ
    equation of the uncoupled rod, so the rod answers (Fx/q̄u, Fy/q̄v, M/q̄θ) as if unscaled."""

    qb = p.get("qbar", (1.0, 1.0, 1.0))
    Fx, Fy, M = load
    return CantileverSolution(section_of(p), p["mesh_end"] - p["mesh_start"], Fx / qb[0], Fy / qb[1],
                              M / qb[2], p.get("beam_form", "seed"))


def _string(p, load):

    Fx, Fy, M = load
    return StringSolution(law_of(p), int(p["particles"]), Fx, Fy, M)


def _beam_exact_at_start(p, loads):
    """(u, v) of the exact cantilever at its loaded end, one row per load."""
    sols = [_cantilever(p, ld) for ld in loads]
    return np.array([[float(s.u(0.0)), float(s.v(0.0))] for s in sols]).reshape(-1, 2)


def _string_exact_first(p, loads):
    sols = [_string(p, ld) for ld in loads]
    return np.array([[s.qx()[0], s.qy()[0]] for s in sols]).reshape(-1, 2)


# ---------------------------------------------------------------------- the FE field
def fe_field(xn, d, v_mid=None, at=(), samples: int = 16):
    """The FE fields u, v, θ sampled inside every element with their shape functions (eqs.
    52-53): u and θ linear on the corner nodes, v quadratic on the corners and the middle
    node, N^v = [ξ(ξ-1)/2, ξ(ξ+1)/2, 1-ξ²].  ``xn`` (Nn,) corner nodes, ``d`` (Nn, 3) their
    u, v, θ, ``v_mid`` (Ne,) the middle nodes' v (None: v drawn linear, as a file without
    them allows).  The samples are ``samples`` + 1 points per element plus the positions
    ``at`` inside the mesh (the particles', so that a ghost particle, which carries the FE
    field at its position, sits on the drawn curve).  Returns (x (S,), fields (S, 3))."""

    xn = np.asarray(xn, float)
    ne = len(xn) - 1
    xi = np.linspace(-1.0, 1.0, samples + 1)
    x = (0.5 * (xn[:-1] + xn[1:])[:, None] + 0.5 * np.diff(xn)[:, None] * xi[None, :]).ravel()
    at = np.asarray(at, float).ravel()
    x = np.unique(np.concatenate([x, xn, at[(at >= xn[0]) & (at <= xn[-1])]]))
    e = np.clip(np.searchsorted(xn, x, side="right") - 1, 0, ne - 1)
    h = xn[e + 1] - xn[e]
    s = np.clip((2.0 * (x - xn[e]) - h) / h, -1.0, 1.0)  # ξ of each sample in its element
    Nu = shape_u(s)
    out = np.empty((x.size, 3))
    for k in (0, 2):
        out[:, k] = Nu[:, 0] * d[e, k] + Nu[:, 1] * d[e + 1, k]
    if v_mid is None:
        out[:, 1] = Nu[:, 0] * d[e, 1] + Nu[:, 1] * d[e + 1, 1]
    else:
        Nv = shape_v(s)
        out[:, 1] = Nv[:, 0] * d[e, 1] + Nv[:, 1] * d[e + 1, 1] + Nv[:, 2] * np.asarray(v_mid, float)[e]
    return x, out


def _cm(x) -> str:
    return f"{x * 100:.4g} cm"


def _fig4(res):
    p = res["params"]
    fig = new_figure((11, 4.2))
    a1, a2 = fig.subplots(1, 2)
    runs = sorted(res["runs"].values(), key=lambda r: len(r["fe_x"]))
    for r in runs:
        if not len(r["load"]):
            continue
        ne = len(r["fe_x"]) - 1
        d, load = _from_rest(r["fe_d"][:, 0]), _from_rest(r["load"])  # from the unloaded state
        a1.plot(d[:, 0] * 1e3, load[:, 0] / 1e3, "s-", ms=3, label=f"{ne} elements")
        a2.plot(d[:, 1] * 1e3, load[:, 1] / 1e3, "s-", ms=3, label=f"{ne} elements")
    loads = planned_targets(p)
    ex = _beam_exact_at_start(p, np.vstack([np.zeros(3), loads]))
    lo = np.vstack([np.zeros(3), loads])
    a1.plot(ex[:, 0] * 1e3, lo[:, 0] / 1e3, "--", label="exact (§2.2 cantilever)", **_EXACT)
    a2.plot(ex[:, 1] * 1e3, lo[:, 1] / 1e3, "--", label="exact (§2.2 cantilever)", **_EXACT)
    a1.set(xlabel="u of node 1 (x = 0, loaded) [mm]", ylabel="Fx at x = 0 [kN]", title="axial")
    a2.set(xlabel="v of node 1 (x = 0, loaded) [mm]", ylabel="Fy at x = 0 [kN]", title="transverse (Fx held)")
    for a in (a1, a2):
        a.legend(fontsize=8, loc="upper left")
        a.grid(alpha=0.3)
    fig.suptitle(_title(res, "micropolar mixed FE (fig. 4), force vs displacement of the loaded node 1"))
    _legends_clear_of_data(fig)
    return fig


def _legends_clear_of_data(fig, margin=0.03):
    """Raise the top of every axes that has a legend (placed in its upper part) until the
    legend sits above the highest data point: no curve or marker is hidden behind it."""
    fig.draw_without_rendering()  # the legends' sizes after the layout
    for ax in fig.get_axes():
        leg = ax.get_legend()
        ys = [np.asarray(ln.get_ydata(), float) for ln in ax.get_lines()]
        ys = np.concatenate([y[np.isfinite(y)] for y in ys]) if ys else np.zeros(0)
        if leg is None or not ys.size:
            continue
        bottom = leg.get_window_extent().transformed(ax.transAxes.inverted()).y0 - margin
        lo, hi = ax.get_ylim()
        top = float(ys.max())
        if bottom > 0.2 and (top - lo) > bottom * (hi - lo):
            ax.set_ylim(lo, lo + (top - lo) / bottom)


def _shade_regions(ax, r, p):
    """Shade the regions of a partial overlap and name them just above the axes (outside
    the data area, where no legend or curve can cover them)."""
    from matplotlib.transforms import blended_transform_factory

    xn, region = r["fe_x"], r["fe_region"]
    spans = []
    if r.get("p_x") is not None and len(r["p_x"]) and xn[0] > r["p_x"][0]:
        spans.append((r["p_x"][0], xn[0], 0))
    for e, reg in enumerate(region):
        if spans and spans[-1][2] == int(reg) and spans[-1][1] == xn[e]:
            spans[-1] = (spans[-1][0], xn[e + 1], int(reg))
        else:
            spans.append((xn[e], xn[e + 1], int(reg)))
    tr = blended_transform_factory(ax.transData, ax.transAxes)
    for x0, x1, reg in spans:
        name, color = _REGION_STYLE[reg]
        ax.axvspan(x0 * 100, x1 * 100, color=color, alpha=0.10, lw=0)
        ax.text(0.5 * (x0 + x1) * 100, 1.01, name, transform=tr, ha="center", va="bottom", fontsize=8,
                color="0.25", clip_on=False)


def _profiles(axes, res):
    r, p, model = res["root"], res["params"], res["model"]
    names = ["q_x / u [mm]", "q_y / v [mm]", "ω / θ [mrad]"]
    has_p = "p_x" in r and len(r["p_q"]) > 0
    has_fe = "fe_x" in r and len(r["fe_d"]) > 0
    if has_p:
        xp, q, role = r["p_x"], r["p_q"][-1], r["p_role"]
        gh = role == 2
        for k in range(3):
            axes[k].plot(xp * 100, q[:, k] * 1e3, "o-", ms=4, lw=0.8, label="DE particles")
            if gh.any():
                axes[k].plot(xp[gh] * 100, q[gh, k] * 1e3, "x", color="k", ms=8, label="ghost particles")
        if model in ("string", "fig8"):
            ex = _string(p, r["load"][-1])
            cols = (ex.qx(), ex.qy(), ex.rotations())
            for k in range(3):
                axes[k].plot(xp * 100, cols[k] * 1e3, ":", label="exact string", **_EXACT)
    if has_fe:
        xn, d = r["fe_x"], r["fe_d"][-1]
        v_mid = r["fe_v_mid"][-1] if r.get("fe_v_mid") is not None and len(r["fe_v_mid"]) else None
        xs, f = fe_field(xn, d, v_mid, at=r["p_x"] if has_p else ())
        for k in range(3):
            ln, = axes[k].plot(xs * 100, f[:, k] * 1e3, "--", lw=1.4, color="C1",
                               label="FE field (shape functions)")
            axes[k].plot(xn * 100, d[:, k] * 1e3, "s", ms=5, color="C1", label="FE nodes")
        if v_mid is not None:
            xm = 0.5 * (xn[:-1] + xn[1:])
            axes[1].plot(xm * 100, v_mid * 1e3, "s", ms=4, mfc="white", color="C1", label="FE middle nodes (v)")
        if model in ("beam", "fig8"):
            fe_load = r.get("fe_load", r["load"])
            ex = _cantilever(p, fe_load[-1])
            xs = np.linspace(xn[0], xn[-1], 101)
            cols = (ex.u(xs - xn[0]), ex.v(xs - xn[0]), ex.theta(xs - xn[0]))
            for k in range(3):
                axes[k].plot(xs * 100, cols[k] * 1e3, "-", label="exact rod", **_EXACT)
    if model in ("partial", "window") and "fe_x" in r:
        for a in axes:
            _shade_regions(a, r, p)
    for k in range(3):
        axes[k].set(xlabel="x [cm]", ylabel=names[k])
        if axes[k].get_legend_handles_labels()[0]:
            axes[k].legend(fontsize=7, loc="upper left", ncol=2)
        axes[k].grid(alpha=0.3)


def _from_rest(a):
    """``a`` (S, ...) with the unloaded reference state (zeros) put before its first step:
    every load path starts at (0, 0)."""
    a = np.asarray(a, float)
    return np.concatenate([np.zeros((1,) + a.shape[1:]), a])


def _load_curves(a_u, a_v, res):
    r, p, model = res["root"], res["params"], res["model"]
    load = r["load"]
    if "p_x" in r and load is not None and len(load):
        xp, q = r["p_x"], _from_rest(r["p_q"])
        ex_load = load
        load = _from_rest(load)
        lab = f"particle 1 (x = {_cm(xp[0])}, loaded)"
        a_u.plot(q[:, 0, 0] * 1e3, load[:, 0] / 1e3, "o-", ms=3, label=lab)
        a_v.plot(q[:, 0, 1] * 1e3, load[:, 1] / 1e3, "o-", ms=3, label=lab)
        if "fe_x" in r and model != "fig8":
            # the particle sitting on the first FE node, when that is not particle 1
            k = np.flatnonzero(np.isclose(xp, r["fe_x"][0], rtol=0, atol=1e-9 * max(abs(xp[-1]), 1e-300)))
            if k.size and k[0] != 0:
                k = int(k[0])
                lab = f"particle {k + 1} (x = {_cm(xp[k])})"
                a_u.plot(q[:, k, 0] * 1e3, load[:, 0] / 1e3, "^-", ms=3, label=lab)
                a_v.plot(q[:, k, 1] * 1e3, load[:, 1] / 1e3, "^-", ms=3, label=lab)
        if model in ("string", "fig8"):
            ex = _from_rest(_string_exact_first(p, ex_load))
            a_u.plot(ex[:, 0] * 1e3, load[:, 0] / 1e3, ":", label="exact string, particle 1", **_EXACT)
            a_v.plot(ex[:, 1] * 1e3, load[:, 1] / 1e3, ":", label="exact string, particle 1", **_EXACT)
    if "fe_x" in r and len(r["fe_d"]):
        fe_load = r.get("fe_load", r["load"])
        xn, d = r["fe_x"], _from_rest(r["fe_d"])
        fe_load = _from_rest(fe_load)
        alone = model in ("beam", "fig8")  # the rod carries the load itself at node 1
        lab = f"FE node 1 (x = {_cm(xn[0])}{', loaded' if alone else ''})"
        a_u.plot(d[:, 0, 0] * 1e3, fe_load[:, 0] / 1e3, "s--", ms=3, label=lab)
        a_v.plot(d[:, 0, 1] * 1e3, fe_load[:, 1] / 1e3, "s--", ms=3, label=lab)
        if alone:
            ex = _beam_exact_at_start(p, fe_load)  # (zero at zero load)
            a_u.plot(ex[:, 0] * 1e3, fe_load[:, 0] / 1e3, "-", label="exact rod, node 1", **_EXACT)
            a_v.plot(ex[:, 1] * 1e3, fe_load[:, 1] / 1e3, "-", label="exact rod, node 1", **_EXACT)


def _force_split(a, res):
    r = res["root"]
    load = r["load"]
    if load is None or not len(load):
        a.set(title="force split of particle 1 (eq. 122)")
        return
    fde, ffe = _from_rest(r["p_f_de"][:, 0]), _from_rest(r["p_f_fe"][:, 0])  # step 0: unloaded
    load = _from_rest(load)
    s = np.arange(load.shape[0])
    a.plot(s, fde[:, 0] / 1e3, "o-", label="x: weighted DE (1-q̂)F_INT")
    a.plot(s, ffe[:, 0] / 1e3, "s-", label="x: projected FE")
    a.plot(s, load[:, 0] / 1e3, "k--", lw=1, label="x: applied Fx")
    a.plot(s, fde[:, 1] / 1e3, "o:", label="y: weighted DE (1-q̂)F_INT")
    a.plot(s, ffe[:, 1] / 1e3, "s:", label="y: projected FE")
    a.plot(s, load[:, 1] / 1e3, "k-.", lw=1, label="y: applied Fy")
    a.set(xlabel="load step", ylabel="force on particle 1 [kN]", title="force split of particle 1 (eq. 122)")


def figure(path):
    """The matplotlib Figure of the results file ``path`` (nothing is written); a dynamic
    file's is `plot.dynamic.figure`."""

    with open_results(path) as h:
        dynamic = "time" in h
    if dynamic:

        return dynamic_figure(path)
    res = read_results(path)
    if res["model"] == "fig4":
        return _fig4(res)
    split = res["model"] == "full"  # eq. 122's two terms on particle 1; zero or absent elsewhere
    fig = new_figure((15, 7.5))
    gs = fig.add_gridspec(2, 6)
    top = [fig.add_subplot(gs[0, 2 * k: 2 * k + 2]) for k in range(3)]
    if split:
        bottom = [fig.add_subplot(gs[1, 2 * k: 2 * k + 2]) for k in range(3)]
    else:
        bottom = [fig.add_subplot(gs[1, 3 * k: 3 * k + 3]) for k in range(2)]
    _profiles(top, res)
    _load_curves(bottom[0], bottom[1], res)
    bottom[0].set(xlabel="axial displacement [mm]", ylabel="Fx at x = 0 [kN]", title="axial load path")
    bottom[1].set(xlabel="transverse displacement [mm]", ylabel="Fy at x = 0 [kN]",
                  title="transverse load path (Fx held)")
    split_ax = bottom[2] if split else None
    if split:
        _force_split(bottom[2], res)
    for a in bottom:
        if a.get_lines():
            a.legend(fontsize=7, loc="upper left", ncol=2 if a is split_ax else 1)
        a.grid(alpha=0.3)
    fig.suptitle(_title(res, "final state (top), load path (bottom)"))
    _legends_clear_of_data(fig)
    return fig

