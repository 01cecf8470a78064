"""Bench part h: calibration of the continuum and the coupled model against the truth (issue 16).

    python bench/truth.py            writes section "h." of bench/REPORT.md and bench/truth_*.png
    python bench/truth.py --plots    the figures again from the numbers of the last run (truth_data.json)
    BENCH_QUICK=1 python bench/truth.py      N_total up to 10⁴ only
    BENCH_MAX_N=100001 python bench/truth.py caps the cost study

`part_g(lines)` appends the section to a report being built (bench/run.py can call it as one
more part); run alone, this file replaces its own section of bench/REPORT.md (or appends it).

  1. the fits (`mpdem_petsc.studies.calibration`): q̄ on fig8, q̄ on fig8 with κ = 0, the moduli
  2. the truth comparison at N_total = 201: W ∈ {5, 10, 20, 50, 100}, overlap elements of 4 and
     2 spacings (the continuum meshed alike), q̂ ∈ {0, ½}, three continua, and the full overlap
  3. the cost: N_total = 10³ … 10⁶ (runs above 2·10⁵ spheres under flock /tmp/big.lock), the
     truth's time against the window model's at its window error; the speed-up at 10⁶
  4. the load dependence: the κ = 0 rod fitted at fig8's 10 kN, and refitted at each load,
     against the truth at other loads (N_total = 201 and 2001, W = 20), with the closed-form
     shift of a rod calibrated at another load (docs/theory/truth.md §8)
  5. the plots: window error against W; error against run time (the Pareto front); error
     against load

Window errors (`mpdem_petsc.studies.truth`, docs/theory/truth.md §7): relative to the truth's displacement
range over the window (spheres 1 … W), and the shift in units of the truth's contact overlap δn.

Each N_total is measured in a child process (JSON on stdout): the truth, then every coupled
model of the list, best of ``REPEAT`` runs for the small ones.  Errors: `mpdem_petsc.studies.truth`.
"""

import json
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
QUICK = os.environ.get("BENCH_QUICK") == "1"
MAX_N = int(os.environ.get("BENCH_MAX_N", "10001" if QUICK else "1000001"))
BIG = 200_000  # above this many spheres a run takes the machine's big-run lock
HEADING = "## h. Calibration and truth comparison (issue 16)"
WS = (5, 10, 20, 50, 100)


# ---------------------------------------------------------------------- child: one N_total
def child(N, configs, repeat):
    import petsc4py

    petsc4py.init([])
    from mpdem_petsc.studies import truth as tr
    from mpdem_petsc.scene.resolve import resolve

    def best(fn):
        out = None
        for _ in range(repeat):
            a = fn()
            out = a if out is None or a.seconds < out.seconds else out
        return out

    base = resolve("window", dict(total_particles=N, allow_large_deformation=True))
    truth = best(lambda: tr.truth_of(base))
    truths = {(base["Fx"], base["Fy"], base["M"]): truth}  # one truth a load
    rows = []
    for cfg in configs:
        kw = dict(cfg["scene"], total_particles=N, allow_large_deformation=True)
        p = resolve("window", kw)
        key = (p["Fx"], p["Fy"], p["M"])
        if key not in truths:
            truths[key] = best(lambda: tr.truth_of(p))
        t_p = truths[key]
        try:
            c = min((tr.compare(p, t_p, model=cfg.get("model", "window")) for _ in range(repeat)),
                    key=lambda c: c.seconds)
        except Exception as exc:  # a refusal or failure is a row of its own
            rows.append(dict(cfg, error=str(exc).splitlines()[0][:120]))
            continue
        rows.append(dict(cfg, window=c.window, continuum=c.continuum, seconds=c.seconds, unknowns=c.unknowns,
                         **c.extra))
    print("TRUTH" + json.dumps(dict(N=N, truth_seconds=truth.seconds, truth_unknowns=truth.unknowns,
                                    truth_iterations=truth.iterations, rows=rows)))


def measure(N, configs, repeat=3):
    cmd = [sys.executable, os.path.abspath(__file__), "--child", str(N), json.dumps(configs), str(repeat)]
    cmd = ["/usr/bin/time", "-v"] + cmd
    if N > BIG:
        cmd = ["flock", "/tmp/big.lock"] + cmd
    t = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=ENV, cwd=ROOT)
    got = [ln for ln in p.stdout.splitlines() if ln.startswith("TRUTH")]
    if not got:
        return dict(N=N, error=(p.stderr.strip().splitlines() or ["?"])[-1], wall=time.perf_counter() - t)
    out = json.loads(got[0][5:])
    for ln in p.stderr.splitlines():
        if "Maximum resident set size" in ln:
            out["rss_mb"] = int(ln.split(":")[1]) / 1024.0
    return out


# ---------------------------------------------------------------------- parent
#: the loads of the load study (Fx, Fy) [N]: along Fx = Fy, then each load alone varied
LOADS = ((2500.0, 2500.0), (5000.0, 5000.0), (7500.0, 7500.0), (10000.0, 10000.0), (15000.0, 15000.0),
         (20000.0, 20000.0), (10000.0, 2500.0), (10000.0, 40000.0), (5000.0, 10000.0), (20000.0, 10000.0))
LOAD_N = (201, 2001)


def fits():
    """The three calibrations (and their time)."""
    from mpdem_petsc.studies.calibration import calibrate

    out = {}
    for name, kw in (("q̄ fit", {}), ("q̄ fit, κ = 0", dict(fe_kappa=0.0)), ("moduli fit", dict(fit="moduli"))):
        t = time.perf_counter()
        cal = calibrate("fig8", **kw)
        out[name] = (cal, time.perf_counter() - t)
    return out


def continua(cals):
    """The rods compared: fig8's hand-tuned one and the calibrated ones (scene overrides)."""
    c = {"hand-tuned": dict(qbar=(0.077, 5.5, 1.0))}
    for name in ("q̄ fit", "q̄ fit, κ = 0"):
        cal = cals[name][0]
        c[name] = dict(qbar=[float(v) for v in cal.values], **({"fe_kappa": 0.0} if "κ" in name else {}))
    return c


def load_fits():
    """The κ = 0 rod refitted at each load of LOADS (fig8 with those loads)."""
    from mpdem_petsc.studies.calibration import calibrate

    return {f"{fx:g},{fy:g}": [float(v) for v in calibrate("fig8", fe_kappa=0.0, Fx=fx, Fy=fy).values]
            for fx, fy in LOADS}


def load_configs(rods, refits, N):
    """W = 20, q̂ = 0, s = 4, B̄ of 16 elements: the rod fitted at 10 kN and the one refitted, at
    every load of LOADS."""
    k0 = "q̄ fit, κ = 0"
    cfgs = []
    for fx, fy in LOADS:
        for rod, qbar in ((k0, rods[k0]["qbar"]), ("refit", refits[f"{fx:g},{fy:g}"])):
            scene = dict(qbar=qbar, fe_kappa=0.0, window=20, qhat=[0.0] * 3, overlap_spacings=4,
                         continuum_elements=16, Fx=fx, Fy=fy)
            cfgs.append(dict(rod=rod, qhat=0.0, s=4, W=20, ne=16, Fx=fx, Fy=fy, scene=scene))
    return cfgs


def matrix_configs(rods, N=201):
    cfgs = []
    for rod, kw in rods.items():
        for qh in (0.0, 0.5):
            for s in (4, 2):
                for W in WS:
                    scene = dict(kw, window=W, qhat=[qh] * 3, overlap_spacings=s,
                                 continuum_elements=max(1, (N - 1 - W - 2 * s) // s))
                    cfgs.append(dict(rod=rod, qhat=qh, s=s, W=W, scene=scene))
                cfgs.append(dict(rod=rod, qhat=qh, s=s, W=20, model="full",
                                 scene=dict(kw, window=20, qhat=[qh] * 3, overlap_spacings=s)))
    return cfgs


def cost_configs(rods, N):
    """The cost study: windows of 5, 20, 100 spheres on a coarse continuum (16 elements: exact for
    the κ = 0 rod) and, up to 10⁵, on one meshed like the overlap; for the κ = 0 rod and W = 20
    also q̂ = ½, 2 spacings an element, and the full overlap (q̂ = 0 and ½, up to 10⁵ spheres)."""
    cfgs = []

    def add(rod, W, ne, qh=0.0, s=4, model="window"):
        scene = dict(rods[rod], window=W, qhat=[qh] * 3, overlap_spacings=s, continuum_elements=max(1, ne))
        cfgs.append(dict(rod=rod, qhat=qh, s=s, W=W, ne=ne, model=model, scene=scene))

    for rod in ("q̄ fit, κ = 0", "hand-tuned"):
        for W in (5, 20, 50, 100) if rod != "hand-tuned" else (5, 20, 100):
            for ne in (16,) + (((N - 1 - W - 8) // 4,) if N <= 100001 else ()):
                add(rod, W, ne)
    k0 = "q̄ fit, κ = 0"
    add(k0, 20, 16, qh=0.5)
    add(k0, 20, 16, s=2)
    if N <= 100001:
        for qh in (0.0, 0.5):
            add(k0, 20, (N - 1) // 4, qh=qh, model="full")
    return cfgs


def fmt(x):
    return "–" if x is None else ("undefined" if x != x else f"{x:.2e}")


def fdn(w):
    """The window's shift in units of δn: q_x, q_y."""
    return f"{w['qx_dn']:.3g} | {w['qy_dn']:.3g}"


def section_fits(lines, cals):
    lines += ["### h1. The fits (fig8: the string alone and the rod alone, Fx = Fy = 10 kN, stage ends, "
              "displacements weighted)", "",
              "| fit | TAO | iterations | FE solves | time [s] | fitted | misfit ‖r‖ | hand-tuned ‖r‖ | "
              "(EA, GA, DI) / scene moduli |", "|---|---|---:|---:|---:|---|---:|---:|---|"]
    for name, (cal, t) in cals.items():
        vals = ", ".join(f"{lab} {v:.5g}" for lab, v in zip(cal.labels, cal.values))
        notes = "".join(f"; {x} held" for x in cal.insensitive) + "".join(f"; {x} on a bound" for x in cal.at_bound)
        lines.append(f"| {name} | {cal.tao.tao_type} {cal.tao.reason_name} | {cal.tao.iterations} | "
                     f"{cal.evaluations} | {t:.2f} | {vals}{notes} | {cal.residual:.3e} | {cal.residual_hand:.3e} | "
                     + ", ".join(f"{r:.4g}" for r in cal.ratios) + " |")
    lines += ["", "‖r‖: RMS relative misfit of u and v over the 21 spheres at the two stage ends; hand-tuned: "
              "fig8's rod as printed, q̄ = (0.077, 5.5, 1.0).  The moduli with q̄ = 1 cannot fit: the string is "
              "25× stiffer in shear than in compression, a rod with eq. 59's moduli never is (docs/theory/truth.md §1).", ""]


def section_matrix(lines, m):
    lines += [f"### h2. Window and continuum errors, N_total = {m['N']} (final load step)", "",
              f"Truth: the string of {m['N']} spheres, {m['truth_seconds'] * 1e3:.1f} ms, {m['truth_unknowns']} "
              "unknowns.  e: max over the window's spheres 1 … W (continuum: the truth's spheres in B̄) of the "
              "difference, relative to the truth's range (max − min) there; shift/δn: the window's largest "
              "difference in units of the truth's contact overlap δn (docs/theory/truth.md §7).  s: overlap element "
              "length in spacings (the continuum meshed alike).", "",
              "| rod | q̂ | s | W | window e_qx | e_qy | e_ω | shift q_x/δn | q_y/δn | continuum e_u | e_v | e_θ | "
              "time [ms] | speed-up |",
              "|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in m["rows"]:
        W = "full overlap" if r.get("model") == "full" else r["W"]
        if "error" in r:
            lines.append(f"| {r['rod']} | {r['qhat']:g} | {r['s']} | {W} | {r['error']} |")
            continue
        w, c = r["window"], r["continuum"]
        lines.append(f"| {r['rod']} | {r['qhat']:g} | {r['s']} | {W} | {fmt(w['qx'])} | {fmt(w['qy'])} | "
                     f"{fmt(w['omega'])} | {fdn(w)} | {fmt(c['u'])} | {fmt(c['v'])} | {fmt(c['theta'])} | "
                     f"{r['seconds'] * 1e3:.1f} | {m['truth_seconds'] / r['seconds']:.2f} |")
    lines.append("")


def section_cost(lines, costs):
    lines += ["### h3. Cost against the truth", "",
              "Window errors as in h2: e relative to the truth's range over the window, the shift in units of "
              "δn.  The same model at growing N_total gives the same numbers when its shift does not grow.", "",
              "| N_total | truth [s] | truth unknowns | peak RSS [MB] | rod | W | B̄ elements | coupled [ms] | "
              "unknowns | window e_qx | e_qy | e_ω | shift q_x/δn | q_y/δn | speed-up |",
              "|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for m in costs:
        if "error" in m:
            lines.append(f"| {m['N']} | failed: {m['error'][:100]} |")
            continue
        for r in m["rows"]:
            rss = m.get("rss_mb", float("nan"))
            head = f"| {m['N']} | {m['truth_seconds']:.3f} | {m['truth_unknowns']} | {rss:.0f} "
            if "error" in r:
                lines.append(head + f"| {r['rod']}, q̂ = {r['qhat']:g}, s = {r['s']} | {r['W']} | {r['ne']} | "
                             f"{r['error']} |")
                continue
            w = r["window"]
            what = f"{r['rod']}, q̂ = {r['qhat']:g}, s = {r['s']}"
            W, ne = ("full overlap", r.get("elements", "")) if r.get("model") == "full" else (r["W"], r["ne"])
            lines.append(head + f"| {what} | {W} | {ne} | {r['seconds'] * 1e3:.1f} | {r['unknowns']} | "
                         f"{fmt(w['qx'])} | {fmt(w['qy'])} | {fmt(w['omega'])} | {fdn(w)} | "
                         f"{m['truth_seconds'] / r['seconds']:.1f} |")
    lines.append("")


def section_load(lines, loads):
    """h4: the κ = 0 rod fitted at fig8's (10, 10) kN, and refitted at each load, in the window
    (W = 20, q̂ = 0, s = 4, 16 B̄ elements) against the truth at that load."""
    lines += ["### h4. Load dependence of a calibration (W = 20, q̂ = 0, s = 4, B̄ of 16 elements)", "",
              "The κ = 0 rod fitted at fig8's Fx = Fy = 10 kN (`calibrate -fe_kappa 0`), and the same fit redone "
              "on fig8 at each load (\"refit\"), against the truth at that load.  Errors as in h2.  Predicted: "
              "the axial shift of a rod whose secant stiffness is that of Fx0 = 10 kN, "
              "|(N_total − 1 − W − s)(1 − (Fx/Fx0) δn0/δn)| in units of δn (the rod's contacts from hat_end to the clamp), "
              "up to the interface's own ≤ 4/7 and the B̃ element's s|1 − (Fx/Fx0) δn0/δn| (docs/theory/truth.md §8; δn, δn0 "
              "the truth's overlaps at Fx and Fx0).", "",
              "| N_total | Fx [kN] | Fy [kN] | rod | window e_qx | e_qy | e_ω | shift q_x/δn | q_y/δn | "
              "predicted q_x/δn (fitted at 10 kN) |",
              "|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|"]
    for m in loads:
        if "error" in m:
            lines.append(f"| {m['N']} | failed: {m['error'][:100]} |")
            continue
        d0 = {r["rod"]: r for r in m["rows"] if r["Fx"] == 10000.0 and r["Fy"] == 10000.0 and "window" in r}
        dn0 = d0.get("refit", {}).get("window", {}).get("delta_n")
        for r in m["rows"]:
            head = f"| {m['N']} | {r['Fx'] / 1e3:g} | {r['Fy'] / 1e3:g} | {r['rod']} "
            if "error" in r:
                lines.append(head + f"| {r['error']} |")
                continue
            w = r["window"]
            pred = ""
            if r["rod"] != "refit" and dn0:
                v = abs((m['N'] - 1 - r['W'] - r['s']) * (1 - r['Fx'] / 1e4 * dn0 / w['delta_n']))
                pred = f"{v:.3g}" if v > 1e-6 else "0"
            lines.append(head + f"| {fmt(w['qx'])} | {fmt(w['qy'])} | {fmt(w['omega'])} | {fdn(w)} | {pred} |")
    lines.append("")


def headline(costs):
    """At the largest N_total: the preset's W = 20 layout with the κ = 0 rod (q̂ = 0, s = 4, 16 B̄
    elements) whatever its error, and the fastest coupled model at window displacement error
    ≤ 1 % (relative to the window's range), with their speed-ups over the truth."""
    m = [c for c in costs if "rows" in c]
    if not m:
        return None
    m = max(m, key=lambda c: c["N"])
    rows = [r for r in m["rows"] if "window" in r]
    ok = [r for r in rows if r["window"]["displacement"] <= 0.01]
    w20 = [r for r in rows if r["W"] == 20 and r.get("model") != "full" and r["rod"] != "hand-tuned"
           and r["qhat"] == 0.0 and r["s"] == 4 and r["ne"] == 16]
    return dict(N=m["N"], truth=m["truth_seconds"], best=min(ok, key=lambda r: r["seconds"]) if ok else None,
                w20=w20[0] if w20 else None)


def plot(name, draw, figsize=(7.5, 4.6)):
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, axes = plt.subplots(1, 2, figsize=figsize)
    draw(axes)
    fig.tight_layout()
    fig.savefig(os.path.join(HERE, name), dpi=110)
    plt.close(fig)
    return name


def plots(m, costs, loads=()):
    rows = [r for r in m["rows"] if "window" in r and r.get("model") != "full"]
    keys = sorted({(r["rod"], r["qhat"], r["s"]) for r in rows})

    colors = {rod: f"C{i}" for i, rod in enumerate(sorted({k[0] for k in keys}))}

    def by_w(axes):
        for k, a in zip(("displacement", "rotation"), axes):
            for key in keys:
                sel = sorted((r for r in rows if (r["rod"], r["qhat"], r["s"]) == key), key=lambda r: r["W"])
                a.loglog([r["W"] for r in sel], [max(r["window"][k], 1e-16) for r in sel],
                         "-" if key[1] == 0 else "--", marker="o" if key[2] == 4 else "s", ms=3, color=colors[key[0]],
                         label=f"{key[0]}, q̂={key[1]:g}, s={key[2]}")
            a.axhline(0.01, color="k", lw=0.8, ls=":")
            a.set(xlabel="window W [spheres]", ylabel=f"window {k} error / truth's range over the window",
                  title=f"N_total = {m['N']} (dotted: 1 %)")
            a.grid(alpha=0.3)
        axes[0].legend(fontsize=5)

    f1 = plot("truth_window_error.png", by_w)

    floor = 1e-12

    def pareto(axes):
        for a, mm in zip(axes, [c for c in costs if "rows" in c][-2:]):
            pts = [(r["seconds"], max(r["window"]["displacement"], floor), r) for r in mm["rows"] if "window" in r]
            styles = (("window, q̄ fit κ = 0", "o", lambda r: r["rod"] != "hand-tuned" and r.get("model") != "full"),
                      ("window, hand-tuned", "s", lambda r: r["rod"] == "hand-tuned"),
                      ("full overlap", "^", lambda r: r.get("model") == "full"))
            for label, mk, pick in styles:
                sel = [(t, e) for t, e, r in pts if pick(r)]
                if sel:
                    a.loglog(*zip(*sel), mk, ms=4, label=label)
            front, best = [], np.inf
            for t, e, _ in sorted(pts, key=lambda x: x[:2]):
                if e < best * (1 - 1e-6):
                    front.append((t, e))
                    best = e
            front.append((mm["truth_seconds"], floor))
            a.step(*zip(*front), where="post", color="k", lw=0.8, label="Pareto front")
            a.loglog([mm["truth_seconds"]], [floor], "*", ms=12, label="truth")
            a.axhline(0.01, color="k", lw=0.8, ls=":")
            a.set(xlabel="run time [s]", ylabel=f"window displacement error / window's range (≤ {floor:g}: exact)",
                  title=f"N_total = {mm['N']}")
            a.grid(alpha=0.3)
            a.legend(fontsize=6)

    f2 = plot("truth_pareto.png", pareto) if [c for c in costs if "rows" in c] else None

    def by_load(axes):
        for i, mm in enumerate(c for c in loads if "rows" in c):
            diag = [r for r in mm["rows"] if "window" in r and r["Fx"] == r["Fy"]]
            dn0 = [r["window"]["delta_n"] for r in diag if r["Fx"] == 1e4]
            for rod, ls in (("q̄ fit, κ = 0", "-"), ("refit", "--")):
                sel = sorted((r for r in diag if r["rod"] == rod), key=lambda r: r["Fx"])
                F = [r["Fx"] / 1e3 for r in sel]
                lab = "fitted at 10 kN" if rod != "refit" else "refitted at each load"
                for k, mk in (("qx", "o"), ("qy", "s")):
                    axes[0].semilogy(F, [max(r["window"][k], 1e-16) for r in sel], ls, marker=mk, ms=3, color=f"C{i}",
                                     label=f"{k}, {lab}, N_total = {mm['N']}")
                axes[1].semilogy(F, [r["window"]["qx_dn"] for r in sel], ls, marker="o", ms=3, color=f"C{i}",
                                 label=f"{lab}, N_total = {mm['N']}")
                if rod != "refit" and dn0:
                    pr = [abs((mm["N"] - 21 - r["s"]) * (1 - r["Fx"] / 1e4 * dn0[0] / r["window"]["delta_n"]))
                          for r in sel]
                    axes[1].semilogy(F, [max(v, 1e-3) for v in pr], ":", color="k", lw=0.8,
                                     label="closed form (§8)" if i == 0 else None)
        axes[0].axhline(0.01, color="k", lw=0.8, ls=":")
        axes[0].set(xlabel="Fx = Fy [kN]", ylabel="window error / truth's range over the window",
                    title="W = 20, κ = 0 rod (dotted: 1 %)")
        axes[1].set(xlabel="Fx = Fy [kN]", ylabel="window shift q_x / δn", title="axial shift in contact overlaps",
                    ylim=(0.1, None))
        for a in axes:
            a.grid(alpha=0.3)
            a.legend(fontsize=5, loc="center left")

    f3 = plot("truth_load.png", by_load) if [c for c in loads if "rows" in c] else None
    return [f for f in (f1, f2, f3) if f]


def part_g(lines):
    t0 = time.perf_counter()
    lines += [HEADING, "", "Commands: `python -m mpdem_petsc calibrate` (the fits), `python bench/truth.py` "
              "(this section).  Derivations and why: docs/theory/truth.md, decisions CT-1–CT-15 (docs/design/decisions/calibration-truth.md).", ""]
    load0 = os.getloadavg()[0]
    cals = fits()
    section_fits(lines, cals)
    rods = continua(cals)
    m = measure(201, matrix_configs(rods), repeat=3)
    if "error" in m:
        lines += [f"truth comparison failed: {m['error']}", ""]
        return
    section_matrix(lines, m)
    sizes = [n for n in (1001, 10001, 100001, 1000001) if n <= MAX_N]
    costs = []
    for N in sizes:
        costs.append(measure(N, cost_configs(rods, N), repeat=1 if N > BIG else 3))
        print(f"N_total {N}: done", flush=True)
    section_cost(lines, costs)
    h = headline(costs)
    for key, what in (("w20", "the preset's W = 20"), ("best", "the fastest at window displacement error ≤ 1 %")):
        r = h and h[key]
        if r:
            w = r["window"]
            verdict = "meets" if w["displacement"] <= 0.01 else "misses"
            lines += [f"**Speed-up at N_total = {h['N']}, {what}**: {h['truth'] / r['seconds']:.0f}× ({r['rod']}, "
                      f"q̂ = {r['qhat']:g}, s = {r['s']}, W = {r['W']}, {r['ne']} B̄ elements: "
                      f"{r['seconds'] * 1e3:.1f} ms against the truth's {h['truth']:.2f} s); window error relative to "
                      f"the window's range e_qx {w['qx']:.2e}, e_qy {w['qy']:.2e} ({verdict} the 1 % goal), e_ω "
                      f"{w['omega']:.2f}; shift {w['qx_dn']:.3g} δn (q_x), {w['qy_dn']:.3g} δn (q_y).", ""]
        elif h:
            lines += [f"At N_total = {h['N']} no coupled model ({what}) was measured.", ""]
    refits = load_fits()
    loads = [measure(N, load_configs(rods, refits, N), repeat=1) for N in LOAD_N]
    section_load(lines, loads)
    with open(os.path.join(HERE, "truth_data.json"), "w") as f:  # the measured numbers, for re-plotting
        json.dump(dict(matrix=m, costs=costs, loads=loads), f)
    for f in plots(m, costs, loads):
        lines += [f"![{f}]({f})", ""]
    lines += [f"(section measured in {time.perf_counter() - t0:.0f} s; load average {load0:.1f} at its start, "
              f"{os.getloadavg()[0]:.1f} at its end, on {os.cpu_count()} cores: quote the errors and ratios of one "
              "run, not the times)", ""]


def main():
    lines = []
    part_g(lines)
    from report_section import write_section

    write_section(HEADING, lines)
    print("wrote section h of bench/REPORT.md")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--plots":  # the figures again from truth_data.json
        with open(os.path.join(HERE, "truth_data.json")) as f:
            d = json.load(f)
        print(plots(d["matrix"], d["costs"], d.get("loads", ())))
    elif len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(int(sys.argv[2]), json.loads(sys.argv[3]), int(sys.argv[4]))
    else:
        import petsc4py

        petsc4py.init([])
        main()
