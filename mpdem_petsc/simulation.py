"""Scene → models → coupled problem → SNES → results: the one path the CLI and scripts use.

    >>> from mpdem_petsc import solve
    >>> res = solve("fig9", load_steps=2)          # keyword overrides, SI units
    >>> res.runs[0].particles_q[-1, 0]              # (qx, qy, ω) of particle 1, final step

`Simulation` owns the PETSc objects of every run (problem, solver) and destroys them.
"""

from __future__ import annotations

import itertools
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
from petsc4py import PETSc

from mpdem_petsc.dynamic.checkpoint import Checkpointer
from mpdem_petsc.dynamic.integrator import TimeIntegrator
from mpdem_petsc.dynamic.stability import choose_moment_law, explain_failure
from mpdem_petsc.dynamic.wave import WaveIntegrator
from mpdem_petsc.errors import (
    ContactOpeningError,
    ConvergenceError,
    GrowingMotionError,
    LayoutError,
    ModelError,
    OutputError,
    SceneError,
    ValidityError,
)
from mpdem_petsc.io.checkpoint import check_checkpointing, remaining_path, restart_parameters
from mpdem_petsc.io.checkpoint import default_path as checkpoint_path
from mpdem_petsc.io.pieces import owned_entities
from mpdem_petsc.io.results import write_results_safely
from mpdem_petsc.la.petsc import logged
from mpdem_petsc.scene.resolve import check_output_path, resolve
from mpdem_petsc.scene.runs import build_runs
from mpdem_petsc.scene.schema import PARAMS
from mpdem_petsc.solvers import options as petsc_options
from mpdem_petsc.solvers.loadpath import SolveResult, load_path
from mpdem_petsc.static.checkpoint import StaticCheckpointer, deferred_static_signals, restored_steps
from mpdem_petsc.static.solver import Solver, check_run_options, run_prefixes
from mpdem_petsc.system.problem import CoupledProblem
from mpdem_petsc.system.slabs import SlabStates

__all__ = ["RunResult", "Results", "Simulation", "write_output", "solve"]


#: the arrays of a run, computed from the problem while it is alive, plain numpy after
_ARRAYS = ("load", "iterations", "reason", "residual", "particles_q", "particles_f_de", "particles_f_fe",
           "overlap", "fe_dofs", "fe_d", "fe_v_mid")


def _run_error(exc: Exception, ours: tuple):
    """The error a failed run records in its results: one of ``ours`` as it is, a PETSc
    error that names a bad option value as a `SceneError`; None: not a run's failure (the
    caller re-raises)."""


    if isinstance(exc, ours):
        return exc
    if isinstance(exc, PETSc.Error):
        bad = petsc_options.translate(exc)
        return None if bad is None else SceneError(str(bad))
    return None


def _heads(pb, frozen, owned) -> dict:
    """{key: the last step's row of entity 0} of the slabbed arrays, from the rank whose slab
    holds entity 0 (one allreduce: the others add zeros)."""
    keys = (("particles_q", "particles"), ("particles_f_de", "particles"), ("particles_f_fe", "particles"),
            ("fe_d", "nodes"))
    vals = np.zeros((len(keys), 3))
    for i, (k, entity) in enumerate(keys):
        lo, hi, _ = owned[entity]
        if frozen[k].shape[0] and hi > lo and lo == 0:
            vals[i] = frozen[k][-1, 0]
    total = np.empty_like(vals)
    pb.comm.tompi4py().Allreduce(vals, total)
    return {k: total[i] for i, (k, _) in enumerate(keys)}


class RunResult:
    """Arrays of one run, one row per recorded load step (results contract: docs/guide/results-file.md).

    While its run is solving it reads the live problem; at the end of the run (complete,
    failed or interrupted) `freeze` computes every array into plain numpy arrays and drops
    the problem, so the results outlive `Simulation.destroy` and the PETSc objects."""

    def __init__(self, name: str, problem: CoupledProblem, solve: SolveResult, seconds: float = 0.0):
        self.name = name
        self.layout = problem.layout
        self.Np, self.Ne, self.n, self.coupled = problem.Np, problem.Ne, problem.n, bool(problem.coupled)
        self.seconds = seconds
        self.owned = owned_entities(problem.dofmap, problem.Np, problem.Ne)  # this rank's output slabs
        self._solve = solve
        self._problem = problem
        self._frozen: dict | None = None
        #: True once frozen on several ranks: the per-entity arrays are this rank's slabs
        #: (``owned``), the other arrays whole
        self.sliced = False

    @property
    def steps(self) -> list:
        return self._solve.steps

    @property
    def complete(self) -> bool:
        return self._solve.complete

    @property
    def frozen(self) -> bool:
        return self._frozen is not None

    def freeze(self) -> None:
        """Compute every array now (projected forces need the live projection) and let the
        problem go."""
        if self._frozen is None:
            pb = self._problem
            if pb.mpisize > 1:  # this rank's slabs (`system.slabs`), the writer's pieces
                slabs = SlabStates(pb, self.owned)
                self._frozen = {k: self._compute(k) for k in _ARRAYS[:4]}
                self._frozen.update(slabs.arrays([s.rows for s in self.steps]))
                slabs.destroy()
                self.sliced = True
                self._heads = _heads(pb, self._frozen, self.owned)
            else:
                X = self._states()
                self._frozen = {k: self._compute(k, X) for k in _ARRAYS}
            self._problem = None

    def head(self, key):
        """The last step's value of entity 0 (particle 1, node 1) of array ``key``: on several
        ranks from its owner (frozen results: every rank has it)."""
        if self.sliced:
            return self._heads[key]
        return self._get(key)[-1, 0]

    def _get(self, key):
        if self.sliced and key not in self._frozen:
            raise KeyError(f"{key}: not kept by a run frozen on several ranks (its slabs: `system.slabs`)")
        return self._frozen[key] if self._frozen is not None else self._compute(key)

    def _states(self):
        return np.array([s.x for s in self.steps]) if self.steps else np.zeros((0, self.n))

    def _compute(self, key, X=None):
        pb, steps, S = self._problem, self.steps, len(self.steps)
        if key == "load":
            return np.array([s.load for s in steps], dtype=float).reshape(-1, 3)
        if key in ("iterations", "reason"):
            return np.array([getattr(s, key) for s in steps], dtype=np.int64)
        if key == "residual":
            return np.array([s.residual for s in steps], dtype=float)
        X = self._states() if X is None else X
        if key == "particles_q":
            return X[:, : pb.nP].reshape(S, pb.Np, 3)
        if key == "particles_f_de":
            return np.array([pb.weighted_de_force(x) for x in X]).reshape(S, pb.Np, 3)
        if key == "particles_f_fe":
            return np.array([pb.projected_fe_force(x) for x in X]).reshape(S, pb.Np, 3)
        if key == "overlap":
            q = X[:, : pb.nP].reshape(S, pb.Np, 3)
            return q[:, :-1, 0] - q[:, 1:, 0] if pb.Np else np.zeros((S, 0))
        if key == "fe_dofs":
            return X[:, pb.oD : pb.oZ]
        if key == "fe_d":
            if not pb.Ne:
                return np.zeros((S, 0, 3))
            D, nn = X[:, pb.oD : pb.oZ], pb.Ne + 1
            return np.stack([D[:, 0::4][:, :nn], D[:, 1::4][:, :nn], D[:, 2::4][:, :nn]], axis=-1)
        if key == "fe_v_mid":
            return X[:, pb.oD : pb.oZ][:, 3::4]
        raise KeyError(key)

    load = property(lambda self: self._get("load"), doc="(S, 3) applied (Fx, Fy, M)")
    iterations = property(lambda self: self._get("iterations"), doc="(S,) SNES iterations")
    reason = property(lambda self: self._get("reason"), doc="(S,) SNES converged reason")
    residual = property(lambda self: self._get("residual"), doc="(S,) final ‖R‖ of each step")
    particles_q = property(lambda self: self._get("particles_q"), doc="(S, Np, 3) qx, qy, ω")
    particles_f_de = property(lambda self: self._get("particles_f_de"), doc="(S, Np, 3) weighted DE force")
    particles_f_fe = property(lambda self: self._get("particles_f_fe"), doc="(S, Np, 3) projected FE force")
    overlap = property(lambda self: self._get("overlap"), doc="(S, Nc) contact overlaps")
    fe_dofs = property(lambda self: self._get("fe_dofs"), doc="(S, nD) every FE dof")
    fe_d = property(lambda self: self._get("fe_d"), doc="(S, Nn, 3) u, v, θ of the corner nodes")
    fe_v_mid = property(lambda self: self._get("fe_v_mid"), doc="(S, Ne) v at the middle nodes")


@dataclass
class Results:
    scene: str
    parameters: dict
    runs: list[RunResult]
    complete: bool
    error: Exception | None = None
    unused_options: list = field(default_factory=list)
    dynamic: bool = False

    def run(self, name):
        for r in self.runs:
            if r.name == name:
                return r
        raise KeyError(name)


_PREFIXES = itertools.count(1)


class Simulation:
    """All runs of one resolved scene, with their PETSc objects.

    ``petsc``: PETSc options for this simulation's solvers, a dict such as
    ``{"snes_rtol": 1e-9, "snes_monitor": True}`` (True = a flag), applied on top of the
    scene file's ``[petsc]`` section under an options prefix of the simulation's own
    (``mpdem_1_``, ``mpdem_2_`` …; its ``options_prefix``) and removed from the options
    database by `destroy`; options of the global database do not reach it.  The driver
    passes ``options_prefix=""``: its options are the command line's, already in the
    database.  A bad option value, or an ``output`` whose folder is missing or takes no
    file (`scene.resolve.check_output_path`), raises `SceneError` before the set-up; an option PETSc
    never read is reported after the run by a `UserWarning` (and in
    ``Results.unused_options``).  ``notify``: a callable taking the one-line notes of a run
    (a dynamic run that replaces the printed moment law, `dynamic.stability`; the driver prints them on
    stdout); None: each is a `UserWarning`."""

    def __init__(self, params: dict, monitor=None, *, petsc: dict | None = None, options_prefix: str | None = None,
                 notify=None, resume=None, signals=None):


        check_output_path(params.get("output", ""))  # before the set-up (resolving checks no folder)
        self.params = params
        #: a restart's checkpoint (state, arrays) (`from_checkpoint`); the driver's signal guard,
        #: which a checkpointed run defers to the end of a step (`dynamic.checkpoint`)
        self.resume, self.signals = resume, signals
        self.monitor = monitor
        self.notify = notify  # one-line notes (the driver: stdout); None: a UserWarning
        self._opts = PETSc.Options()
        self._own_options: list[str] = []
        if options_prefix is None:
            self.prefix = f"mpdem_{next(_PREFIXES)}_"
            given = {**{k.lstrip("-"): v for k, v in params.get("petsc", {}).items()},
                     **{str(k).lstrip("-"): petsc_options.option_value(v) for k, v in (petsc or {}).items()}}

            scene_keys = sorted(k for k in given if k in PARAMS)
            if scene_keys:
                raise SceneError(f"petsc: {', '.join(scene_keys)}: scene parameter(s), not PETSc options; "
                                 "give them as keyword arguments (or in the scene dict)")
            msg = petsc_options.unknown_names(given, ())
            if msg:
                raise SceneError("petsc: " + msg.replace("unknown option(s)", "unknown PETSc option(s)"))
            for k, v in given.items():
                self._opts.setValue(self.prefix + k, v)
                self._own_options.append(self.prefix + k)
            self._sources = {self.prefix + k: ("argument" if k in (petsc or {}) else "scene file") for k in given}
        else:
            if petsc:
                raise ValueError("petsc options go with a simulation's own prefix (options_prefix=None)")
            self.prefix = options_prefix
            self._sources = None
        if options_prefix is None:  # (the driver checks its options itself, -help aside)
            try:
                petsc_options.check_values(self.prefix, linear=params["model"] in ("beam", "fig4"))
            except petsc_options.PetscOptionError as exc:
                self._drop_options()
                raise SceneError(str(exc)) from None
        try:
            with logged("mpdemSetup"):
                self.runs = build_runs(params)
                check_checkpointing(params, len(self.runs), resume is not None)
                if params.get("dynamics"):  # the printed moment law flutters in time (`dynamic.stability`)

                    choose_moment_law(params, self.runs, notify)
                self._check_run_options()
                self.problems = [
                    CoupledProblem(r.layout, r.law, r.section, r.beam_form, r.qbar, r.qhat,
                                   options_prefix=self.prefix)
                    for r in self.runs
                ]
        except (LayoutError, ModelError, ValueError) as exc:
            self._drop_options()
            raise SceneError(str(exc)) from None
        runs = run_prefixes(r.name for r in self.runs)
        self.solvers = [
            Solver(pb, options_prefix=self.prefix, run_prefix=rp, run_prefixes=runs,
                   monitor=self._monitor_for(r.name),
                   initial_overlap_factor=params.get("initial_overlap_factor", 1.0),
                   allow_large_deformation=bool(params.get("allow_large_deformation", False)))
            for r, pb, rp in zip(self.runs, self.problems, runs)
        ]
        for s in self.solvers:
            self._own_options += [k for k in s.inserted_options if k not in self._own_options]
        p = params
        self.path = load_path(p["Fx"], p["Fy"], p.get("M", 0.0), p["load_steps"])
        try:
            for s in self.solvers:
                s.configure(max(float(np.linalg.norm(self.path[-1])), 1e-300))
        except PETSc.Error as exc:
            if exc.ierr not in petsc_options.BAD_VALUE_CODES:
                raise
            self.destroy()
            raise SceneError(f"PETSc option value refused: {petsc_options.petsc_message(exc)}") from None

    @classmethod
    def from_checkpoint(cls, path, monitor=None, *, petsc: dict | None = None, notify=None, scene=None,
                        scene_file=None, **overrides) -> "Simulation":
        """The simulation that continues the dynamic run of checkpoint ``path`` (`dynamic.checkpoint`):
        its scene and PETSc options, with ``overrides`` of what a restart may change (output,
        output_every, checkpoint_every, …; any other value must equal the checkpoint's) and
        ``petsc`` options over the stored ones (``ts_max_time``: the new end).  Its `solve`
        continues the run; a bad or foreign checkpoint raises `SceneError`."""
        params, state, arrays = restart_parameters(path, scene, scene_file, overrides, where="argument")
        given = {**state["options"], **{str(k).lstrip("-"): v for k, v in (petsc or {}).items()}}
        sim = cls(params, monitor, petsc=given, notify=notify, resume=(state, arrays))
        for k in state["options"]:
            if k not in {str(n).lstrip("-") for n in (petsc or {})}:
                sim._sources[sim.prefix + k] = "checkpoint"
        return sim

    def _check_run_options(self):
        """Before the set-up, the values of the run-prefixed options of a multi-run scene
        (``-de_snes_max_it``, fig8): the unprefixed ones are checked with the scene's prefix
        (the driver's `cli.driver`, or `__init__` here); -help prints instead."""


        if PETSc.Options().hasName("help"):
            return
        try:
            check_run_options(self.prefix, run_prefixes(r.name for r in self.runs),
                              linear=self.params["model"] in ("beam", "fig4"))
        except petsc_options.PetscOptionError as exc:
            raise SceneError(str(exc)) from None

    def _monitor_for(self, name):
        if self.monitor is None:
            return None
        return lambda k, rec: self.monitor(name, k, rec)

    def solve(self, on_step=None, write: bool = True) -> Results:
        """Solve every run; the results are plain arrays (they outlive `destroy`).  With the
        scene's ``output`` set and ``write``, the results file is written (collective) as the
        driver writes it; a bad option value PETSc reads only while solving ends the run
        with ``error`` a `SceneError`."""
        if self.params.get("dynamics"):
            results = self._solve_dynamics(on_step)
            if self._sources is not None:
                self._report_options(results)
            if write:
                write_output(results)
            return results
        out = []
        results = Results(self.params["scene"], self.params, out, complete=False)
        for run, pb, solver in zip(self.runs, self.problems, self.solvers):
            sr = SolveResult()
            rr = RunResult(run.name, pb, sr)
            out.append(rr)
            t0 = time.perf_counter()
            try:
                path, resume, ck = _static_start(self, pb, solver, sr)
                with logged("mpdemSolve"), deferred_static_signals(ck):
                    solver.solve(path, sr, on_step=_step_hooks(ck, on_step, results), resume=resume)
                if ck is not None:
                    ck.after_step(sr, final=True)
            except Exception as exc:
                results.error = _run_error(exc, (ConvergenceError, ContactOpeningError, ValidityError, OutputError))
                if results.error is None:
                    raise
            finally:
                rr.seconds = time.perf_counter() - t0
                rr.freeze()
                for s in self.solvers:  # copies of unprefixed options out, their use recorded
                    s.release_options()
                if sr.fx_min is not None:  # the load path had to start at the admissible range
                    self.params["admissible_Fx_min"] = sr.fx_min
                    self.params["load_path_start_Fx"] = float(sr.steps[0].load[0]) if sr.steps else sr.fx_min
            if results.error is not None:
                break
        else:
            results.complete = True
        if self._sources is not None:
            self._report_options(results)
        if write:
            write_output(results)
        return results

    def _solve_dynamics(self, on_step=None) -> Results:
        """``-dynamics``: every run integrated in time (`dynamic.integrator.TimeIntegrator`), its
        preload solved first by its static solver; the results are `io.frames` frames."""

        out = []
        results = Results(self.params["scene"], self.params, out, complete=False)
        results.dynamic = True
        for run, pb, solver in zip(self.runs, self.problems, self.solvers):
            integ = None
            try:
                # the wave scene: the exact Bloch packet and the measurement window
                integrator = WaveIntegrator if self.params["model"] == "wave" else TimeIntegrator
                integ = integrator(pb, solver, self.params, name=run.name,
                                       monitor=self._monitor_for(run.name),
                                       on_frame=(lambda _r: on_step(results)) if on_step else None)
                integ.notify = self.notify
                integ.resume = self.resume
                if self.params.get("checkpoint_every"):
                    integ.checkpointer = Checkpointer(integ, checkpoint_path(self.params),
                                                      self.params["checkpoint_every"], self.signals)
                out.append(integ.result)
                with logged("mpdemDynamics"):
                    integ.run()
            except Exception as exc:

                results.error = _run_error(exc, (ConvergenceError, ContactOpeningError, ValidityError, SceneError,
                                                 GrowingMotionError, OutputError))
                if results.error is None:
                    raise
                explain_failure(results.error, self.params)
            finally:
                if integ is not None:
                    integ.destroy()
                for s in self.solvers:
                    s.release_options()
            if results.error is not None:
                break
        else:
            results.complete = True
        return results

    def _report_options(self, results):
        """The API's options: recorded with their source and use; those PETSc never read are
        a warning (the driver reports its own, see cli)."""

        srcs = dict(self._sources)
        srcs.update({k: "mpdem_petsc default" for k in self._own_options if k not in srcs})
        rec = petsc_options.record(srcs, prefix=self.prefix)
        self.params["petsc_options"] = rec
        results.unused_options = [k for k, v in rec.items() if not v["used"] and k in
                                  {n[len(self.prefix):] for n, w in self._sources.items() if w != "checkpoint"}]
        if results.unused_options and results.error is None:
            warnings.warn("PETSc option(s) " + ", ".join(results.unused_options)
                          + " were not read by PETSc (misspelled, or not used by the chosen solvers)",
                          UserWarning, stacklevel=3)

    def _drop_options(self):
        for k in self._own_options:
            if self._opts.hasName(k):
                self._opts.delValue(k)
        self._own_options = []

    def destroy(self):
        for s in getattr(self, "solvers", ()):
            s.destroy()
        for pb in getattr(self, "problems", ()):
            pb.destroy()
        self.solvers, self.problems = [], []
        self._drop_options()


def _static_start(sim, pb, solver, sr):
    """(path, resume, checkpointer) of a static run: a restart's steps and base restored and the
    rest of its path (`static.checkpoint`), the writer of its checkpoints (or None)."""
    path, resume = sim.path, None
    if sim.resume is not None:
        state, arrays = sim.resume
        sr.steps[:] = restored_steps(pb, state, arrays)
        sr.fx_min = state.get("fx_min")
        resume = sr.steps[-1].load if sr.steps else None
        if resume is not None:
            path = remaining_path(sim.path, resume)
    every = sim.params.get("checkpoint_every", 0)
    ck = StaticCheckpointer(solver, sim.params, checkpoint_path(sim.params), every, sim.signals) if every else None
    return path, resume, ck


def _step_hooks(ck, on_step, results):
    if ck is None and on_step is None:
        return None

    def hook(sr):
        if on_step is not None:  # (first: a signal's checkpoint below ends the run, this step kept)
            on_step(results)
        if ck is not None:
            ck.after_step(sr)

    return hook


def write_output(results) -> str | None:
    """Write the results file of ``results`` when its scene names one (collective): the one
    place the Python API writes results, under the complete/partial policy of `io.results`
    (an incomplete run goes to ``STEM.partial.EXT``, never over a complete file).  Returns
    the path written, or None."""


    path = results.parameters.get("output")
    if not path:
        return None
    saved = write_results_safely(path, results, xdmf=bool(results.parameters.get("xdmf")))
    if saved.partial:
        warnings.warn(saved.note, UserWarning, stacklevel=3)
    return saved.path


def solve(scene: str | None = None, *, petsc: dict | None = None, scene_file=None, **overrides) -> Results:
    """Resolve scene ``scene`` (default fig9) or ``scene_file`` with keyword ``overrides`` and solve it
    (Python API); ``petsc`` is a dict of PETSc options (see `Simulation`).  The results file
    is written when ``output`` is given.  The PETSc objects are destroyed before returning;
    the results are plain arrays.

    Raises `SceneError` for bad input, `ContactOpeningError` for a load that needs tension,
    `ValidityError` for an answer outside the models' validity, `ConvergenceError` when the
    solve fails (the completed steps are on the exception's ``results`` attribute).
    """
    restart = overrides.pop("restart", "")
    if restart:  # continue a checkpoint (`Simulation.from_checkpoint`)
        sim = Simulation.from_checkpoint(restart, petsc=petsc, scene=scene, scene_file=scene_file, **overrides)
    else:
        params = resolve(scene, overrides, where="argument", scene_file=scene_file)
        sim = Simulation(params, petsc=petsc)
    try:
        res = sim.solve()
    finally:
        sim.destroy()
    if res.error is not None:
        res.error.results = res
        raise res.error
    return res
