"""A dynamic run of one model: the initial state, the PETSc TS, its record and its stops.

    initial state   the static solution under Fx (``-preload``, the run's static `Solver`)
                    or the undeformed scene, plus the wave packet (``-pulse``, `dynamic.driving`)
    TS              options prefix = the run's (the static solver's): ``-ts_type``
                    (default ``alpha2``: implicit generalized-α, TSALPHA2 with I2Function /
                    I2Jacobian; ``basicsymplectic``: explicit velocity Verlet, `dynamic.explicit`),
                    ``-ts_dt`` (default: half the axial transit time of the smallest cell, at
                    most 0.25/ω_ex for a packet that excites ω_ex (`excited_frequency`; a
                    step above it is noted), or 0.9 of the explicit stable step),
                    ``-ts_max_time`` (default: one crossing
                    of the scene by the slowest axial wave), ``-ts_max_steps``,
                    ``-ts_alpha_radius`` (PETSc's default 1: the trapezoidal rule),
                    ``-ts_monitor`` …; the SNES of each implicit step has this
                    application's defaults (Newton + bt, LU; a linear scene: Newton without line
                    search, one factorization for the run)
                    and reads ``-snes_*``, ``-ksp_*``, ``-pc_*`` like the static solver
    record          frames every ``-output_every`` steps (0: about 200 in all) and the last
                    (`io.frames.Frame`); external work and dissipation every step (`system.energy`)
    stops           the final time or step count; a stored state outside the models' validity
                    (`model.validity`, exit 2; ``-allow_large_deformation`` accepts it); dynamic relaxation (``-relax_tol`` r with
                    ``-damping`` > 0): ‖R‖ ≤ r‖F_ext‖ (the report's reduced residual, eqs.
                    122, 125-126) and T ≤ r·max T; a failed step (exit 3, `ConvergenceError`)
"""

from __future__ import annotations

import time

import numpy as np
from petsc4py import PETSc

from mpdem_petsc.dynamic import driving
from mpdem_petsc.dynamic.checkpoint import check_layout, continue_ts, deferred_signals, restore_base, restore_state
from mpdem_petsc.dynamic.explicit import ExplicitVerlet, massless_free_dofs
from mpdem_petsc.dynamic.problem import TS_TYPES, DynamicProblem
from mpdem_petsc.dynamic.recorder import Recorder, own_rows
from mpdem_petsc.dynamic.scales import RunScales
from mpdem_petsc.dynamic.stability import integrator_note
from mpdem_petsc.errors import ConvergenceError, SceneError
from mpdem_petsc.io.frames import DynamicRunResult
from mpdem_petsc.io.pieces import owned_entities
from mpdem_petsc.la.defaults import configure_direct, configure_snes
from mpdem_petsc.la.petsc import alpha2_params
from mpdem_petsc.solvers.diagnosis import KSP_REASONS, SNES_REASONS
from mpdem_petsc.solvers.loadpath import SolveResult, load_path
from mpdem_petsc.system.energy import Energies, EnergyBook
from mpdem_petsc.system.mass import mass_model
from mpdem_petsc.system.window import RankWindow, owned_logical, storage_of

TS_REASONS = {v: k for k, v in vars(PETSc.TS.ConvergedReason).items() if isinstance(v, int)}


class TimeIntegrator(RunScales):
    """The dynamic run of one `CoupledProblem` ``pb`` (its static ``solver`` makes the preload)
    with the resolved scene parameters ``p`` (module docstring)."""

    def __init__(self, pb, solver, p: dict, *, name: str = "", monitor=None, on_frame=None):
        self.pb, self.solver, self.p, self.name = pb, solver, p, name
        self.prefix = solver.prefix
        self.monitor, self.on_frame = monitor, on_frame
        lay = pb.layout
        radius = pb.law.radius if pb.law is not None else None
        # the masses of the rank's part (every one in serial), its window of the state (`system.window`)
        self.mass = mass_model(lay, radius, p.get("de_rho", 2500.0), pb.section, p.get("fe_rho", 2500.0),
                               p.get("rhat", 0.0), p.get("fe_mass", "consistent") == "lumped", part=pb.part)
        self.window = RankWindow.of(pb.dofmap)
        self._read = pb.dofmap.gather(storage_of(pb.dofmap, self.window.logical()))
        self.history = driving.LoadHistory((p["Fx"], p["Fy"], p.get("M", 0.0)), p["load_history"],
                                           p["load_time"], p["preload"])
        self.damping = float(p.get("damping", 0.0))
        self.dp = DynamicProblem(pb, self.mass, self.damping, self.history)
        self.energies = Energies(lay, self.mass, pb.law, pb.qhat, pb.K_local, self.window)
        load_model = 0 if pb.Np else 1
        self.book = EnergyBook(pb.nP, pb.load_dofs, load_model, self.window)
        self.result = DynamicRunResult(name, lay, pb.nP, pb.nD, pb.coupled)
        self.result.window = self.window
        self.result.owned = owned_entities(pb.dofmap, pb.Np, pb.Ne)  # this rank's output slabs
        self.ts = None
        self.explicit = None
        self._vecs = []
        self.recorder = None
        self.resume, self.checkpointer = None, None  # a restart's (state, arrays); a `Checkpointer`
        try:
            self._check_explicit()
        except SceneError:
            self._read.destroy()
            self.dp.destroy()
            raise

    # ------------------------------------------------------------------ initial state
    def initial_state(self):
        """Base state (the preload's static solution, or the undeformed scene) and the TS's
        initial displacement and velocity (the packet) as PETSc vectors (U, V)."""
        pb, p = self.pb, self.p
        if self.resume is not None:  # the checkpoint's base (`system.precision`): no preload solve
            restore_base(self)
        elif p["preload"]:
            self.solver.solve(load_path(p["Fx"], 0.0, 0.0, p["load_steps"]), SolveResult())
            self.solver.snes.getKSP().reset()  # its factorization is not needed again: memory
        else:
            pb.reset_base(np.zeros(pb.n))
        self.x_base = self.base_on_window()
        kin0 = None
        if pb.Nc:  # the base's own contact kinematics, not differences of its positions
            kin0 = tuple(pb.state.base_kin) if pb.mpisize == 1 else own_rows(
                np.asarray(pb.state.base_kin), pb.contacts.contacts, self.window,
                lambda: self.energies._kin(self.x_base, None))
        self.energies.set_reference(self.x_base, kin0)
        self.overlap = self._reference_overlap()
        U, V = pb.create_vec(), pb.create_vec()
        self._vecs += [U, V]
        U.set(0.0)
        V.set(0.0)
        if self.resume is not None:
            return restore_state(self, U, V)
        if p["pulse"] != "none":  # (the packet's profile is still built whole: a transient of the set-up)
            width = p["pulse_width"] or 5.0 * driving.spacing(pb.layout)
            u0, v0, self.result.speeds = driving.pulse_state(
                pb, self.mass, p.get("fe_rho", 2500.0), p["pulse"], p["pulse_amplitude"], p["pulse_center"], width,
                p["pulse_wavelength"], self.overlap, consistent=False)
            rows = owned_logical(pb.dofmap)  # the owned rows' logical unknowns, in storage order
            U.setArray(driving.consistent_rows(pb, rows, u0[rows]))
            V.setArray(driving.consistent_rows(pb, rows, v0[rows]))
        self.dp.set_time(0.0)
        return U, V

    def read_window(self, X) -> np.ndarray:
        """The values of a storage-order Vec X (U, V) on the rank's window (read-only, valid
        until the next call)."""
        return self._read(X)

    def base_on_window(self) -> np.ndarray:
        """The base state (`system.precision`: the owned rows) on the rank's window (a copy; on
        several ranks read by the window's gather, no whole state)."""
        pb = self.pb
        if pb.mpisize == 1:
            return np.asarray(pb.base_x)[self.window.logical()]
        X = pb.create_vec()
        X.setArray(pb.state.base_rows)
        out = np.array(self._read(X))
        X.destroy()
        return out

    def _check_explicit(self):
        """Before the run: velocity Verlet needs mass on every freely moving row (r̂ = 1
        leaves the free B̂ spheres with none, eq. 111; `dynamic.explicit.massless_free_dofs`)."""

        if self._ts_type() != "basicsymplectic":
            return
        n = massless_free_dofs(self.pb, self.dp.M)
        if n:
            raise SceneError(
                f"option -{self.prefix}ts_type basicsymplectic with -rhat {self.p.get('rhat', 0.0):g}: {n} freely moving "
                "dof(s) carry no mass (r-hat = 1 gives the kinetic energy of the free B-hat spheres to the continuum, "
                "eqs. 110-113), so the explicit integrator has no acceleration for them; allowed: -rhat in [0, 1) "
                "with the explicit integrator, or the implicit -ts_type alpha2")

    # ------------------------------------------------------------------ the TS
    def _ts_type(self) -> str:
        opts = PETSc.Options()
        kind = opts.getString(self.prefix + "ts_type", "alpha2") if opts.hasName(self.prefix + "ts_type") \
            else "alpha2"
        if kind not in TS_TYPES:
            raise SceneError(f"option -{self.prefix}ts_type {kind}: not a time integrator of this application; "
                             "allowed: alpha2 (implicit generalized-alpha, the default) or basicsymplectic "
                             "(explicit velocity Verlet)")
        return kind

    def _configure_snes(self, snes):
        pb = self.pb
        # a linear scene: Newton's first step is the answer; no line search, and its matrix,
        # unchanged, keeps one factorization for the whole run (`DynamicProblem.I2Jacobian`).
        # (Not ksponly: TSALPHA2 takes the new rates from the last residual evaluation, which
        # ksponly makes at the initial guess.)
        configure_snes(snes, "dynamic", pb.is_linear)
        configure_direct(snes.getKSP(), "dynamic", pb.mpisize)
        scale = max(float(np.linalg.norm(self.history.target)), self._inertia_scale(), 1e-300)
        snes.setTolerances(rtol=1e-10, atol=1e-13 * scale, stol=1e-14, max_it=50)
        snes.setConvergenceHistory(length=200, reset=True)

    def make_ts(self, U, V):
        """The TS of the module docstring, configured from the options database."""
        pb = self.pb
        kind = self._ts_type()
        self.kind = kind
        dt0, t_end = self.time_scales()
        state = self.resume[0] if self.resume is not None else None
        if state is not None:  # (ω_ex and the default step are the run's start's, not of a later state)
            check_layout(self, state, self.p["restart"])
            self.omega_excited, dt0 = state["omega_excited"], state["dt0"]
        else:
            self.omega_excited = self.excited_frequency(U, V)
        if self.omega_excited and type(self).time_scales is TimeIntegrator.time_scales and state is None:
            dt0 = min(dt0, driving.RESOLVED_OMEGA_DT / self.omega_excited)  # the default resolves the packet
        ts = PETSc.TS().create(comm=pb.comm)
        self.ts = ts
        ts.setOptionsPrefix(self.prefix)
        ts.setType(kind)
        ts.setProblemType(PETSc.TS.ProblemType.NONLINEAR)
        ts.setTime(0.0)
        ts.setMaxTime(t_end)
        ts.setMaxSteps(10**9)
        ts.setExactFinalTime(PETSc.TS.ExactFinalTime.STEPOVER)
        ts.setErrorIfStepFails(False)
        if kind == "alpha2":
            self._dt0 = dt0
            self._configure_snes(ts.getSNES())
            F = pb.create_vec()
            self._vecs.append(F)
            ts.setI2Function(self.dp.I2Function, F)
            ts.setI2Jacobian(self.dp.I2Jacobian, self.dp.J, self.dp.J)
            ts.setSolution2(U, V)
            ts.setTimeStep(dt0)
            self.X = U
        else:

            self.explicit = ExplicitVerlet(self.dp)
            if state is not None:  # (the stable step of the run's start)
                self.explicit.dt_stable, self.explicit.omega_max, self._dt0 = state["dt_stable"], state["omega_max"], dt0
            else:
                self._dt0 = min(self.explicit.stable_dt(self.damping, U=U, overlap_floor=self._peak_overlap()) * 0.9, dt0)
            self.X = self.explicit.setup(ts, U, V)
            ts.setTimeStep(self._dt0)
        ts.setFromOptions()
        if ts.getType() != kind:  # (a -ts_type in the database under another spelling)
            raise SceneError(f"option -{self.prefix}ts_type: allowed alpha2 or basicsymplectic, got {ts.getType()}")
        if self.explicit is not None:
            self.explicit.check_dt(ts.getTimeStep(), self.prefix)
            self.result.dt_stable = self.explicit.dt_stable
        self.alpha = alpha2_params(ts) if kind == "alpha2" else (0.5, 0.5, 0.5, 0.0)
        self.result.integrator = kind
        self.result.dt = ts.getTimeStep()
        self._judge_resolution(self.result.dt)
        n_est = int(np.ceil(min(ts.getMaxTime() / max(ts.getTimeStep(), 1e-300), ts.getMaxSteps())))
        every = int(self.p.get("output_every", 0)) or max(1, n_est // 200)
        progress = max(1, min(200, n_est // 10))
        if state is not None:  # the checkpoint's frame spacing (unless -output_every is given) and counters
            every = int(self.p.get("output_every", 0)) or state["every"]
            progress = state["progress_every"]
        self.recorder = Recorder(self, every, progress)
        if state is not None:
            continue_ts(self, ts, state)
        ts.setMonitor(self.recorder.monitor_step)
        ts.setPostStep(self.recorder.post_step)

        integrator_note(self, getattr(self, "notify", None))
        return ts

    # ------------------------------------------------------------------ monitor
    # ------------------------------------------------------------------ run
    def run(self) -> DynamicRunResult:
        t0 = time.perf_counter()
        U, V = self.initial_state()
        ts = self.make_ts(U, V)
        t1 = time.perf_counter()
        try:
            with deferred_signals(self.checkpointer):  # a signal: at the end of a step, with a checkpoint
                ts.solve(self.X)
        finally:
            t2 = time.perf_counter()
            self.result.seconds, self.result.ts_seconds = t2 - t0, t2 - t1
        reason = ts.getConvergedReason()
        if self.recorder.error is not None:
            raise self.recorder.error
        if reason < 0:
            raise self._failure(reason)
        self.result.complete = True
        if reason != PETSc.TS.ConvergedReason.CONVERGED_USER or not self.result.stop_reason:
            self.result.stop_reason = TS_REASONS.get(reason, str(reason))
        return self.result

    def _failure(self, reason):
        ts = self.ts
        snes = ts.getSNES()
        hist = np.array(snes.getConvergenceHistory()[0], dtype=float) if self.explicit is None else np.zeros(0)
        t = ts.getTime()
        k = ts.getStepNumber()
        kr = snes.getKSP().getConvergedReason()
        sr = snes.getConvergedReason()
        exc = ConvergenceError(
            f"time step {k + 1} from t = {t:.6g} s (dt = {ts.getTimeStep():.3g} s) failed: TS reason "
            f"{TS_REASONS.get(reason, reason)}", reason=sr, reason_name=SNES_REASONS.get(sr, str(sr)), step=k + 1,
            load=self.history(t), iterations=snes.getIterationNumber(), history=hist,
            ksp_reason=KSP_REASONS.get(kr, kr))
        exc.step_kind = "time step"
        return exc

    def destroy(self):
        if self.ts is not None:
            self.ts.destroy()
            self.ts = None
        if self.explicit is not None:
            self.explicit.destroy()
            self.explicit = None
        for v in self._vecs:
            v.destroy()
        self._vecs = []
        self._read.destroy()
        self.dp.destroy()


__all__ = ["TimeIntegrator", "TS_REASONS"]
