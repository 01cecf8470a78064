"""The default reuse of Jacobians and their LU factorizations across load steps and polish
passes (solver module docstring; docs/design/decisions/solvers.md SO-12 to SO-16)."""

import numpy as np
import pytest
from petsc4py import PETSc

from dense import dense_jacobian, dense_residual
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import Simulation
from mpdem_petsc.static.solver import LAG_OPTIONS, Solver

R = PETSc.SNES.ConvergedReason
EVENTS = ("SNESJacobianEval", "MatLUFactorNum", "MatLUFactorSym")


def _counts():
    return np.array([PETSc.Log.Event(e).getPerfInfo()["count"] for e in EVENTS])


def _run(scene, petsc=None, **kw):
    """(simulation, its StepRecords, PETSc's event counts over set-up and solve)."""
    PETSc.Log.begin()
    before = _counts()
    sim = Simulation(resolve(scene, kw), petsc=petsc)
    res = sim.solve(write=False)
    assert res.error is None
    return sim, res.runs[0].steps, _counts() - before


def test_a_reused_jacobian_is_a_reused_factorization():
    """PETSc's own counts: with the reuse, every Jacobian evaluation is one numeric LU
    factorization and a reused one none (the PC sees an unchanged operator); the only other
    factorization is the L2 projection's M, and each matrix is factored symbolically once
    per scene.  The recorded per-step counts add up to PETSc's."""
    sim, steps, (nj, num, sym) = _run("full")
    assert nj == sum(s.jacobians for s in steps)
    assert num == nj + 1 and sym == 2
    # Newton (a fresh Jacobian at every iteration, PETSc's -snes_lag_jacobian 1) on the same
    # scene: one Jacobian per iteration, so the reuse saves iterations' worth of factorizations
    sim1, steps1, (nj1, num1, sym1) = _run("full", {"snes_lag_jacobian": 1})
    assert [s.jacobians for s in steps1] == [s.iterations for s in steps1]
    assert nj1 == sum(s.iterations for s in steps1) and num1 == nj1 + 1 and sym1 == 2
    assert nj <= nj1 // 2
    sim.destroy()
    sim1.destroy()


def test_answers_move_only_within_the_tolerance():
    """Reuse and Newton both stop at ‖R‖ ≤ atol = 5e-11‖F_ext‖, by different paths.  At every
    load step their states x₁, x₂ differ by the linear response to their residuals, evaluated
    densely from the absolute states: J (x₁ - x₂) = R(x₁) - R(x₂) (to 10 %, above round-off of
    x), so ‖x₁ - x₂‖∞ ≤ ‖J⁻¹‖∞ (‖R(x₁)‖∞ + ‖R(x₂)‖∞): the answers move within the tolerance
    and by nothing else."""
    sim, steps, _ = _run("full")
    sim1, steps1, _ = _run("full", {"snes_lag_jacobian": 1})
    pb = sim.problems[0]
    atol = 5e-11 * float(np.linalg.norm(steps[-1].load))
    moved = 0.0
    for a, b in zip(steps, steps1):
        np.testing.assert_array_equal(a.load, b.load)
        assert a.residual <= atol and b.residual <= atol
        pb.set_load(a.load)
        Jinv = np.linalg.inv(dense_jacobian(pb, a.x))
        ra, rb = dense_residual(pb, a.x), dense_residual(pb, b.x)
        diff = a.x - b.x
        lin = Jinv @ (ra - rb)
        roundoff = 1e-15 * np.max(np.abs(a.x))
        assert np.max(np.abs(diff - lin)) <= 0.1 * np.max(np.abs(diff)) + roundoff
        bound = np.max(np.sum(np.abs(Jinv), axis=1)) * (np.max(np.abs(ra)) + np.max(np.abs(rb)))
        assert np.max(np.abs(diff)) <= bound
        moved = max(moved, np.max(np.abs(diff)) / roundoff)
    assert moved > 10  # the paths differ above round-off
    sim.destroy()
    sim1.destroy()


@pytest.mark.parametrize("option", LAG_OPTIONS)
def test_the_users_lag_option_turns_the_reuse_off(option):
    """Any PETSc lag option is the user's: PETSc lags (or not) as asked, nothing of ours."""
    value = 2 if option in ("snes_lag_jacobian", "snes_lag_preconditioner") else True
    sim, steps, (nj, num, _) = _run("string", {option: value}, load_steps=2)
    assert not sim.solvers[0].reuse_jacobian
    if option == "snes_lag_jacobian":  # a Jacobian at iterations 0, 2, 4 … of each solve
        assert all(s.jacobians <= s.iterations for s in steps)
        assert nj < sum(s.iterations for s in steps)
    sim.destroy()
    sim2, _, _ = _run("string", load_steps=2)
    assert sim2.solvers[0].reuse_jacobian  # the default
    sim2.destroy()


def test_a_step_failing_after_a_reuse_is_solved_again_with_newton():
    """A reused factorization can mislead the line search.  Such a failure is not yet the
    step's: the stepper solves the same load again from the same base, with a fresh Jacobian
    at every iteration, before any cut (before: the step was cut at once)."""
    sim = Simulation(resolve("string", dict(load_steps=1)))
    pb = sim.problems[0]
    s = Solver(pb)
    s.configure(1.0)
    calls = []
    real = s.solve_increment

    def flaky(load):
        calls.append((s.reuse_next, s.fresh_only))
        if not s.fresh_only:  # the run with the reused factorization fails
            s.reused_iterations = 2
            return np.zeros(pb.n), R.DIVERGED_LINE_SEARCH, 2, np.array([1.0, 0.9]), 0.9, 0.0
        return real(load)

    s.solve_increment = flaky
    pb.reset_base(np.zeros(pb.n))
    s.stepper.initial_guess(np.array([1e4, 0.0, 0.0]))
    s.stepper._trusted = True
    reason, its, hist, res, dt = s.stepper.solve_to(np.array([1e4, 0.0, 0.0]))
    assert reason > 0 and res <= s.snes.getTolerances()[1]
    assert calls[0] == (True, False) and calls[1] == (False, True) and not s.fresh_only
    assert its >= 2 and hist[:2].tolist() == [1.0, 0.9]
    s.destroy()
    sim.destroy()


def test_snes_view_shows_no_lag_after_a_default_solve(tmp_path):
    """The reuse sets PETSc's lag iteration by iteration; a solve ends with PETSc's default
    (lag 1) again, so -snes_view, printed at the end of each solve, tells no tale of a lag
    the user never asked for (before: "Jacobian is never rebuilt").  The user's lag shows."""
    import os
    import subprocess
    import sys

    def view(*extra):
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
        env.pop("PETSC_OPTIONS", None)
        p = subprocess.run([sys.executable, "-m", "mpdem_petsc", "-scene", "full", "-load_steps", "1", "-quiet",
                            "-snes_view", "-output", str(tmp_path / "v.h5"), *extra],
                           capture_output=True, text=True, env=env, timeout=120)
        assert p.returncode == 0, p.stderr
        return p.stdout

    out = view()
    assert out.count("SNES Object") >= 2 and "rebuilt" not in out
    assert "Jacobian is rebuilt every 3 SNES iterations" in view("-snes_lag_jacobian", "3")
