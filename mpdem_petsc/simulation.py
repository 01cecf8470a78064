"""Scene → models → coupled problem → SNES → results: the one path the CLI and scripts use.

    >>> from mpdem_petsc import solve
    >>> res = solve("fig9", load_steps=2)          # keyword overrides, SI units
    >>> res.runs[0].particles_q[-1, 0]              # (qx, qy, ω) of particle 1, final step

`Simulation` owns the PETSc objects of every run (problem, solver) and destroys them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .assembly import logged
from .partitioning import LayoutError
from .problem import CoupledProblem, ModelError
from .scenes import SceneError, build_runs, resolve
from .solver import ConvergenceError, ContactOpeningError, SolveResult, Solver, load_path


@dataclass
class RunResult:
    """Arrays of one run, one row per recorded load step (results contract, README)."""

    name: str
    problem: CoupledProblem
    solve: SolveResult
    seconds: float = 0.0
    _cache: dict = field(default_factory=dict)

    @property
    def layout(self):
        return self.problem.layout

    @property
    def steps(self):
        return self.solve.steps

    @property
    def complete(self) -> bool:
        return self.solve.complete

    def _states(self):
        if "x" not in self._cache:
            self._cache["x"] = np.array([s.x for s in self.steps]) if self.steps else np.zeros((0, self.problem.n))
        return self._cache["x"]

    @property
    def load(self):
        return np.array([s.load for s in self.steps]).reshape(-1, 3)

    @property
    def iterations(self):
        return np.array([s.iterations for s in self.steps], dtype=np.int64)

    @property
    def reason(self):
        return np.array([s.reason for s in self.steps], dtype=np.int64)

    @property
    def residual(self):
        return np.array([s.residual for s in self.steps], dtype=float)

    # particles
    @property
    def particles_q(self):
        pb = self.problem
        return self._states()[:, : pb.nP].reshape(len(self.steps), pb.Np, 3)

    @property
    def particles_f_de(self):
        return np.array([self.problem.weighted_de_force(x) for x in self._states()]).reshape(-1, self.problem.Np, 3)

    @property
    def particles_f_fe(self):
        return np.array([self.problem.projected_fe_force(x) for x in self._states()]).reshape(-1, self.problem.Np, 3)

    @property
    def overlap(self):
        pb = self.problem
        q = self.particles_q
        return q[:, :-1, 0] - q[:, 1:, 0] if pb.Np else np.zeros((len(self.steps), 0))

    # FE
    @property
    def fe_dofs(self):
        pb = self.problem
        return self._states()[:, pb.oD : pb.oZ]

    @property
    def fe_d(self):
        D = self.fe_dofs
        if not self.problem.Ne:
            return np.zeros((len(self.steps), 0, 3))
        nn = self.problem.Ne + 1
        return np.stack([D[:, 0::4][:, :nn], D[:, 1::4][:, :nn], D[:, 2::4][:, :nn]], axis=-1)

    @property
    def fe_v_mid(self):
        return self.fe_dofs[:, 3::4]


@dataclass
class Results:
    scene: str
    parameters: dict
    runs: list[RunResult]
    complete: bool
    error: Exception | None = None

    def run(self, name):
        for r in self.runs:
            if r.name == name:
                return r
        raise KeyError(name)


class Simulation:
    """All runs of one resolved scene, with their PETSc objects."""

    def __init__(self, params: dict, monitor=None):
        self.params = params
        self.monitor = monitor
        try:
            with logged("mpdemSetup"):
                self.runs = build_runs(params)
                self.problems = [
                    CoupledProblem(r.layout, r.law, r.section, r.beam_form, r.qbar, r.qhat) for r in self.runs
                ]
        except (LayoutError, ModelError, ValueError) as exc:
            raise SceneError(str(exc)) from None
        self.solvers = [
            Solver(pb, monitor=self._monitor_for(r.name), initial_overlap_factor=params.get("initial_overlap_factor", 1.0))
            for r, pb in zip(self.runs, self.problems)
        ]
        p = params
        self.path = load_path(p["Fx"], p["Fy"], p.get("M", 0.0), p["load_steps"])
        for s in self.solvers:
            s.configure(max(float(np.linalg.norm(self.path[-1])), 1e-300))

    def _monitor_for(self, name):
        if self.monitor is None:
            return None
        return lambda k, rec: self.monitor(name, k, rec)

    def solve(self, on_step=None) -> Results:
        out = []
        results = Results(self.params["scene"], self.params, out, complete=False)
        for run, pb, solver in zip(self.runs, self.problems, self.solvers):
            sr = SolveResult()
            rr = RunResult(run.name, pb, sr)
            out.append(rr)
            t0 = time.perf_counter()
            try:
                with logged("mpdemSolve"):
                    solver.solve(self.path, sr, on_step=(lambda _r: on_step(results)) if on_step else None)
            except (ConvergenceError, ContactOpeningError) as exc:
                rr.seconds = time.perf_counter() - t0
                results.error = exc
                return results
            rr.seconds = time.perf_counter() - t0
        results.complete = True
        return results

    def destroy(self):
        for s in self.solvers:
            s.destroy()
        for pb in self.problems:
            pb.destroy()


def solve(scene: str = "fig9", **overrides) -> Results:
    """Resolve scene ``scene`` with keyword ``overrides`` and solve it (Python API).

    Raises `SceneError` for bad input, `ConvergenceError` / `ContactOpeningError` when the
    solve fails (the completed steps are on the exception's ``results`` attribute).
    """
    params = resolve(scene, overrides, where="argument")
    sim = Simulation(params)
    res = sim.solve()
    if res.error is not None:
        res.error.results = res
        raise res.error
    return res
