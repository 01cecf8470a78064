"""The wave scene's run and its measurement (issue 15): how much of a packet the overlap
reflects, transmits and keeps.

`WaveIntegrator` is the `dynamic.integrator.TimeIntegrator` of a wave scene's runs: the packet is the
exact right-going Bloch packet of `model.chain` (on the spheres of B^DE, the same in the
coupled run and the truth run), the time step and the final time are the scene's (`scene.wave`:
the final time is the measurement time t_m).

The measurement (`measure`) uses the wave's energy, the kinetic energy plus the elastic
energy above the preload's tangent plane (`system.energy.Energies.potential_excess`; with the held
end force this sum is conserved, decision DY-4), by region (partitioned, eqs. 110-121):

    E_inc    all of it at t = 0 (the packet lies in B^DE: its share there is reported)
    E_refl   in B^DE at t_m (the packet has crossed the overlap, its reflection has left it,
             nothing has come back from either end)
    E_trans  in B̄ at t_m
    E_rest   in B̂ and B̃ at t_m, plus what damping took (none by default)

so that E_refl + E_trans + E_rest - E_inc is the integrator's energy error (reported as
``balance``, relative to E_inc).  The truth run (the string as particles only, up to the
clamp) gives ``leakage``, its own energy left of x_m at t_m (what the window lets through
without any interface), and the transmitted wave's shape: ``l2`` is the relative L2
difference of the rod's nodal velocity of the packet's field in B̄ (corner nodes; for v the
middle nodes too) and the truth's sphere velocity at the same x.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from mpdem_petsc.model.chain import chain_at_preload
from mpdem_petsc.model.opening import OpeningHertzMindlin
from mpdem_petsc.scene.wave import law_of_wave
from mpdem_petsc.simulation import solve
from mpdem_petsc.studies.sharp import closed_form_reflection, run_sharp


@dataclass
class WaveMeasurement:
    """The energies of a wave run (module docstring), J, and their fractions of E_inc."""

    E_inc: float
    E_refl: float
    E_trans: float
    E_rest: float
    balance: float  # (E_refl + E_trans + E_rest - E_inc)/E_inc
    start_in_de: float  # share of E_inc in B^DE at t = 0
    t_measure: float
    plateau: float  # largest change of E_refl/E_inc over the last 10 % of the window
    leakage: float | None = None  # the truth run's energy left of x_m at t_m, / its E_inc
    l2: float | None = None  # transmitted wave against the truth (relative L2)
    l2_shifted: float | None = None  # the same against the truth shifted by ``shift`` (m): the shape alone
    shift: float | None = None

    @property
    def reflected(self) -> float:
        return self.E_refl / self.E_inc

    @property
    def transmitted(self) -> float:
        return self.E_trans / self.E_inc

    @property
    def rest(self) -> float:
        return self.E_rest / self.E_inc

    def as_dict(self) -> dict:
        return dict(asdict(self), reflected=self.reflected, transmitted=self.transmitted, rest=self.rest)


def _wave_energy(frame) -> np.ndarray:
    """(2, 4) kinetic + excess elastic energy by model × region."""
    return frame.kinetic + frame.excess


def measure_coupled(rr) -> WaveMeasurement:
    """E_inc … E_rest of a coupled wave run ``rr`` (`io.frames.DynamicRunResult`)."""
    f0, f1 = rr.frames[0], rr.frames[-1]
    E0, E1 = _wave_energy(f0), _wave_energy(f1)
    inc = float(E0.sum())
    refl, trans = float(E1[:, 0].sum()), float(E1[:, 3].sum())
    rest = float(E1[:, 1:3].sum() + f1.dissipated.sum())
    t = rr.time
    late = t >= 0.9 * t[-1]
    de = np.array([_wave_energy(f)[:, 0].sum() for f, keep in zip(rr.frames, late) if keep])
    return WaveMeasurement(E_inc=inc, E_refl=refl, E_trans=trans, E_rest=rest,
                           balance=(refl + trans + rest - inc) / inc, start_in_de=float(E0[:, 0].sum()) / inc,
                           t_measure=float(t[-1]), plateau=float(np.max(np.abs(de - refl))) / inc)


def string_energy_left_of(rr, p, x_cut: float, frame) -> tuple[float, float]:
    """(energy left of ``x_cut``, all of it) of a particles-only run's ``frame``: kinetic energy
    of the spheres by centroid, excess contact energy by contact point."""
    lay = rr.layout
    law = OpeningHertzMindlin.of(law_of_wave(p))
    chain = chain_at_preload(law, p["de_rho"], p["Fx"])
    mass = np.array([chain.m, chain.m, chain.Ip])
    v = frame.v[: rr.nP].reshape(-1, 3)
    kin = 0.5 * (mass[None, :] * v * v).sum(axis=1)
    kin[lay.particle_role == 3] = 0.0  # the fixed sphere
    q, q0 = frame.x[: rr.nP].reshape(-1, 3), rr.x_base[: rr.nP].reshape(-1, 3)
    exc = law.excess_parts(law.kinematics(q[:-1], q[1:]), law.kinematics(q0[:-1], q0[1:])).sum(axis=0)
    left = kin[lay.xp < x_cut].sum() + exc[lay.contact_points < x_cut].sum()
    return float(left), float(kin.sum() + exc.sum())


def transmitted_l2(coupled, truth, p) -> tuple[float, float, float]:
    """(relative L2 difference of the transmitted wave in B̄ and the truth's at the last frame
    (module docstring); the same with the truth shifted along x by the best s in ±λ; that s)."""
    comp = 0 if p["pulse"] == "u" else 1
    lay = coupled.layout
    nodes = lay.nodes
    tol = 1e-9 * max(1.0, abs(nodes[-1]))
    fe_v = coupled.frames[-1].v[coupled.nP : coupled.nP + coupled.nD]
    x = [nodes]
    vals = [fe_v[comp : 4 * nodes.size : 4][: nodes.size]]
    if comp == 1:
        x.append(0.5 * (nodes[:-1] + nodes[1:]))
        vals.append(fe_v[3::4])
    x, vals = np.concatenate(x), np.concatenate(vals)
    bar = (x > lay.tilde_end + tol) & (x < nodes[-1] - tol)
    vt = truth.frames[-1].v[: truth.nP].reshape(-1, 3)[:, comp]
    xt = truth.layout.xp

    def error(shift):
        ref = np.interp(x[bar] - shift, xt, vt)
        return float(np.linalg.norm(vals[bar] - ref) / max(np.linalg.norm(ref), 1e-300))

    shifts = np.linspace(-1.0, 1.0, 801) * p["pulse_wavelength"]
    errors = np.array([error(s) for s in shifts])
    best = int(np.argmin(errors))
    return error(0.0), float(errors[best]), float(shifts[best])


def measure(results, truth=None) -> WaveMeasurement | None:
    """The measurement of a wave scene's results: the coupled run's energies, with the truth
    run's leakage and the transmitted wave's L2 error when the truth was run too (in the same
    results, or ``truth``: the truth run of another results of the same scene geometry)."""
    runs = {rr.name: rr for rr in results.runs if rr.frames}
    if truth is not None:
        runs["truth"] = truth
    p = results.parameters
    m = measure_coupled(runs["wave"]) if "wave" in runs else None
    if "truth" in runs:
        tr = runs["truth"]
        left, total = string_energy_left_of(tr, p, p["mesh_start"], tr.frames[-1])
        _, total0 = string_energy_left_of(tr, p, p["mesh_start"], tr.frames[0])
        if m is None:
            return WaveMeasurement(E_inc=total0, E_refl=left, E_trans=total - left, E_rest=0.0,
                                   balance=(total - total0) / total0, start_in_de=1.0,
                                   t_measure=float(tr.time[-1]), plateau=0.0, leakage=left / total0)
        m.leakage = left / total0
        m.l2, m.l2_shifted, m.shift = transmitted_l2(runs["wave"], tr, p)
    return m


def run_wave(petsc: dict | None = None, **overrides):
    """Resolve the wave scene with ``overrides``, run it (Python API, no results file unless
    ``output``) and measure it: (`WaveMeasurement`, the `simulation.Results`)."""

    res = solve("wave", petsc=petsc, **dict(dict(quiet=True), **overrides))  # raises a failed run's error
    return measure(res), res


def summary(results) -> str:
    """The measurement as lines for the driver's summary."""
    m = measure(results)
    if m is None:
        return ""
    p = results.parameters
    w = p["wave"]
    s = (f"  wave ({p['pulse']}, lambda/h = {w['wavelength_h']:g}, B-hat {p['hat_elements']} element(s), "
         f"rhat {p['rhat']:g}, qhat {p['qhat'][0]:g}, mass_split {p['mass_split']}) at t_m = {m.t_measure:.6g} s:\n"
         f"      E_inc {m.E_inc:.6e} J ({100 * m.start_in_de:.6f} % in B^DE at t = 0); reflected "
         f"{100 * m.reflected:.4f} %, transmitted {100 * m.transmitted:.4f} %, in the overlap "
         f"{100 * m.rest:.2e} %; balance {m.balance:+.2e}; plateau {m.plateau:.1e}\n")
    if "wave" in {rr.name for rr in results.runs}:

        cf = closed_form_reflection(p)
        s += (f"      sharp interface (the string joined to the rod at a node, no overlap): reflected "
              f"{100 * run_sharp(p)['reflected']:.4f} %" + (f" (closed form {100 * cf['packet']:.4f} %)" if cf else "")
              + "\n")
    if m.leakage is not None:
        s += (f"      truth run: energy left of x_m at t_m {m.leakage:.2e} of its E_inc"
              + (f"; transmitted wave vs truth: relative L2 error {m.l2:.3e} ({m.l2_shifted:.3e} with the truth "
                 f"moved by {1e3 * m.shift:+.2f} mm)\n" if m.l2 is not None else "\n"))
    return s


__all__ = ["WaveMeasurement", "run_wave", "measure", "measure_coupled", "string_energy_left_of",
           "transmitted_l2", "summary"]
