"""Bench part i: waves through the overlap (issue 15) — how much of a packet the coupling reflects.

    python bench/wave.py             writes section "i." of bench/REPORT.md, bench/wave_data.json and
                                     the figure docs/img/wave_reflection.png (and bench/wave_reflection.png)
    python bench/wave.py --plots     the figure and the section again from bench/wave_data.json
    python bench/wave.py --figure    the figure alone from bench/wave_data.json (no PETSc, seconds)
    python bench/wave.py --resume    keep the cases already in bench/wave_data.json, run the others
    BENCH_QUICK=1 python bench/wave.py   λ/h ∈ {4, 10} and B̂ of 2 elements only

`part_i(lines)` appends the section to a report being built (bench/run.py can call it as one
more part); run alone, this file replaces its own section of bench/REPORT.md (or appends it).

For each packet (u, v) and λ/h ∈ {3, 4, 6, 10, 20}: the truth run (the string alone, once),
the sharp-interface baseline (`mpdem_petsc.studies.sharp`, numerical, and its closed form for u), then
every setting r̂ ∈ {0, ½, 1} × q̂ ∈ {0, ½} × B̂ of 1, 2, 4 elements (`-scene wave`, mass split by
volume, lumped rod), the report's centroid split for B̂ = 2, the consistent rod mass at the
best setting, and λ/h = 1.5 and 2 (below the lumped rod's cut-off) at the best setting.
"""

import json
import os
import shutil
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
os.environ.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
os.environ.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
QUICK = os.environ.get("BENCH_QUICK") == "1"
HEADING = "## i. Waves through the overlap (issue 15)"
DATA = os.path.join(HERE, "wave_data.json")
FIGURE = os.path.join(ROOT, "docs", "img", "wave_reflection.png")
PULSES = ("u", "v")
LAMBDAS = (4, 10) if QUICK else (3, 4, 6, 10, 20)
HATS = (2,) if QUICK else (1, 2, 4)
RHATS, QHATS = (0.0, 0.5, 1.0), (0.0, 0.5)
BELOW = (1.5, 2.0)  # λ/h below the lumped rod's cut-off (λ ≈ πh)


def key(nh, rh, qh, split="volume", mass="lumped"):
    return f"nh{nh}_r{rh:g}_q{qh:g}_{split}_{mass}"


def settings():
    return [(nh, rh, qh) for nh in HATS for rh in RHATS for qh in QHATS]


# ---------------------------------------------------------------------- measuring
def one(pulse, lam, truth_res, nh, rh, qh, split="volume", mass="lumped"):
    from mpdem_petsc.studies.waves import measure, run_wave

    t0 = time.perf_counter()
    try:
        m, res = run_wave(pulse=pulse, wavelength_h=lam, hat_elements=nh, rhat=rh, qhat=(qh, qh, qh),
                          mass_split=split, fe_mass=mass, wave_runs="coupled")
    except Exception as exc:  # a refusal or a failure is a cell of its own
        return dict(error=str(exc).splitlines()[0][:160])
    if truth_res is not None:
        m = measure(res, truth=truth_res.runs[0])
    rr = res.runs[0]
    return dict(m.as_dict(), seconds=time.perf_counter() - t0, particles=rr.Np, elements=rr.Ne,
                steps=rr.steps_taken)


def block(pulse, lam, data, mass="lumped"):
    """Truth, baselines and the settings of one (packet, λ/h)."""
    from mpdem_petsc.studies.sharp import closed_form_reflection, run_sharp
    from mpdem_petsc.studies.waves import run_wave

    b = data.setdefault(pulse, {}).setdefault(f"{lam:g}", {})
    t0 = time.perf_counter()
    mt, truth = run_wave(pulse=pulse, wavelength_h=lam, wave_runs="truth")
    p = truth.parameters
    b["truth"] = dict(leakage=mt.leakage, balance=mt.balance, seconds=time.perf_counter() - t0,
                      particles=truth.runs[0].Np, t_measure=p["wave"]["t_measure"], dt=p["wave"]["dt"],
                      wavelength=p["pulse_wavelength"], h=p["wave"]["h"])
    for m in (("lumped", "consistent") if mass == "both" else (mass,)):
        b[f"sharp_{m}"] = run_sharp(dict(p, fe_mass=m))
    b["closed"] = closed_form_reflection(dict(p, fe_mass="lumped"))
    return b, truth


def run_matrix(data):
    truths = {}
    for pulse in PULSES:
        for lam in LAMBDAS:
            b, truth = block(pulse, lam, data, mass="both")
            truths[lam] = truth
            for nh, rh, qh in settings():
                k = key(nh, rh, qh)
                if k not in b:
                    b[k] = one(pulse, lam, truth, nh, rh, qh)
            for rh in RHATS:
                for qh in QHATS:
                    k = key(2, rh, qh, "centroid")
                    if k not in b:
                        b[k] = one(pulse, lam, truth, 2, rh, qh, "centroid")
            save(data)
            print(f"{pulse} lambda/h {lam:g}: done", flush=True)
        best = best_setting(data, pulse)
        nh, rh, qh = best
        for lam in LAMBDAS:
            b = data[pulse][f"{lam:g}"]
            k = key(nh, rh, qh, mass="consistent")
            if k not in b:
                b[k] = one(pulse, lam, truths[lam], nh, rh, qh, mass="consistent")
        for lam in BELOW:
            b, truth = block(pulse, lam, data)
            for split in ("volume",):
                k = key(nh, rh, qh, split)
                if k not in b:
                    b[k] = one(pulse, lam, truth, nh, rh, qh, split)
        save(data)


def save(data):
    with open(DATA, "w") as f:
        json.dump(data, f, indent=1)


def best_setting(data, pulse):
    """The setting that is below the sharp baseline at the most λ/h ≥ 4, then has the smallest
    largest reflection over λ/h ≥ 6 (volume split, lumped rod)."""
    def score(s):
        k = key(*s)
        below, worst = 0, 0.0
        for lam in LAMBDAS:
            b = data[pulse][f"{lam:g}"]
            r = b.get(k, {}).get("reflected")
            if r is None:
                return (1, np.inf)
            if lam >= 4 and r < b["sharp_lumped"]["reflected"]:
                below += 1
            if lam >= 6:
                worst = max(worst, r)
        return (-below, worst)

    return min(settings(), key=score)


# ---------------------------------------------------------------------- the section
def pct(x, digits=3):
    if x is None:
        return "–"
    return f"{100 * x:.{digits}g}"


def cell(b, k, base=None):
    r = b.get(k, {})
    if "error" in r:
        return "error"
    x = r.get("reflected")
    if x is None:
        return "–"
    s = pct(x)
    return f"**{s}**" if base is not None and x < base else s


def section(lines, data):
    lines += [HEADING, "", "Command: `python bench/wave.py` (this section, `bench/wave_data.json`, "
              "`docs/img/wave_reflection.png`).  The scene: `python -m mpdem_petsc -scene wave` (docs/guide/waves.md"
              "); decisions WA-1–WA-8 (docs/design/decisions/waves.md).", ""]
    any_block = data[PULSES[0]][f"{LAMBDAS[0]:g}"]["truth"]
    lines += [f"Reflected energy E_refl/E_inc in % (the wave's energy in B^DE when the packet has passed, "
              f"`mpdem_petsc.studies.waves`); h = 4 sphere spacings = {100 * any_block['h']:g} cm, the packet's "
              "σ = λ, 1 mm/s peak on the 1 kN preload, the rod calibrated to the chain and lumped, the mass of a "
              "sphere on a region bound split by its volume (WA-3).  **Bold**: below the sharp-interface baseline "
              "(the string joined to the rod at a node, no overlap, `mpdem_petsc.studies.sharp`).  Every run reports its "
              "energy balance and its plateau (the change of E_refl over the window's last 10 %), both near 1e-8 of "
              "E_inc: cells below about 2e-6 % are at that noise level.", ""]
    for pulse in PULSES:
        name = "axial (u)" if pulse == "u" else "transverse (v)"
        lines += [f"### {name} packet", "", "| B̂ | r̂ | q̂ | " + " | ".join(f"λ/h = {lam:g}" for lam in LAMBDAS) + " |",
                  "|---|---|---|" + "---|" * len(LAMBDAS)]
        blocks = [data[pulse][f"{lam:g}"] for lam in LAMBDAS]
        for nh, rh, qh in settings():
            k = key(nh, rh, qh)
            lines.append(f"| {nh} | {rh:g} | {qh:g} | " + " | ".join(
                cell(b, k, b["sharp_lumped"]["reflected"]) for b in blocks) + " |")
        lines.append("| sharp | | | " + " | ".join(pct(b["sharp_lumped"]["reflected"]) for b in blocks) + " |")
        if pulse == "u":
            lines.append("| closed form | | | " + " | ".join(pct(b["closed"]["packet"]) for b in blocks) + " |")
            lines.append("| (kh)²/16, squared | | | " + " | ".join(pct(b["closed"]["small_kh"]) for b in blocks) + " |")
        lines += ["", f"The report's partition (a sphere's mass by its centroid's region), B̂ of 2 elements:", "",
                  "| r̂ | q̂ | " + " | ".join(f"λ/h = {lam:g}" for lam in LAMBDAS) + " |", "|---|---|" + "---|" * len(LAMBDAS)]
        for rh in RHATS:
            for qh in QHATS:
                k = key(2, rh, qh, "centroid")
                lines.append(f"| {rh:g} | {qh:g} | " + " | ".join(
                    cell(b, k, b["sharp_lumped"]["reflected"]) for b in blocks) + " |")
        nh, rh, qh = best_setting(data, pulse)
        kb = key(nh, rh, qh)
        lines += ["", f"Best setting (below the baseline at the most λ/h ≥ 4, then the smallest worst reflection at "
                  f"λ/h ≥ 6): **B̂ of {nh}, r̂ = {rh:g}, q̂ = {qh:g}**.  Its energies and the transmitted wave against the "
                  "truth run (the string alone):", "",
                  "| λ/h | E_refl % | E_trans % | E_rest % | balance | plateau | truth's leakage | L2 | L2 shifted (mm) "
                  "| consistent rod: E_refl % (sharp) | particles | steps | s |", "|---" * 13 + "|"]
        for lam, b in zip(LAMBDAS, blocks):
            r = b.get(kb, {})
            c = b.get(key(nh, rh, qh, mass="consistent"), {})
            if "reflected" not in r:
                continue
            lines.append(f"| {lam:g} | {pct(r['reflected'])} | {pct(r['transmitted'], 6)} | {pct(r['rest'])} | "
                         f"{r['balance']:.1e} | {r['plateau']:.0e} | {b['truth']['leakage']:.0e} | {r['l2']:.3f} | "
                         f"{r['l2_shifted']:.3f} ({1e3 * r['shift']:+.0f}) | {pct(c.get('reflected'))} "
                         f"({pct(b['sharp_consistent']['reflected'])}) | {r['particles']} | {r['steps']} | "
                         f"{r['seconds']:.1f} |")
        below = [(lam, data[pulse].get(f"{lam:g}", {})) for lam in BELOW]
        lines += ["", bands_line(pulse), "", "| λ/h | E_refl % | E_trans % | E_rest % | sharp: E_refl % |",
                  "|---|---|---|---|---|"]
        for lam, b in below:
            r = b.get(kb, {})
            if "reflected" in r:
                lines.append(f"| {lam:g} | {pct(r['reflected'])} | {pct(r['transmitted'])} | {pct(r['rest'])} | "
                             f"{pct(b['sharp_lumped']['reflected'])} |")
        lines.append("")
    secs = sum(r.get("seconds", 0.0) for pulse in data.values() for b in pulse.values() for r in b.values()
               if isinstance(r, dict))
    lines += ["![reflected energy against λ/h](wave_reflection.png)", "",
              "(The dotted verticals mark λ equal to the overlap's length, B̂ of n̂ elements plus the element of "
              "B̃; `python bench/wave.py --figure` redraws the figure from `bench/wave_data.json`.)", "",
              f"(runs of this section: {secs:.0f} s in all)", ""]


def bands_line(pulse):
    """The lumped rod's frequency bands and the chain's frequency at the short wavelengths."""
    from mpdem_petsc.scene.resolve import resolve
    from mpdem_petsc.studies.sharp import rod_bands
    from mpdem_petsc.scene.wave import law_of_wave
    from mpdem_petsc.model.chain import chain_at_preload

    p = resolve("wave", dict(pulse=pulse))
    chain = chain_at_preload(law_of_wave(p), p["de_rho"], p["Fx"])
    bands = rod_bands(p, pulse)[:2]
    h = p["wave"]["h"]
    at = ", ".join(f"{float(chain.omega(pulse, 2 * np.pi / (lam * h))) / 1e3:.1f}e3 at λ/h = {lam:g}"
                   for lam in BELOW + (3.0,))
    return (f"Short waves, best setting.  The lumped rod's {'first two bands' if len(bands) > 1 else 'band'} (rad/s, "
            f"`studies.sharp.rod_bands`): " + "; ".join(f"{0 if a < 0.01 * b else a / 1e3:.1f}e3 – {b / 1e3:.1f}e3" for a, b in bands)
            + f"; the chain's frequency: {at}.")


# ---------------------------------------------------------------------- the figure
FLOOR = 1e-9  # reflections below this are drawn at it (the runs' noise is near 1e-8 of E_inc)


def draw(fig, data):
    """The figure of ``data`` (the json of `run_matrix`) on the matplotlib Figure ``fig``: the
    reflected energy fraction against λ/h, one curve per setting, the sharp interface (and its
    closed form for u), and the overlap marked: a dotted line where the wavelength equals the
    overlap's length, B̂ of n̂ elements plus the one element of B̃, for each n̂ drawn.  Needs
    only the json and matplotlib (no PETSc), so that `--figure` redraws it from the data."""
    axes = fig.subplots(1, 2, sharey=True)
    colors = {0.0: "tab:blue", 0.5: "tab:orange", 1.0: "tab:green"}
    styles = {0.0: "-", 0.5: "--"}
    marks = {1: "o", 2: "s", 4: "^"}
    hats = sorted({nh for nh, _, _ in settings()})
    clipped = False
    for ax, pulse in zip(axes, PULSES):
        lams = [lam for lam in LAMBDAS if f"{lam:g}" in data.get(pulse, {})]
        blocks = [data[pulse][f"{lam:g}"] for lam in lams]
        for nh, rh, qh in settings():
            y = np.array([b.get(key(nh, rh, qh), {}).get("reflected", np.nan) for b in blocks], float)
            clipped |= bool(np.any(y < FLOOR))
            ax.plot(lams, np.maximum(y, FLOOR), styles[qh], marker=marks[nh], color=colors[rh], lw=0.9, ms=4,
                    label=f"B̂ of {nh}, r̂ = {rh:g}, q̂ = {qh:g}")
        ax.plot(lams, [b["sharp_lumped"]["reflected"] for b in blocks], "k-", lw=2.5, label="sharp interface (no overlap)")
        if pulse == "u":
            ax.plot(lams, [b["closed"]["packet"] for b in blocks], "k:", lw=1.5, label="sharp interface, closed form")
        ax.set_xscale("log")
        ax.set_yscale("log")
        lo = min([nh + 1 for nh in hats] + lams)
        ax.set_xlim(0.9 * lo, 1.1 * max(lams))
        ticks = sorted(set(lams) | {nh + 1 for nh in hats})
        ax.set_xticks(ticks)
        ax.set_xticklabels([f"{t:g}" for t in ticks])
        ax.minorticks_off()
        ax.axhline(0.01, color="grey", lw=0.6)
        ax.text(0.9 * lo * 1.02, 0.011, "1 %", fontsize=7, color="grey", va="bottom")
        for nh in hats:  # the overlap: λ = its length (n̂ + 1) h
            ax.axvline(nh + 1, color="0.35", lw=0.9, ls=(0, (1, 2)))
            ax.text(nh + 1, 0.02, f" λ = overlap length\n (B̂ of {nh} + B̃: {nh + 1}h)", transform=ax.get_xaxis_transform(),
                    fontsize=6.5, color="0.25", va="bottom", ha="left", rotation=90)
        ax.set_xlabel("λ/h: packet wavelength in element lengths (h = 4 sphere spacings)")
        ax.set_title(f"{'axial (u)' if pulse == 'u' else 'transverse (v)'} packet")
        ax.grid(alpha=0.3, which="major")
    axes[0].set_ylabel("E_refl / E_inc (reflected energy fraction)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=5, fontsize=7)
    fig.suptitle("energy a packet loses by reflection at the overlap (the string's B$^{DE}$ → B̂ → B̃ → rod B̄)"
                 + (f"; values below {FLOOR:g} drawn at it" if clipped else ""), fontsize=10)
    return fig


def plot(data, out=None):
    """Write the figure of ``data`` to ``out`` (default docs/img/wave_reflection.png, copied to
    bench/wave_reflection.png, which bench/REPORT.md links)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12, 6.2), layout="constrained")
    FigureCanvasAgg(fig)
    draw(fig, data)
    out = out or FIGURE
    os.makedirs(os.path.dirname(out), exist_ok=True)
    fig.savefig(out, dpi=110)
    if out == FIGURE:
        shutil.copy(FIGURE, os.path.join(HERE, "wave_reflection.png"))  # (the report links its own copy)
    return out


def part_i(lines, resume=False):
    data = {}
    if resume and os.path.exists(DATA):
        with open(DATA) as f:
            data = json.load(f)
    run_matrix(data)
    plot(data)
    section(lines, data)


def write_section(lines):
    from report_section import write_section as replace

    replace(HEADING, lines)
    print("wrote section i of bench/REPORT.md")


def main():
    if "--figure" in sys.argv:  # the figure alone, from the data: no run, no PETSc
        with open(DATA) as f:
            print(plot(json.load(f)))
        return
    import petsc4py

    petsc4py.init([])
    lines = []
    if "--plots" in sys.argv:
        with open(DATA) as f:
            data = json.load(f)
        plot(data)
        section(lines, data)
    else:
        part_i(lines, resume="--resume" in sys.argv)
    write_section(lines)


if __name__ == "__main__":
    main()
