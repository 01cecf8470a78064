"""The scales of a dynamic run (`dynamic.integrator.TimeIntegrator`): the default time step and final
time (half the axial transit time of the smallest cell; one crossing of the scene by the slowest
axial wave), the frequency ω_ex the initial state excites and whether the step resolves it, the
reference and the peak overlap of the run's motion, and the force scale of the packet that sets
the implicit steps' SNES tolerance.
"""

from __future__ import annotations

import numpy as np

from mpdem_petsc.dynamic import driving
from mpdem_petsc.errors import SceneError
from mpdem_petsc.model import chain

__all__ = ["RunScales"]


class RunScales:
    """The scales of the module docstring, as the methods of a `dynamic.integrator.TimeIntegrator` (its
    base class): they read its problem ``pb``, scene parameters ``p``, ``mass``, ``energies``,
    reference ``overlap``, base state ``x_base`` and first step ``_dt0``, and write its ``result``."""

    def _reference_overlap(self) -> float:
        pb = self.pb
        if not pb.Nc:
            return 0.0
        if self.p["preload"]:
            dn = pb.state.base_kin[0]
            med = float(np.median(dn)) if dn.size else 0.0
            if pb.mpisize > 1:
                med = pb.comm.tompi4py().allreduce(med) / pb.mpisize
            return med
        m = self.mass.sphere[0]
        return chain.reference_overlap(pb.law, max(abs(self.p["Fx"]), abs(self.p["Fy"])),
                                         abs(self.p["pulse_amplitude"]) if self.p["pulse"] != "none" else 0.0, m)

    def _peak_overlap(self) -> float:
        """The largest overlap the run's motion can make (`model.chain.peak_overlap`), 0 without
        contacts."""
        pb, p = self.pb, self.p
        if not pb.Nc:
            return 0.0
        m = self.mass.sphere[0]
        return chain.peak_overlap(pb.law, abs(p["Fx"]), bool(p["preload"]), p["pulse"],
                                    p["pulse_amplitude"] if p["pulse"] != "none" else 0.0, p["pulse_wavelength"], m)

    def time_scales(self) -> tuple[float, float]:
        """(dt, final time) defaults: half the axial transit time of the smallest cell, one
        crossing of the scene by the slowest axial wave."""
        pb = self.pb
        c_de, c_fe = driving.wave_speeds(pb, self.mass, self.p.get("fe_rho", 2500.0), 0, 1.0, self.overlap)
        speeds = [c for c in (c_de, c_fe) if c]
        if not speeds:
            raise SceneError("no wave speed: the scene has no stiffness at rest (give -preload or a load)")
        h = driving.spacing(pb.layout)
        lo, hi = driving.extent(pb.layout)
        return 0.5 * h / max(speeds), (hi - lo) / min(speeds)

    def excited_frequency(self, U, V) -> float:
        """ω_ex (rad/s) of the initial state (issue 20, item 4): the largest of the frequency
        below which 99.9 % of the packet's energy lies (its profile's spectrum on its branch,
        `dynamic.driving.excited_branch_omega`, for each model it lies on) and the
        energy-weighted rms frequencies of its velocity and displacement shapes against the
        run's own operators (`dynamic.driving.rayleigh_omega`: what any part of the state on a higher
        branch adds).  0 without a packet."""
        p, pb = self.p, self.pb
        if p["pulse"] == "none":
            return 0.0
        win = self.window  # the rank's window of the state (`system.window`)
        u0, v0 = self.read_window(U).copy(), self.read_window(V).copy()
        width = p["pulse_width"] or 5.0 * driving.spacing(pb.layout)
        w_de, w_fe = driving.excited_branch_omega(pb, self.mass, p.get("fe_rho", 2500.0), p["pulse"], width,
                                                  p["pulse_wavelength"], self.overlap)
        amp = np.abs(v0)
        on_de = pb.Np and win.max(amp[: win.nPw].max(initial=0.0)) > 0.0
        on_fe = pb.Ne and win.max(amp[win.nPw :].max(initial=0.0)) > 0.0
        w = max(w_de if on_de and w_de else 0.0, w_fe if on_fe and w_fe else 0.0)
        scale = 1e-4 * (self.overlap if pb.Nc and self.overlap > 0.0 else 1e-6 * driving.spacing(pb.layout))
        for shape in (v0, u0):
            w = max(w, driving.rayleigh_omega(self.energies, self.x_base, shape, scale))
        return float(w)

    def _judge_resolution(self, dt: float):
        """Record ω_ex and ω_ex·Δt; a step that does not resolve the excited band (ω_ex·Δt above
        `dynamic.driving.RESOLVED_OMEGA_DT`) is said on stdout (the summary) and in the results file."""
        w = getattr(self, "omega_excited", 0.0)
        self.result.omega_excited = w or None
        if not w:
            return
        wdt = w * dt
        self.result.omega_dt = wdt
        if wdt > driving.RESOLVED_OMEGA_DT:
            self.result.dt_note = (
                f"the time step {dt:.4g} s does not resolve the frequencies the initial state excites: "
                f"omega_ex*dt = {wdt:.3g} > {driving.RESOLVED_OMEGA_DT:g} (omega_ex = {w:.4g} rad/s; the trapezoidal "
                f"rule's frequency error there ~ (omega dt)^2/12 = {wdt * wdt / 12:.2g}); a step <= "
                f"{driving.RESOLVED_OMEGA_DT / w:.4g} s resolves them")

    def _inertia_scale(self) -> float:
        """A force scale of the packet: mass·velocity/time step (N)."""
        if self.p["pulse"] == "none":
            return 0.0
        m = float(np.max(self.mass.sphere)) if self.pb.Np else self.window.max(float(
            np.max(np.abs(self.mass.blocks_unweighted), initial=0.0)))
        return m * abs(self.p["pulse_amplitude"]) / self._dt0
