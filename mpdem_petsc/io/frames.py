"""The results of a dynamic run: stored frames, their arrays, and their HDF5 + XDMF layout.

HDF5 layout of a dynamic run (the static groups /steps, /particles/f_* are not written; the
geometry datasets /particles/x, /particles/role, /fe/x, /fe/role, /fe/region, /fe/qtilde,
/contacts/region are the static layout's):

    /time (T,)                       s        stored times (the first: the initial state)
    /particles/q, /particles/v (T,Np,3)        qx, qy, ω and their rates
    /fe/d, /fe/v (T,Nn,3)                      u, v, θ of the corner nodes and their rates
    /fe/v_mid, /fe/vdot_mid (T,Ne)             v and its rate at the middle nodes
    /energy/kinetic, potential, external_work, dissipated (T,)       J, the whole system
    /energy/DE/<the four>, /energy/FE/<the four> (T,)                 split by model
    /energy/DE/kinetic_by_region, potential_by_region (T,4), same for FE  regions de, hat,
                                                                       tilde, bar
    /energy/balance (T,)             J        T + U + D - W_ext - (T + U)(t = 0)
    /energy/potential_excess (T,), by model, by region (T,4)   J  the elastic energy above the
                                     initial state's tangent plane: a wave's potential energy
    /steps_dynamic/iterations (T,)            Newton iterations of the TS up to each stored time

`freeze` keeps plain numpy (the frames themselves are plain).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mpdem_petsc.system.energy import MODELS

META = {
    "time": ("s", None, "stored times; the first is the initial state"),
    "particles/v": ("m/s, m/s, rad/s", "vx, vy, omega_dot", "particle velocities and rotation rate"),
    "fe/v": ("m/s, m/s, rad/s", "u_dot, v_dot, theta_dot", "corner-node velocities and rotation rate"),
    "fe/vdot_mid": ("m/s", None, "transverse velocity of each element's middle node"),
    "energy/kinetic": ("J", None, "kinetic energy of the partitioned system (eqs. 91-93, 110-113)"),
    "energy/potential": ("J", None, "elastic energy (contacts weighted by eq. 114-115, K_w elements)"),
    "energy/external_work": ("J", None, "work of the end loads since t = 0 (stage rule of the integrator)"),
    "energy/dissipated": ("J", None, "energy taken by the mass-proportional damping since t = 0"),
    "energy/balance": ("J", None, "T + U + D - W_ext minus its value at t = 0 (zero for exact balance)"),
    "energy/potential_excess": ("J", None, "elastic energy above the tangent plane of the initial (preloaded) "
                                "state: a wave's potential energy (contacts and elements, weighted)"),
    "energy/potential_excess_by_region": ("J", "de, hat, tilde, bar", "potential_excess per region"),
    "energy/kinetic_by_region": ("J", "de, hat, tilde, bar", "kinetic energy per region"),
    "energy/potential_by_region": ("J", "de, hat, tilde, bar", "potential energy per region"),
    "steps_dynamic/iterations": ("-", None, "cumulative Newton iterations of the time integrator"),
}


@dataclass
class Frame:
    """One stored time: state and rate (logical P and Ď blocks; on several ranks the rank's
    window, `system.window.RankWindow`), energies (2, 4) by model ×
    region, work and dissipation (2,) by model, cumulative Newton iterations."""

    time: float
    x: np.ndarray
    v: np.ndarray
    kinetic: np.ndarray
    potential: np.ndarray
    work: np.ndarray
    dissipated: np.ndarray
    iterations: int = 0
    excess: np.ndarray | None = None  # (2, 4) elastic energy above the preload's tangent plane


class DynamicRunResult:
    """The frames of one run (stored every ``output_every`` steps, the last always)."""

    dynamic = True

    def __init__(self, name, layout, nP: int, nD: int, coupled: bool):
        self.name, self.layout, self.nP, self.nD, self.coupled = name, layout, nP, nD, bool(coupled)
        self.Np, self.Ne = layout.n_particles, layout.n_elements
        self.frames: list[Frame] = []
        self.owned: dict | None = None  # this rank's output slabs (`io.pieces.owned_entities`), set by its integrator
        #: the rank's window (`system.window.RankWindow`) the frames' x and v are states of; None:
        #: every P and Ď unknown in logical order (serial)
        self.window = None
        self.complete = False
        self.seconds = 0.0  # the run: preload, set-up of the TS, the time steps
        self.ts_seconds = 0.0  # the time steps alone (TSSolve)
        self.steps_taken = 0
        self.stop_reason = ""
        self.dt = None
        self.dt_stable = None
        self.speeds = None
        self.integrator = ""
        self.omega_excited = None  # ω_ex of the initial state (rad/s; `scales.RunScales.excited_frequency`)
        self.omega_dt = None  # ω_ex·Δt
        self.dt_note = ""  # set when the step does not resolve ω_ex
        self.balance_note = ""  # set when T + U + D - W_ext is not a conserved quantity of the model

    @property
    def steps(self) -> list:
        return self.frames

    def freeze(self):
        """Nothing to do: the frames are plain numpy."""

    @property
    def time(self):
        return np.array([f.time for f in self.frames])

    def _stack(self, attr):
        w = self.window
        size = self.nP + self.nD if w is None else w.size
        return np.array([getattr(f, attr) for f in self.frames]) if self.frames else np.zeros((0, size))

    def _bounds(self):
        """(first particle, window P length, first FE dof) of the frames' states and this
        rank's particles, nodes, elements (the whole in serial)."""
        w = self.window
        if w is None:
            return 0, self.nP, 0, (0, self.Np), (0, self.Ne + 1 if self.Ne else 0), (0, self.Ne)
        return w.particles[0], w.nPw, w.d0, w.particles, w.nodes, w.elements

    def _particles(self, attr):
        p0, _, _, (i0, i1), _, _ = self._bounds()
        return self._stack(attr)[:, 3 * (i0 - p0) : 3 * (i1 - p0)].reshape(-1, i1 - i0, 3)

    @property
    def particles_q(self):
        return self._particles("x")

    @property
    def particles_v(self):
        return self._particles("v")

    def _fe(self, attr):
        _, nPw, d0, _, _, _ = self._bounds()
        return self._stack(attr)[:, nPw:], d0

    def _nodes(self, attr):
        D, d0 = self._fe(attr)
        k0, k1 = self._bounds()[4]
        if not self.Ne:
            return np.zeros((D.shape[0], 0, 3))
        a, nn = 4 * k0 - d0, k1 - k0
        return np.stack([D[:, a::4][:, :nn], D[:, a + 1::4][:, :nn], D[:, a + 2::4][:, :nn]], axis=-1)

    def _mid(self, attr):
        D, d0 = self._fe(attr)
        e0, e1 = self._bounds()[5]
        return D[:, 4 * e0 + 3 - d0 :: 4][:, : e1 - e0]

    @property
    def fe_d(self):
        return self._nodes("x")

    @property
    def fe_v(self):
        return self._nodes("v")

    @property
    def fe_v_mid(self):
        return self._mid("x")

    @property
    def fe_vdot_mid(self):
        return self._mid("v")

    def slabs(self) -> dict:
        """The per-entity arrays of the frames: this rank's slabs on several ranks (its owned
        particles, nodes, elements: `window`), every one in serial; what `write_run` writes
        (already slabs: `io.pieces.slab_of` does not cut them again)."""
        return {"particles/q": self.particles_q, "particles/v": self.particles_v, "fe/d": self.fe_d,
                "fe/v": self.fe_v, "fe/v_mid": self.fe_v_mid, "fe/vdot_mid": self.fe_vdot_mid}

    def energy(self, kind: str, model: str | None = None, by_region: bool = False) -> np.ndarray:
        """kind ∈ kinetic, potential, external_work, dissipated; model None (sum), DE or FE."""
        attr = {"external_work": "work", "potential_excess": "excess"}.get(kind, kind)
        a = np.array([getattr(f, attr) for f in self.frames]) if self.frames else np.zeros((0, 2, 4))
        if attr in ("work", "dissipated"):
            return a.sum(axis=1) if model is None else a[:, MODELS.index(model)]
        a = a if model is None else a[:, MODELS.index(model)][:, None]
        return a.sum(axis=1) if by_region else a.sum(axis=(1, 2))

    @property
    def balance(self):
        e = self.energy("kinetic") + self.energy("potential") + self.energy("dissipated") \
            - self.energy("external_work")
        return e - e[0] if e.size else e

    @property
    def iterations(self):
        return np.array([f.iterations for f in self.frames], dtype=np.int64)


# ------------------------------------------------------------------------------ HDF5 / XDMF
def write_run(g, rr, put, small=True):
    """The datasets of a dynamic run under group ``g``; ``put`` writes one dataset (META of
    both modules) as `io.results._put` or a sink of `io.pieces` does; ``small``: the energies
    and the run's attributes too (not in a piece)."""
    lay = rr.layout
    a = rr.slabs()  # (the frames hold this rank's slabs: not cut again by `io.pieces.slab_of`)
    put(g, "time", rr.time)
    if rr.Np:
        put(g, "particles/x", lay.xp)
        put(g, "particles/role", lay.particle_role, np.int64)
        put(g, "particles/q", a["particles/q"])
        put(g, "particles/v", a["particles/v"])
        put(g, "contacts/region", lay.contact_region, np.int64)
    if rr.Ne:
        put(g, "fe/x", lay.nodes)
        put(g, "fe/role", lay.node_role, np.int64)
        put(g, "fe/qtilde", lay.qtilde)
        put(g, "fe/region", lay.element_region, np.int64)
        for name in ("fe/d", "fe/v", "fe/v_mid", "fe/vdot_mid"):
            put(g, name, a[name])
    if small:
        _write_energies(g, rr, put)


def _write_energies(g, rr, put):
    """The energies, iterations and attributes of a dynamic run (the master's or a plain file's)."""
    for kind in ("kinetic", "potential", "external_work", "dissipated", "potential_excess"):
        put(g, f"energy/{kind}", rr.energy(kind))
        for model in MODELS:
            ds = g.require_group("energy").require_group(model).create_dataset(kind, data=rr.energy(kind, model))
            ds.attrs["units"] = "J"
            ds.attrs["description"] = f"{META['energy/' + kind][2]}: the {model} part"
    for model in MODELS:
        for kind in ("kinetic", "potential", "potential_excess"):
            ds = g["energy"][model].create_dataset(f"{kind}_by_region", data=rr.energy(kind, model, by_region=True))
            ds.attrs["units"] = "J"
            ds.attrs["components"] = "de, hat, tilde, bar"
            ds.attrs["description"] = f"{kind} energy of the {model} model per region"
    put(g, "energy/kinetic_by_region", rr.energy("kinetic", by_region=True))
    put(g, "energy/potential_by_region", rr.energy("potential", by_region=True))
    put(g, "energy/potential_excess_by_region", rr.energy("potential_excess", by_region=True))
    put(g, "energy/balance", rr.balance)
    put(g, "steps_dynamic/iterations", rr.iterations)
    g.attrs["integrator"] = rr.integrator
    g.attrs["steps_taken"] = int(rr.steps_taken)
    if rr.dt is not None:
        g.attrs["dt"] = float(rr.dt)
    if rr.dt_stable is not None:
        g.attrs["dt_stable"] = float(rr.dt_stable)
    if rr.stop_reason:
        g.attrs["stop_reason"] = rr.stop_reason
    if rr.omega_excited is not None:
        g.attrs["omega_excited"] = float(rr.omega_excited)
        g.attrs["omega_excited_dt"] = float(rr.omega_dt)
    if rr.dt_note:
        g.attrs["dt_note"] = rr.dt_note
    if rr.balance_note:
        g.attrs["balance_note"] = rr.balance_note


def time_values(h, base) -> np.ndarray:
    """The XDMF Time of each stored frame of a run (its /time)."""
    return h[base + "time"][()]


__all__ = ["Frame", "DynamicRunResult", "META", "write_run", "time_values"]
