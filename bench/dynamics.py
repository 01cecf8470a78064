"""`make bench-dynamics` (bench/DYNAMICS.md): the cost of a time step and the step size.

    g. cost per time step against N (10³ … 10⁶ spheres; string and partial overlap, preloaded,
       an axial packet): implicit generalized-α (TSALPHA2: Newton, a Jacobian and an LU per
       iteration) and explicit velocity Verlet (one residual and one solve with the constant
       acceleration matrix per step, at 0.9 of its stable step), with peak memory
    h. step size against pulse-speed accuracy (the 400-sphere string, σ = 10 d): the speed of
       the packet's peak against the converged one, for each integrator and step
    k. the cost of one time step from inside the run, before and after issue 22's item 4
       (`bench/dynamics_step.py`; BENCH_BEFORE=<tree> for the before column)

Each measurement runs in a fresh interpreter (`/usr/bin/time -v` for the peak RSS); runs
above 2·10⁵ spheres take /tmp/big.lock (one big run at a time on a shared machine).
BENCH_MAX_N caps N (default 1000001); BENCH_QUICK=1 runs 10³ and 10⁴ only.  Quote ratios.
"""

import json
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
QUICK = os.environ.get("BENCH_QUICK") == "1"
MAX_N = int(os.environ.get("BENCH_MAX_N", "10001" if QUICK else "1000001"))

CHILD = r"""
import json, sys, time
import petsc4py; petsc4py.init(sys.argv[:1] + json.loads(sys.argv[2]) + ["-options_suppress_deprecated_warnings"])
import numpy as np
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import Simulation
scene, kw = sys.argv[1], json.loads(sys.argv[3])
t0 = time.perf_counter()
sim = Simulation(resolve(scene, dict(kw, dynamics=True, quiet=True)), options_prefix="")
t1 = time.perf_counter()
res = sim.solve(write=False)
t2 = time.perf_counter()
rr = res.runs[0]
out = dict(setup=t1 - t0, run=t2 - t1, ts=rr.ts_seconds, steps=rr.steps_taken, dt=rr.dt, dt_stable=rr.dt_stable,
           n=int(sim.problems[0].n), error=str(res.error)[:200] if res.error else None)
if kw.get("want_peaks"):
    pass
v, t = rr.particles_v[:, :, 0], rr.time
out["its"] = int(rr.iterations[-1])
if json.loads(sys.argv[4]):  # the packet's peak speed between 30 % and 70 % of the string
    N = v.shape[1]; d = 2 * res.parameters["de_radius"]
    js = np.arange(int(0.3 * N), int(0.7 * N)); arr = []
    for j in js:
        k = int(np.argmax(v[:, j])); y0, y1, y2 = v[k - 1:k + 2, j]
        arr.append(t[k] + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2) * (t[1] - t[0]))
    out["speed"] = float(d / np.polyfit(js, arr, 1)[0])
sim.destroy()
print("BENCH" + json.dumps(out))
"""


def child(scene, kw, petsc=(), speed=False):
    cmd = ["/usr/bin/time", "-v", sys.executable, "-c", CHILD, scene, json.dumps(list(petsc)), json.dumps(kw),
           json.dumps(bool(speed))]
    if kw.get("particles", 0) > 200001:
        cmd = ["flock", "/tmp/big.lock"] + cmd
    t = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=ENV, cwd=ROOT)
    wall = time.perf_counter() - t
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("BENCH")]
    if not line:
        return dict(error=(p.stderr.strip().splitlines() or ["?"])[-1][:160], wall=wall)
    out = json.loads(line[0][5:])
    out["wall"] = wall
    for ln in p.stderr.splitlines():
        if "Maximum resident set size" in ln:
            out["rss_mb"] = int(ln.split(":")[1]) / 1024.0
    return out


def part_g(lines):
    """Cost per time step against N, implicit and explicit."""
    lines += ["## g. Dynamics: cost of a time step against N", "",
              "Preloaded (static Fx first), an axial packet; the time steps alone (TSSolve), per step.  "
              "Implicit: TSALPHA2, ρ∞ = 1, its default step (half the axial transit time of a cell), "
              "Newton with LU.  Explicit: velocity Verlet at 0.9 of its stable step (power iteration "
              "at the preload), one residual and one solve a step.  Peak RSS of the whole process "
              "(preload and set-up included).", "",
              "| scene | particles | unknowns | integrator | steps | Δt [s] | Newton its/step | per step [ms] | "
              "per step per particle [µs] | set-up + preload [s] | peak RSS [MB] |",
              "|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|"]
    data = {}
    for scene in ("string", "partial"):
        for N in (1001, 10001, 100001, 1000001):
            if N > MAX_N:
                continue
            steps = 20 if N < 100001 else 6 if N < 1000001 else 3
            runs = [("implicit", ["-ts_max_steps", str(steps)]),
                    ("explicit", ["-ts_type", "basicsymplectic", "-ts_max_steps", str(5 * steps)])]
            if scene == "string":
                runs.insert(1, ("implicit, Jacobian lagged 5", ["-ts_max_steps", str(steps), "-snes_lag_jacobian", "5",
                                                               "-snes_lag_jacobian_persists", "-snes_max_it", "100"]))
            for name, petsc in runs:
                kw = dict(particles=N, preload=True, Fy=0.0, load_steps=1, pulse="u", output_every=10**9)
                r = child(scene, kw, petsc)
                if r.get("error"):
                    lines.append(f"| {scene} | {N} | – | {name} | – | – | – | – | – | – | failed: {r['error'][:70]} |")
                    print(lines[-1], flush=True)
                    continue
                per = r["ts"] / max(r["steps"], 1)
                its = r["its"] / max(r["steps"], 1)
                lines.append(f"| {scene} | {N} | {r['n']} | {name} | {r['steps']} | {r['dt']:.3g} | "
                             f"{its:.2f} | {per * 1e3:.2f} | {per / N * 1e6:.3f} | {r['setup'] + r['run'] - r['ts']:.2f} | "
                             f"{r.get('rss_mb', float('nan')):.0f} |")
                data.setdefault((scene, name), []).append((N, per, r["dt"]))
                print(lines[-1], flush=True)
    lines += [""]
    for scene in ("string", "partial"):
        im, ex = dict((n, (p, d)) for n, p, d in data.get((scene, "implicit"), [])), \
            dict((n, (p, d)) for n, p, d in data.get((scene, "explicit"), []))
        common = sorted(set(im) & set(ex))
        if common:
            ratios = ", ".join(f"N = {n}: {im[n][0] / ex[n][0]:.1f}× per step, "
                               f"{(im[n][0] / im[n][1]) / (ex[n][0] / ex[n][1]):.2f}× per unit time"
                               for n in common)
            lines.append(f"{scene}: implicit/explicit cost ({ratios}).")
    lines += [""]


def part_h(lines):
    """Step size against the accuracy of the pulse speed."""
    from mpdem_petsc.model.chain import de_axial_speed
    from mpdem_petsc.model.inertia import sphere_mass
    from mpdem_petsc.scene.runs import build_runs
    from mpdem_petsc.scene.resolve import resolve

    N = 401
    p = resolve("string")
    law = build_runs(p)[0].law
    d = 2 * law.radius
    m, _ = sphere_mass(law.radius, 2500.0)
    c0 = de_axial_speed(law, m, float(law.overlap_for_force(p["Fx"])))
    T = 0.55 * N * d / c0
    kw = dict(particles=N, preload=True, Fy=0.0, load_steps=1, pulse="u", pulse_amplitude=0.01,
              pulse_center=0.2 * N * d, pulse_width=10 * d, output_every=1)
    rows = []
    for frac in (0.125, 0.25, 0.5, 1.0, 2.0, 4.0):
        for rho in ("1", "0.5"):
            dt = frac * d / c0
            r = child("string", kw, ["-ts_time_step", f"{dt:.6g}", "-ts_max_time", f"{T:.6g}",
                                     "-ts_alpha_radius", rho], speed=True)
            rows.append((f"implicit ρ∞ = {rho}", frac, r))
            print(rows[-1][:2], r.get("speed"), r.get("error"), flush=True)
    r = child("string", kw, ["-ts_type", "basicsymplectic", "-ts_max_time", f"{T:.6g}"], speed=True)
    rows.append(("explicit (0.9 stable)", r.get("dt", np.nan) * c0 / d if "dt" in r else np.nan, r))
    ref_row = min((x for x in rows if "speed" in x[2]), key=lambda x: x[1])  # the smallest step
    ref = ref_row[2]["speed"]
    lines += ["## h. Dynamics: step size against pulse-speed accuracy", "",
              f"The 401-sphere string preloaded by 10 kN, a packet of 0.01 m/s and σ = 10 d; c₀ = d√(k_n/m) = "
              f"{c0:.2f} m/s.  Error: the speed of the packet's peak against that of the smallest step, "
              f"{ref_row[0]}'s ({ref:.3f} m/s; its own departure from c₀, {ref / c0 - 1:+.2e}, is the "
              "spatial dispersion of the chain).", "",
              "| integrator | Δt / (d/c₀) | Δt [s] | steps | time steps [s] | peak speed [m/s] | error |",
              "|---|---:|---:|---:|---:|---:|---:|"]
    for name, frac, r in rows:
        if "speed" not in r:
            lines.append(f"| {name} | {frac:g} | – | – | – | – | failed: {r.get('error', '?')[:60]} |")
            continue
        lines.append(f"| {name} | {frac:.4g} | {r['dt']:.3g} | {r['steps']} | {r['ts']:.2f} | {r['speed']:.3f} | "
                     f"{r['speed'] / ref - 1:+.2e} |")
    lines += ["", "The implicit step's error grows as Δt² (the trapezoidal rule's phase error "
              "(ωΔt)²/12 slows the packet); ρ∞ < 1 adds numerical dissipation and a first-order "
              "phase error of its own.  The explicit step is set by stability (the rotation modes), "
              "far below what the axial packet needs.", ""]


def _sections(path) -> dict:
    """The lines of each part ("## g." …) of an existing report."""
    if not os.path.isfile(path):
        return {}
    out, key = {}, None
    for ln in open(path).read().splitlines():
        if ln.startswith("## ") and ln[3:5] in ("g.", "h.", "k."):
            key = ln[3]
            out[key] = []
        if key:
            out[key].append(ln)
    return out


def main():
    lines = ["# Dynamics benchmark (`make bench-dynamics`)", "",
             f"Machine: {os.cpu_count()} cores, python {sys.version.split()[0]}; generated "
             f"{time.strftime('%Y-%m-%d %H:%M')}.  Quote ratios, not absolute times.", ""]
    only = os.environ.get("BENCH_PARTS", "ghk")
    path = os.path.join(HERE, "DYNAMICS.md")
    old = _sections(path)
    from dynamics_step import part_k

    for key, part in (("g", part_g), ("h", part_h), ("k", lambda lines: part_k(lines, MAX_N))):
        if key in only:
            part(lines)
        elif key in old:  # a part not run this time keeps its last report
            lines += old[key]
        with open(path, "w") as f:
            f.write("\n".join(lines) + "\n")
    print("wrote bench/DYNAMICS.md")


if __name__ == "__main__":
    main()
