"""The time integration of a wave scene's runs (issue 15): `WaveIntegrator` is the
`mpdem_petsc.dynamic.integrator.TimeIntegrator` of the wave scene.  The packet is the exact
right-going Bloch packet of `mpdem_petsc.model.chain` on the spheres of B^DE (the same in the
coupled run and the truth run); the time step and the final time are the scene's
(`mpdem_petsc.scene.wave`: the final time is the measurement time t_m).  The measurement of
what the overlap reflects and transmits is `mpdem_petsc.studies.waves`.
"""

from __future__ import annotations

import numpy as np

from mpdem_petsc.dynamic.driving import consistent_state
from mpdem_petsc.dynamic.integrator import TimeIntegrator
from mpdem_petsc.model.chain import bloch_packet, chain_at_preload
from mpdem_petsc.scene.wave import law_of_wave
from mpdem_petsc.system.window import owned_logical

__all__ = ["WaveIntegrator"]


class WaveIntegrator(TimeIntegrator):
    """`TimeIntegrator` with the wave scene's packet, time step and final time."""

    def time_scales(self):
        w = self.p["wave"]
        return w["dt"], w["t_measure"]

    def initial_state(self):
        U, V = super().initial_state()  # the preload, the reference state (its packet is replaced)
        p, pb = self.p, self.pb
        chain = chain_at_preload(law_of_wave(p), p["de_rho"], p["Fx"])
        xp = pb.layout.xp
        sel = np.nonzero(xp < p["mesh_start"] - 1e-9 * chain.d)[0]  # B^DE's spheres, in both runs
        disp, vel = bloch_packet(chain, p["pulse"], xp[sel], p["pulse_amplitude"], p["pulse_center"],
                                 p["pulse_width"], p["pulse_wavelength"])
        idx = (3 * sel[:, None] + np.arange(3)[None, :]).ravel()
        u0, v0 = np.zeros(pb.n), np.zeros(pb.n)
        u0[idx], v0[idx] = disp.ravel(), vel.ravel()
        u0, v0 = consistent_state(pb, u0), consistent_state(pb, v0)
        rows = owned_logical(pb.dofmap)
        U.setArray(u0[rows])
        V.setArray(v0[rows])
        c = float(chain.omega(p["pulse"], 2 * np.pi / p["pulse_wavelength"]) * p["pulse_wavelength"] / (2 * np.pi))
        self.result.speeds = (c, c)
        self.result.x_base = self.x_base.copy()
        return U, V
