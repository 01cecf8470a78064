"""The all-particle truth of a strongly nonlinear pulse (issue 24): bench/SOLITARY.md.

    python bench/solitary.py            the runs (~4 min on 2 cores), bench/SOLITARY.md,
                                        bench/solitary_data.json and bench/solitary_xt.png
    python bench/solitary.py --plots    the figure and the page again from solitary_data.json

The scene: the project's preset string material (E = 29 GPa, ν = 0.25, R = 5 mm, ρ = 2500 kg/m³),
the last sphere fixed, a weak axial preload F0 = 0.1 N held on sphere 1 (ξ0 = 2.1e-5, sound speed
c0 = 233 m/s), and the project's own ``-pulse u`` packet of 0.1 m/s and σ = 0.3 d on sphere 1
(an impact: sphere 2 gets 4e-3 of it).  The wave that forms has F_m/F0 ≈ 30 and travels at
~1.4 c0: a strongly nonlinear solitary wave that the linear continuum cannot carry.

  1. the truth: `tests/solitary_chain.py` (independent numpy chain, velocity Verlet) on 10⁴ + 100
     spheres to a travel of 10⁴ spacings, Δt = 1 µs, the energy checked every step; stations
     every 100 spheres to 1000, then every 1000, sampled every 4 µs; its step error from the
     same run on 1 100 spheres at Δt/4;
  2. the closed form: Nesterenko's precompressed long-wave speed V_s(ξ_m, ξ0) and particle
     velocity V (ξ_m - ξ0) at the measured peak (docs/theory/solitary.md);
  3. the project's string, ``python -m mpdem_petsc -scene string -dynamics -preload ...``, on
     1 020 spheres to station 1 000 (implicit, the trapezoidal rule, Δt = 2 µs, every 2nd step
     stored) against the truth at the same stations and sampling;
  4. the cost per step: the chain, the string implicit (Δt = 2 µs) and explicit (its own stable
     step) at 10⁴ spheres, each projected to the whole travel.
"""

import json
import os
import re
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(ROOT, "tests"))
from solitary_chain import (STRING_MATERIAL, HertzChain, nesterenko_fwhm, nesterenko_speed, run,  # noqa: E402
                            settled_wave)

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
OUT = HERE
F0, AMP, SIGMA, DT = 0.1, 0.1, 0.003, 2e-6  # DT: the string's step
DT_TRUTH = 1e-6  # the truth's step (its error, section 1, a few 1e-4)
QUICK = os.environ.get("BENCH_QUICK") == "1"  # a smoke run: travel 2000, the string to 200, into /tmp
if QUICK:
    OUT = tempfile.mkdtemp(prefix="solitary_quick_")
DATA = os.path.join(OUT, "solitary_data.json")
TRAVEL = 2000 if QUICK else 10_000
STATIONS = np.concatenate([np.arange(100, 1001, 100), np.arange(2000, TRAVEL + 1, 1000)])
N_TRUTH = TRAVEL + 100
N_STRING, STRING_LAST = (220, 200) if QUICK else (1020, 1000)
V_GUESS = 327.0  # m/s, to size the runs (the measured speed is in the results)
SAMPLE = 2  # the string stores every 2nd of its steps: samples every 2 DT
SNAP_AT = (100, 200) if QUICK else (100, 500, 1000)  # snapshots when the wave is near these spheres


def snap_times():
    """The snapshot times: multiples of the string's sampling 2 DT nearest to the wave at SNAP_AT."""
    d = 2 * STRING_MATERIAL["R"]
    return {s: round(s * d / V_GUESS / (SAMPLE * DT)) * SAMPLE * DT for s in SNAP_AT}


def _class_rec(t, v, dn):
    class Rec:
        pass

    r = Rec()
    r.t, r.v, r.dn = t, v, dn
    return r


def truth():
    ch = HertzChain.from_material(N_TRUTH, F0=F0, **STRING_MATERIAL)
    u0, v0 = ch.gaussian_pulse(AMP, SIGMA, 0.0)
    t_end = (TRAVEL + 6) * ch.d / V_GUESS
    snaps = {s: int(round(t / DT_TRUTH)) for s, t in snap_times().items()}
    rec = run(ch, u0, v0, DT_TRUTH, t_end, STATIONS, every=1, frames=400, energy_every=1,
              snap_steps=snaps.values())
    w = settled_wave(rec, STATIONS, ch.d, baseline_dn=ch.delta0)
    # the speed over the settled part (stations ≥ 1000) and between consecutive stations
    far = STATIONS >= 1000
    V_far = 1.0 / np.polyfit(STATIONS[far] * ch.d, w["arrival"][far], 1)[0]
    xi_m = (w["peak_dn"] + ch.delta0) / ch.d
    Vn = nesterenko_speed(ch.c, xi_m, ch.delta0 / ch.d)
    # the normalised velocity pulse of each station against the last one's (shape steadiness):
    # both on the time axis centred at their arrivals (cubic splines of the 1 µs samples)
    from scipy.interpolate import CubicSpline

    tau = np.linspace(-4, 4, 801) * ch.d / V_far
    s_last = CubicSpline(rec.t - w["arrival"][-1], rec.v[:, -1] / w["peak_v"][-1])(tau)
    shape_dev = [float(np.max(np.abs(CubicSpline(rec.t - w["arrival"][k], rec.v[:, k] / w["peak_v"][k])(tau) - s_last)))
                 for k in range(STATIONS.size)]

    out = dict(N=N_TRUTH, dt=DT_TRUTH, steps=rec.steps, seconds=rec.seconds, per_step=rec.seconds / rec.steps,
               energy_drift=rec.energy_drift / rec.energy_scale, pulse_energy=rec.energy_scale,
               stations=STATIONS.tolist(), arrival=w["arrival"].tolist(), peak_dn=w["peak_dn"].tolist(),
               peak_v=w["peak_v"].tolist(), fwhm_d=w["fwhm_d"].tolist(), speed_all=w["speed"], speed=V_far,
               xi_m=xi_m.tolist(), nesterenko=Vn.tolist(), xi0=ch.delta0 / ch.d, c=ch.c, c0=ch.sound_speed,
               v_closed=(Vn * (xi_m - ch.delta0 / ch.d)).tolist(), shape_dev=shape_dev,
               fr=((xi_m * ch.d / ch.delta0) ** 1.5).tolist(),
               fwhm_closed=[nesterenko_fwhm(ch.c, ch.d, x, ch.delta0 / ch.d) / ch.d for x in xi_m],
               snaps={str(s): rec.extra["snaps"][k][s - 30: s + 15].tolist() for s, k in snaps.items()})
    frames = dict(t=rec.frames_t, v=rec.frames_v)
    return out, rec, frames


def truth_step_error():
    """The truth's step error: stations to 1000 on 1 100 spheres at Δt and Δt/4."""
    ch = HertzChain.from_material(1100, F0=F0, **STRING_MATERIAL)
    u0, v0 = ch.gaussian_pulse(AMP, SIGMA, 0.0)
    st = STATIONS[STATIONS <= 1000]
    t_end = 1006 * ch.d / V_GUESS
    res = {}
    for dt in (DT_TRUTH, DT_TRUTH / 4):
        rec = run(ch, u0, v0, dt, t_end, st, every=int(round(2 * DT / dt)), energy_every=1)
        res[dt] = (settled_wave(rec, st, ch.d, baseline_dn=ch.delta0), rec.energy_drift / rec.energy_scale)
    a, b = res[DT_TRUTH][0], res[DT_TRUTH / 4][0]
    return dict(arrival=float(np.max(np.abs(a["arrival"] - b["arrival"])) / b["arrival"][-1]),
                peak_v=float(np.max(np.abs(a["peak_v"] / b["peak_v"] - 1))),
                peak_dn=float(np.max(np.abs(a["peak_dn"] / b["peak_dn"] - 1))),
                speed=float(a["speed"] / b["speed"] - 1), drift=[res[DT_TRUTH][1], res[DT_TRUTH / 4][1]])


def string_cli(N, dt, t_end, out, output_every, extra=()):
    cmd = [sys.executable, "-m", "mpdem_petsc", "-scene", "string", "-particles", str(N), "-dynamics", "-preload",
           "-Fx", str(F0), "-Fy", "0", "-pulse", "u", "-pulse_amplitude", str(AMP), "-pulse_center", "0",
           "-pulse_width", str(SIGMA), "-ts_max_time", repr(t_end), "-output_every", str(output_every),
           "-output", out, *extra]
    if dt:
        cmd += ["-ts_time_step", repr(dt)]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, env=ENV, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    if p.returncode:
        raise RuntimeError(f"{' '.join(cmd)}: exit {p.returncode}\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}")
    m = re.search(r"dynamics in ([0-9.]+) s", p.stdout)
    steps = re.search(r"(\d+) time steps of ([0-9.e+-]+) s", p.stdout)
    shown = ["python"] + [("string.h5" if c == out else c) for c in cmd[1:]]
    return dict(cmd=" ".join(shown), wall=wall, dynamics=float(m.group(1)) if m else None,
                steps=int(steps.group(1)) if steps else None, dt=float(steps.group(2)) if steps else None)


def string_vs_truth(tmp, truth_rec, N=N_STRING, last=STRING_LAST, dt=DT, snaps=True):
    """The project's string (CLI) on N spheres to station ``last`` at step dt, every 2nd step
    stored, against the truth's records subsampled to the same times: arrival, peaks, FWHM, and
    the shape in the co-moving frame (each station's velocity pulse normalised by its peak and
    centred at its own arrival, cubic splines, ±4 spacings: the shape without the arrival shift)."""
    import h5py
    from scipy.interpolate import CubicSpline

    ch = HertzChain.from_material(N, F0=F0, **STRING_MATERIAL)
    st = STATIONS[STATIONS <= last]
    t_end = float(np.ceil((last + 5) * ch.d / V_GUESS / (SAMPLE * dt)) * SAMPLE * dt)  # on the sampling grid
    out = os.path.join(tmp, "string.h5")
    info = string_cli(N, dt, t_end, out, SAMPLE)
    with h5py.File(out) as f:
        t = f["time"][:]
        q = f["particles/q"][:, :, 0]
        v = f["particles/v"][:, :, 0]
    os.remove(out)
    on = np.abs(t / (SAMPLE * dt) - np.round(t / (SAMPLE * dt))) < 1e-6  # (a clipped last step is dropped)
    t, q, v = t[on], q[on], v[on]
    u0, v0 = ch.gaussian_pulse(AMP, SIGMA, 0.0)
    init = float(np.max(np.abs(q[0] - u0)))
    wp = settled_wave(_class_rec(t, v[:, st], q[:, st] - q[:, st + 1]), st, ch.d, baseline_dn=ch.delta0)
    sub = int(round(SAMPLE * dt / DT_TRUTH))
    cols = np.searchsorted(STATIONS, st)
    nt = t.size
    tt = truth_rec.t[::sub][:nt]
    bad = np.flatnonzero(np.abs(tt - t[: tt.size]) > 1e-3 * dt) if tt.size == t.size else [-1]
    assert len(bad) == 0, (tt.size, t.size, bad[:5], t[-3:], tt[-3:])
    wt = settled_wave(_class_rec(tt, truth_rec.v[::sub, cols][:nt], truth_rec.dn[::sub, cols][:nt]), st, ch.d,
                      baseline_dn=ch.delta0)
    tau = np.linspace(-4, 4, 801) * ch.d / wt["speed"]
    shape = []
    for k in range(st.size):
        a = CubicSpline(t - wp["arrival"][k], v[:, st[k]] / wp["peak_v"][k])(tau)
        b = CubicSpline(tt - wt["arrival"][k], truth_rec.v[::sub, cols[k]][:nt] / wt["peak_v"][k])(tau)
        shape.append(float(np.max(np.abs(a - b))))
    res = dict(info, stations=st.tolist(), init_diff=init, per_step=info["dynamics"] / info["steps"],
               arrival=wp["arrival"].tolist(), peak_v=wp["peak_v"].tolist(), peak_dn=wp["peak_dn"].tolist(),
               fwhm_d=wp["fwhm_d"].tolist(), speed=wp["speed"], shape_dev=shape,
               d_arrival=((wp["arrival"] - wt["arrival"]) / wt["arrival"]).tolist(),
               d_peak_v=(wp["peak_v"] / wt["peak_v"] - 1).tolist(), d_peak_dn=(wp["peak_dn"] / wt["peak_dn"] - 1).tolist(),
               d_fwhm=(wp["fwhm_d"] - wt["fwhm_d"]).tolist(), d_speed=wp["speed"] / wt["speed"] - 1)
    if snaps:
        res["snaps"] = {}
        for s, ts in snap_times().items():
            k = int(np.argmin(np.abs(t - ts)))
            assert abs(t[k] - ts) < 1e-3 * dt, (t[k], ts)
            res["snaps"][str(s)] = dict(t=float(t[k]), v=v[k, s - 30: s + 15].tolist(), i0=s - 30)
    return res


def costs(tmp):
    """Per step at 10⁴ spheres, implicit (Δt = 2 µs) and explicit (its own step): the difference of
    two runs of n and 3n steps over 2n steps (the set-up, the static preload solve and the
    explicit step's estimate, cancels)."""
    out = os.path.join(tmp, "cost.h5")
    res = {}
    for name, dt, n, extra in (("implicit", DT, 100, ()), ("explicit", None, 1000, ("-ts_type", "basicsymplectic"))):
        runs = []
        for k in (1, 3):
            if dt:
                runs.append(string_cli(N_TRUTH, dt, k * n * dt, out, 10**6, extra=extra))
            else:
                runs.append(string_cli(N_TRUTH, None, 1.0, out, 10**6, extra=extra + ("-ts_max_steps", str(k * n))))
        a, b = runs
        res[name] = dict(b, per_step=(b["dynamics"] - a["dynamics"]) / (b["steps"] - a["steps"]),
                         setup=a["dynamics"] - n * (b["dynamics"] - a["dynamics"]) / (b["steps"] - a["steps"]))
    os.remove(out)
    return res


def xt_figure(data, frames):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr, st = data["truth"], data["string"]
    fig = plt.figure(figsize=(13, 5.2))
    gs = fig.add_gridspec(3, 2, width_ratios=[1.5, 1])
    a = fig.add_subplot(gs[:, 0])
    vv = np.abs(np.asarray(frames["v"], dtype=float)) / max(tr["peak_v"])
    pool = max(vv.shape[1] // 500, 1)  # the largest |v| of each group of spheres: the wave stays visible
    n = vv.shape[1] // pool * pool
    vp = vv[:, :n].reshape(vv.shape[0], -1, pool).max(axis=2)
    im = a.imshow(np.log10(np.maximum(vp, 1e-4)), aspect="auto", origin="lower", cmap="magma", vmin=-4, vmax=0,
                  extent=[0, n, frames["t"][0] * 1e3, frames["t"][-1] * 1e3], interpolation="nearest")
    a.plot(tr["stations"], np.asarray(tr["arrival"]) * 1e3, "c+", ms=7, label="arrival at the stations")
    tt = np.linspace(0, frames["t"][-1], 50)
    a.plot(tt * tr["c0"] / (2 * STRING_MATERIAL["R"]), tt * 1e3, "w:", lw=1, label=f"sound speed c0 = {tr['c0']:.0f} m/s")
    a.set_xlim(0, n)
    a.set_ylim(frames["t"][0] * 1e3, frames["t"][-1] * 1e3)
    a.set_xlabel("sphere")
    a.set_ylabel("t (ms)")
    a.set_title(f"truth, {tr['N']} spheres, F0 = {F0} N: the solitary wave at {tr['speed']:.1f} m/s "
                f"= {tr['speed'] / tr['c0']:.2f} c0", fontsize=10)
    a.legend(loc="upper left", fontsize=8)
    fig.colorbar(im, ax=a, label="log10 |v| / v_peak (max over groups of spheres)")
    for row, (key, sn) in enumerate(sorted(st["snaps"].items(), key=lambda kv: int(kv[0]))):
        b = fig.add_subplot(gs[row, 1])
        x = np.arange(sn["i0"], sn["i0"] + len(sn["v"]))
        tv = np.asarray(tr["snaps"][key])
        b.plot(x, tv * 1e3, "k-", lw=1, label="truth (independent chain)")
        b.plot(x, np.asarray(sn["v"]) * 1e3, "o", color="C1", ms=3.5, mfc="none", label="project's string")
        rel = np.max(np.abs(np.asarray(sn["v"]) - tv)) / np.max(tv)
        lag = abs(st["d_speed"]) * int(key)
        b.set_title(f"t = {sn['t'] * 1e3:.3f} ms: |string - truth| ≤ {rel:.1e} v_peak, "
                    f"its wave {lag:.2f} d behind (its 2 µs step)", fontsize=8)
        b.set_ylabel("v (mm/s)", fontsize=8)
        b.tick_params(labelsize=8)
        if row == 0:
            b.legend(fontsize=7, loc="upper left")
        if row == len(st["snaps"]) - 1:
            b.set_xlabel("sphere")
    fig.tight_layout()
    fig.savefig(os.path.join(OUT, "solitary_xt.png"), dpi=110)
    plt.close(fig)


def page(data):
    tr, st, se, co = data["truth"], data["string"], data["truth_error"], data["costs"]
    S = np.asarray(tr["stations"])
    L = ["# The all-particle truth of a strongly nonlinear pulse (issue 24)", "",
         "`python bench/solitary.py` (this page, `solitary_data.json`, `solitary_xt.png`); the chain is "
         "`tests/solitary_chain.py`, the closed forms docs/theory/solitary.md, the fast checks "
         "`tests/dynamic/test_solitary.py`.", "",
         f"Scene: the preset string's spheres (E = 29 GPa, ν = 0.25, R = 5 mm, ρ = 2500 kg/m³), the last fixed, "
         f"preload F0 = {F0} N held on sphere 1 (ξ0 = {tr['xi0']:.3e}, sound speed c0 = {tr['c0']:.1f} m/s, "
         f"c = √(A d^{{5/2}}/m) = {tr['c']:.1f} m/s), the project's packet `-pulse u -pulse_amplitude {AMP} "
         f"-pulse_center 0 -pulse_width {SIGMA}` (an impact of {AMP} m/s on sphere 1).  The wave: "
         f"F_m/F0 = {tr['fr'][-1]:.1f}, V = {tr['speed']:.2f} m/s = {tr['speed'] / tr['c0']:.3f} c0.", "",
         "## 1. The truth over 10⁴ spacings", "",
         f"{tr['N']} spheres, velocity Verlet Δt = {tr['dt'] * 1e6:g} µs, {tr['steps']} steps in {tr['seconds']:.1f} s "
         f"({tr['per_step'] * 1e6:.0f} µs a step with the energy evaluated every step); energy "
         f"max |H(t) - H(0)| = {tr['energy_drift']:.2e} of the pulse's energy ({tr['pulse_energy']:.3e} J).  "
         f"Step error (the same state on 1 100 spheres at Δt/4, stations ≤ 1000): arrival {se['arrival']:.1e} of "
         f"the travel time, peak velocity {se['peak_v']:.1e}, peak overlap {se['peak_dn']:.1e}, speed {se['speed']:+.1e}.", "",
         "| station (sphere) | arrival (ms) | peak v (mm/s) | peak overlap − δ0 (µm) | FWHM of v (d) | V_s closed form (m/s) | shape dev. |",
         "|---:|---:|---:|---:|---:|---:|---:|"]
    for k, s in enumerate(S):
        L.append(f"| {s} | {tr['arrival'][k] * 1e3:.5f} | {tr['peak_v'][k] * 1e3:.4f} | {tr['peak_dn'][k] * 1e6:.5f} | "
                 f"{tr['fwhm_d'][k]:.3f} | {tr['nesterenko'][k]:.2f} | {tr['shape_dev'][k]:.1e} |")
    far = S >= 1000
    Vn = float(np.mean(np.asarray(tr["nesterenko"])[far]))
    vcl = float(np.mean(np.asarray(tr["v_closed"])[far]))
    vm = float(np.mean(np.asarray(tr["peak_v"])[far]))
    L += ["", "Shape dev.: the largest difference of the station's velocity pulse, normalised by its peak and centred "
          "at its arrival, from the last station's (a steady shape; cubic splines of the samples, ±4 spacings).", "",
          "## 2. Against the closed form", "",
          f"* Speed (stations 1000 … 10⁴, a line through the arrivals): {tr['speed']:.3f} m/s; Nesterenko's "
          f"V_s(ξ_m, ξ0) at the measured peak {Vn:.3f} m/s: {tr['speed'] / Vn - 1:+.2%} (the discrete excess of a "
          f"wave of F_m/F0 ≈ {tr['fr'][-1]:.0f}; it is +1.24 % without preload and → 0 as F_m/F0 → 1, "
          "tests/dynamic/test_solitary.py).",
          f"* Peak velocity {vm * 1e3:.4f} mm/s against the long-wave travelling wave's V_s(ξ_m − ξ0) = "
          f"{vcl * 1e3:.4f} mm/s: {vm / vcl - 1:+.2%}.",
          f"* Width: FWHM of the velocity pulse {np.mean(np.asarray(tr['fwhm_d'])[far]):.3f} d against the "
          f"precompressed long-wave wave's {np.mean(np.asarray(tr['fwhm_closed'])[far]):.3f} d "
          f"({np.mean(np.asarray(tr['fwhm_d'])[far]) / np.mean(np.asarray(tr['fwhm_closed'])[far]) - 1:+.1%}; "
          "without preload the long-wave FWHM is 1.81 d of a support 5πd/√10 = 4.97 d, the discrete wave's 1.58 d: "
          "the discrete wave is narrower and faster).",
          f"* Amplitude: the peak overlap changes by {np.ptp(np.asarray(tr['peak_dn'])[far]) / np.mean(np.asarray(tr['peak_dn'])[far]):.1e} "
          "of itself from station 1000 to 10⁴ (a solitary wave: no decay).", "",
          "## 3. The project's string against the truth", "",
          f"`{st['cmd']}`: {st['steps']} implicit steps (the trapezoidal rule) in {st['dynamics']:.1f} s "
          f"({st['per_step'] * 1e3:.2f} ms a step; {st['wall']:.1f} s the whole process); initial state equal to "
          f"{st['init_diff']:.1e} m (the project's quadrature of the packet's displacement).", "",
          "| station | arrival string − truth (/ travel) | peak v string/truth − 1 | peak overlap string/truth − 1 | FWHM string − truth (d) | shape (co-moving) |",
          "|---:|---:|---:|---:|---:|---:|"]
    da, dv, dd, dw = (np.asarray(st[k]) for k in ("d_arrival", "d_peak_v", "d_peak_dn", "d_fwhm"))
    snap_dev = {k: float(np.max(np.abs(np.asarray(sn["v"]) - np.asarray(tr["snaps"][k]))) / np.max(tr["snaps"][k]))
                for k, sn in st["snaps"].items()}
    for k, s in enumerate(st["stations"]):
        L.append(f"| {s} | {da[k]:+.2e} | {dv[k]:+.2e} | {dd[k]:+.2e} | {dw[k]:+.4f} | {st['shape_dev'][k]:.1e} |")
    cv = data["string_half_step"]
    L += ["", "Both measured on the same samples (every 4 µs).  Shape (co-moving): the largest difference of the "
          "station's velocity pulse, normalised by its peak and centred at its own arrival, string against truth.  "
          "The velocity field along the chain at "
          + ", ".join(f"t = {st['snaps'][k]['t'] * 1e3:.3f} ms" for k in sorted(st["snaps"], key=int))
          + " differs by " + ", ".join(f"{snap_dev[k]:.1e}" for k in sorted(st["snaps"], key=int))
          + " of the peak velocity (the figure's right panels): there the string's speed difference "
          f"({st['d_speed']:+.1e}) has moved its wave by {abs(st['d_speed']) * st['stations'][-1]:.2f} spacings at sphere "
          f"{st['stations'][-1]}.", "",
          f"Halving the string's step ({cv['cmd'].split(' -particles ')[1].split()[0]} spheres to station "
          f"{cv['stations'][-1]}, Δt = {cv['dt'] * 1e6:g} µs): arrival {np.max(np.abs(cv['d_arrival'])):.1e}, peak v "
          f"{np.max(np.abs(cv['d_peak_v'])):.1e}, peak overlap {np.max(np.abs(cv['d_peak_dn'])):.1e}, against "
          f"{np.max(np.abs(da[:len(cv['stations'])])):.1e}, {np.max(np.abs(dv[:len(cv['stations'])])):.1e}, "
          f"{np.max(np.abs(dd[:len(cv['stations'])])):.1e} at 2 µs: the difference is the step's (second order; the "
          "truth's own step error at 1 µs, section 1, is 5–10× smaller).", "",
          f"Tolerance: the string agrees with the truth to {max(np.max(np.abs(da)), np.max(np.abs(dv)), np.max(np.abs(dd))):.1e} "
          "at Δt = 2 µs, and to 7e-6 once both are extrapolated to Δt = 0 (`tests/dynamic/test_solitary.py`): they are "
          "the same model.  The moving window will be held to 1 % (issue 24); the truth (≤ 4e-4 here) and the "
          "string at this step (≤ 3e-3) are both well inside a tenth of it.", "",
          "![x–t picture of the truth and the string against it](solitary_xt.png)", "",
          "## 4. Cost per step (10⁴ spheres)", "",
          "Per step: the string's from two runs of n and 3n steps (the set-up cancels; n = 100 implicit, 1000 "
          "explicit); the chain's from the truth's run.", "",
          "| model | step (µs) | cost a step (ms) | steps for the 10⁴ travel | projected (s) |", "|---|---:|---:|---:|---:|"]
    t_travel = tr["arrival"][-1]
    for name, c in (("truth: numpy chain, velocity Verlet (energy every step)", dict(dt=tr["dt"], per_step=tr["per_step"])),
                    ("project string, implicit alpha2 (trapezoidal)", co["implicit"]),
                    ("project string, explicit basicsymplectic (its own stable step)", co["explicit"])):
        ns = t_travel / c["dt"]
        L.append(f"| {name} | {c['dt'] * 1e6:.4g} | {c['per_step'] * 1e3:.3f} | {ns:.3g} | {ns * c['per_step']:.3g} |")
    L += ["", "The explicit string's step is set by the spheres' rotation modes (k_r of eq. 66), which an axial "
          "pulse never excites; the implicit string at Δt = 2 µs is as accurate as section 3 shows.  One run each "
          f"on a shared 2-core machine, load average {data['load_before'][0]:.1f} before and "
          f"{data['load_after'][0]:.1f} after the bench ({data['bench_seconds']:.0f} s in all): the costs are "
          "indicative; their ratios matter.", "",
          "## What the project's options express", "",
          "Everything of this scene: `-preload -Fx` (the held preload), `-pulse u` with a narrow σ at x = 0 (an "
          "impact on sphere 1, with the long-wave displacement of the packet, reproduced by the chain), the fixed "
          "last sphere.  Not expressible: a solitary wave as the initial state (the packet is a Gaussian in "
          "velocity with the long-wave displacement, not Nesterenko's profile), an impact with no initial "
          "overlap change (the packet's displacement F(0) = aσ√(π/2)/c0 compresses the first contact), and a "
          "striker of another mass; none is needed here, the impact forms the wave within ~50 spheres.", ""]
    with open(os.path.join(OUT, "SOLITARY.md"), "w") as f:
        f.write("\n".join(L))


def main():
    if "--plots" in sys.argv:
        data = json.load(open(DATA))
        page(data)
        print("wrote bench/SOLITARY.md (no figure: the frames are not stored)")
        return
    t0 = time.perf_counter()
    data = {"load_before": os.getloadavg()}
    tr, rec, frames = truth()
    data["truth"] = tr
    print(f"truth: {tr['steps']} steps {tr['seconds']:.1f} s, V {tr['speed']:.3f} m/s", flush=True)
    data["truth_error"] = truth_step_error()
    print("truth step error", data["truth_error"], flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        data["string"] = string_vs_truth(tmp, rec)
        data["string_half_step"] = string_vs_truth(tmp, rec, N=220, last=200, dt=DT / 2, snaps=False)
        print(f"string: {data['string']['steps']} steps {data['string']['dynamics']:.1f} s", flush=True)
        data["costs"] = costs(tmp)
        print("costs", {k: v["per_step"] for k, v in data["costs"].items()}, flush=True)
    data["bench_seconds"] = time.perf_counter() - t0
    data["load_after"] = os.getloadavg()
    with open(DATA, "w") as f:
        json.dump(data, f, indent=1)
    xt_figure(data, frames)
    page(data)
    print(f"wrote {os.path.join(OUT, 'SOLITARY.md')} in {data['bench_seconds']:.0f} s")


if __name__ == "__main__":
    main()
