"""PETSc options as in any PETSc code (issue 10, items 12-17): bad values, unused options,
the user's tolerances, the KSP for an iterative PC, the Python API's options and results,
and the options recorded in the results file."""

import json
import math
import os
import subprocess
import sys
import tomllib
import warnings

import h5py
import numpy as np
import pytest
from petsc4py import PETSc

from mpdem_petsc.model.exact import CantileverSolution
from mpdem_petsc.model.element import MicropolarSection
from mpdem_petsc.scene.files import DYNAMIC_SCENES
from mpdem_petsc.scene.files import SCENE_NAMES
from mpdem_petsc.errors import SceneError
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import RunResult, Simulation, solve
from mpdem_petsc.errors import ConvergenceError
from mpdem_petsc.static.solver import Solver
from mpdem_petsc.solvers.loadpath import load_path

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
ENV.pop("PETSC_OPTIONS", None)
R = PETSc.SNES.ConvergedReason


def cli(*args, env=None, code=None):
    p = subprocess.run([sys.executable, "-m", "mpdem_petsc", *args], capture_output=True, text=True,
                       env=env or ENV, timeout=180)
    if code is not None:
        assert p.returncode == code, p.stderr + p.stdout
    return p


def one_line(p):
    assert "Traceback" not in p.stderr and "error code" not in p.stderr, p.stderr
    assert p.stderr.count("\n") == 1, p.stderr
    return p.stderr


# probe: the driver with the set-up replaced by a marker, to show a check runs before it
from probes import _PROBE  # noqa: E402 (tests/conftest.py puts tests/ on sys.path)


def cli_no_setup(*args):
    return subprocess.run([sys.executable, "-c", _PROBE, *args], capture_output=True, text=True, env=ENV,
                          timeout=120)


# ----------------------------------------------------------------------------- item 12
@pytest.mark.parametrize(
    "option, value, what, allowed",
    [
        ("-snes_type", "newtonXX", "unknown SNES type 'newtonXX'", "newtonls"),
        ("-pc_type", "foo", "unknown PC type 'foo'", "lu"),
        ("-ksp_type", "bar", "unknown KSP type 'bar'", "gmres"),
        ("-snes_linesearch_type", "x", "unknown SNES line search type 'x'", "bt"),
        ("-sub_pc_type", "foo", "unknown PC type 'foo'", "ilu"),
        ("-proj_ksp_type", "bar", "unknown KSP type 'bar'", "preonly"),
    ],
)
def test_unknown_petsc_type_is_one_line_exit_2_before_the_setup(option, value, what, allowed):
    p = cli_no_setup("-scene", "fig9", option, value)
    assert p.returncode == 2, p.stderr
    line = one_line(p)
    assert f"error: option {option} {value} (from command line): {what}; allowed: " in line
    assert allowed in line.split("allowed: ")[1].split(", ")
    assert "SETUP REACHED" not in p.stderr


def test_unreadable_petsc_number_names_the_option():
    p = cli_no_setup("-scene", "string", "-snes_rtol", "abc")
    assert p.returncode == 2, p.stderr
    assert "error: option -snes_rtol abc (from command line): PETSc cannot use this value" in one_line(p)


def test_bad_type_in_a_scene_files_petsc_section(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('model = "string"\n[petsc]\nsnes_type = "newtonXX"\n')
    p = cli_no_setup("-scene_file", str(f))
    assert p.returncode == 2, p.stderr
    assert "option -snes_type newtonXX (from scene file): unknown SNES type 'newtonXX'" in one_line(p)


# ----------------------------------------------------------------------------- item 13
def test_unknown_name_is_refused_before_the_setup():
    p = cli_no_setup("-scene", "beam", "-elemnts", "4")
    assert p.returncode == 2, p.stderr
    line = one_line(p)
    assert "unknown option(s) -elemnts: neither a parameter of the scene (see -help) nor a PETSc option" in line
    assert "did you mean -elements?" in line


@pytest.mark.parametrize("typo", [["-log_veiw"], ["-snes_converged_reasonn"], ["-sub_pc_typo", "lu"]])
def test_option_petsc_never_read_is_reported_after_the_run(tmp_path, typo):
    out = tmp_path / "r.h5"
    p = cli("-scene", "string", "-load_steps", "1", "-quiet", "-output", str(out), *typo)
    typo = typo[0]
    assert p.returncode == 2, p.stderr
    line = one_line(p)
    assert f"unknown option(s) {typo}: not read by PETSc nor a parameter of scene 'string'" in line
    assert f"results written to {out}" in line
    with h5py.File(out) as h:  # the run itself stands
        assert h.attrs["complete"]
        rec = json.loads(h.attrs["parameters"])["petsc_options"]
    assert rec[typo[1:]]["used"] is False


def test_options_petsc_reads_late_are_accepted():
    """Viewers read at the end of a solve, the log read at PetscInitialize, the inner solver
    of ASM read at the PC's set-up: used, so accepted."""
    p = cli("-scene", "string", "-load_steps", "1", "-quiet", "-snes_view", "-snes_converged_reason",
            "-ksp_converged_reason", "-log_view", "-ksp_type", "gmres", "-pc_type", "asm",
            "-sub_pc_type", "lu", "-sub_pc_factor_mat_ordering_type", "natural",
            "-sub_pc_factor_shift_type", "nonzero", code=0)
    assert "Nonlinear solve converged" in p.stdout


@pytest.mark.skipif(not PETSc.Sys.hasExternalPackage("mumps"), reason="PETSc built without MUMPS")
def test_mumps_option_read_at_factorization_is_accepted():
    cli("-scene", "string", "-load_steps", "1", "-quiet", "-pc_factor_mat_solver_type", "mumps",
        "-mat_mumps_icntl_7", "2", code=0)


# ----------------------------------------------------------------------------- item 14
def _F(p):
    return float(np.linalg.norm([p["Fx"], p["Fy"], p.get("M", 0.0)]))


@pytest.mark.parametrize("scene", [s for s in SCENE_NAMES if s not in DYNAMIC_SCENES])  # static load paths
def test_every_step_of_every_preset_meets_the_tolerance(tmp_path, scene):
    """docs/guide/driver.md: with the default tolerances every accepted step has ‖R‖ ≤ 1e-10‖F_ext‖, and
    its reason is a convergence reason of the solve that reached it (absolute tolerance, or
    the one linear solve of a linear scene)."""
    out = tmp_path / f"{scene}.h5"
    cli("-scene", scene, "-quiet", "-output", str(out), code=0)
    with h5py.File(out) as h:
        F = _F(json.loads(h.attrs["parameters"]))
        groups = [h["runs"][k] for k in h["runs"]] if "runs" in h else [h]
        for g in groups:
            res, reason = g["steps/residual"][()], g["steps/reason"][()]
            assert res.size and np.all(res <= 1e-10 * F), (scene, res / F)
            assert set(reason) <= {int(R.CONVERGED_FNORM_ABS), int(R.CONVERGED_ITS)}, reason


def _string_solver():
    from mpdem_petsc.system.problem import CoupledProblem
    from mpdem_petsc.scene.runs import build_runs

    p = resolve("string", dict(load_steps=1))
    run = build_runs(p)[0]
    pb = CoupledProblem(run.layout, run.law, run.section, run.beam_form, run.qbar, run.qhat)
    s = Solver(pb)
    s.configure(1.0)  # ‖F_ext‖ = 1: atol = 5e-11
    return p, pb, s


def test_stagnation_is_not_reported_as_convergence():
    """Newton stagnating below 1e-3 of its initial residual but above atol stops at once (the
    polish takes over); before, that stop was reported as CONVERGED_SNORM_RELATIVE."""
    p, pb, s = _string_solver()
    assert s._converged(s.snes, 0, (1.0, 0.0, 1.0)) == R.CONVERGED_ITERATING
    assert s._converged(s.snes, 1, (1.0, 1e-2, 1e-4)) == R.CONVERGED_ITERATING
    assert s._converged(s.snes, 2, (1.0, 1e-6, 0.9e-4)) == R.DIVERGED_USER  # stagnation
    assert s._converged(s.snes, 3, (1.0, 1e-6, 4e-11)) == R.CONVERGED_FNORM_ABS
    s.destroy()
    pb.destroy()


def test_a_step_left_above_the_tolerance_is_not_accepted():
    """Whatever stops Newton, with the default tolerances a step ending above atol after the
    polish passes is refused (before: accepted up to 1e3·atol = 5e-8‖F‖)."""
    p, pb, s = _string_solver()
    atol = s.snes.getTolerances()[1]
    calls = []

    def stalled(load):  # every solve ends 100·atol short, "converged" by some test
        calls.append(load)
        return np.zeros(pb.n), R.CONVERGED_SNORM_RELATIVE, 3, np.array([1.0, 100 * atol]), 100 * atol, 0.0

    s.solve_increment = stalled
    pb.reset_base(np.zeros(pb.n))
    reason = s.stepper.solve_to(np.array([1.0, 0.0, 0.0]))[0]
    assert reason == R.DIVERGED_USER
    assert len(calls) == 1 + s.stepper.max_polish  # polished, then refused
    s.destroy()
    pb.destroy()


def test_the_users_rtol_wins(tmp_path):
    """-snes_rtol 1e-3: a step stops by PETSc's relative test and nothing polishes on to the
    absolute tolerance (before: every step went on to 5e-11‖F‖, so -snes_rtol did nothing)."""
    res = solve("fig9", petsc={"snes_rtol": 1e-3})
    atol = 5e-11 * _F(res.parameters)
    for st in res.runs[0].steps:
        assert st.reason in (R.CONVERGED_FNORM_RELATIVE, R.CONVERGED_FNORM_ABS)
        assert st.history[-1] <= (1e-3 * st.history[0] if st.reason == R.CONVERGED_FNORM_RELATIVE else atol)
    default = solve("fig9")
    assert res.runs[0].iterations.sum() < default.runs[0].iterations.sum()
    assert res.runs[0].residual.max() > 1e3 * atol  # the user's tolerance, not ours
    # the same from the command line
    out = tmp_path / "r.h5"
    cli("-scene", "fig9", "-quiet", "-snes_rtol", "1e-3", "-output", str(out), code=0)
    with h5py.File(out) as h:
        assert np.array_equal(h["steps/iterations"][()], res.runs[0].iterations)


# ----------------------------------------------------------------------------- item 15
def test_iterative_pc_alone_gets_gmres_and_the_right_answer(tmp_path):
    """-pc_type ilu with the default preonly applied ILU(0) once as if it were a solve: fig9
    failed (DIVERGED_LINE_SEARCH, no hint).  Now the KSP is GMRES and the answer is the LU
    run's."""
    out = tmp_path / "f.h5"
    p = cli("-scene", "fig9", "-load_steps", "1", "-quiet", "-pc_type", "ilu", "-ksp_view", "-output", str(out),
            code=0)
    assert "type: gmres" in p.stdout and "type: ilu" in p.stdout
    ref = solve("fig9", load_steps=1).runs[0].particles_q[-1]
    with h5py.File(out) as h:
        q = h["particles/q"][-1]
        assert np.all(h["steps/residual"][()] <= 1e-10 * _F(json.loads(h.attrs["parameters"])))
    assert np.max(np.abs(q - ref)) <= 1e-8 * np.max(np.abs(ref))


def test_linear_solve_failure_names_the_ksp_and_pc():
    p = cli("-scene", "string", "-load_steps", "1", "-quiet", "-ksp_type", "gmres", "-pc_type", "jacobi",
            "-ksp_max_it", "3", code=3)
    assert "linear solver: KSP gmres, PC jacobi, KSP reason DIVERGED_MAX_IT" in p.stderr
    p = cli("-scene", "string", "-load_steps", "1", "-quiet", "-ksp_type", "preonly", "-pc_type", "jacobi", code=3)
    assert "KSP preonly applies the iterative PC jacobi once; give -ksp_type gmres" in p.stderr


# ----------------------------------------------------------------------------- item 16
def _db(prefix):
    return {k: v for k, v in PETSc.Options().getAll().items() if k.startswith(prefix)}


def test_api_takes_petsc_options_under_its_own_prefix():
    opts = PETSc.Options()
    opts.setValue("snes_type", "nrichardson")  # a global option must not reach the API's solver
    try:
        a = Simulation(resolve("string", dict(load_steps=1)), petsc={"snes_linesearch_type": "basic"})
        b = Simulation(resolve("string", dict(load_steps=1)))
        assert a.prefix != b.prefix and a.prefix.startswith("mpdem_")
        snes = a.solvers[0].snes
        assert snes.getOptionsPrefix() == a.prefix
        assert snes.getType() == "newtonls" and snes.getLineSearch().getType() == "basic"
        assert b.solvers[0].snes.getLineSearch().getType() == "bt"
        assert _db(a.prefix) == {a.prefix + "snes_linesearch_type": "basic"}
        res = a.solve()
        assert res.complete
        assert res.parameters["petsc_options"] == {
            "snes_linesearch_type": {"value": "basic", "source": "argument", "used": True}}
        a.destroy()
        b.destroy()
        assert _db(a.prefix) == {}  # removed from the database
    finally:
        opts.delValue("snes_type")


def test_api_reads_the_scene_files_petsc_section(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('model = "string"\n[de]\nparticles = 7\n[petsc]\nsnes_linesearch_type = "basic"\n')
    sim = Simulation(resolve(scene_file=f))
    assert sim.solvers[0].snes.getLineSearch().getType() == "basic"
    sim.destroy()
    # the petsc dict wins over the file
    sim = Simulation(resolve(scene_file=f), petsc={"snes_linesearch_type": "l2"})
    assert sim.solvers[0].snes.getLineSearch().getType() == "l2"
    sim.destroy()


def test_api_bad_option_value_is_a_scene_error_before_the_setup(monkeypatch):
    import mpdem_petsc.simulation as simulation

    monkeypatch.setattr(simulation, "build_runs", lambda *a: pytest.fail("set-up reached"))
    with pytest.raises(SceneError, match=r"option -mpdem_\d+_snes_type newtonXX: unknown SNES type"):
        Simulation(resolve("string"), petsc={"snes_type": "newtonXX"})
    with pytest.raises(SceneError, match="unknown PETSc option"):
        Simulation(resolve("string"), petsc={"particlez": 3})
    with pytest.raises(SceneError, match="load_steps: scene parameter"):
        Simulation(resolve("string"), petsc={"load_steps": 3})
    assert not any(k.startswith("mpdem_") for k in PETSc.Options().getAll())


def test_api_unused_option_is_a_warning():
    with pytest.warns(UserWarning, match="snes_rtoll"):
        res = solve("string", load_steps=1, petsc={"snes_rtoll": 1e-9})
    assert res.unused_options == ["snes_rtoll"]
    assert res.complete


def test_api_writes_the_results_file(tmp_path):
    out = tmp_path / "s.h5"
    res = solve("string", load_steps=1, output=str(out))
    with h5py.File(out) as h:
        assert h.attrs["complete"]
        assert np.array_equal(h["particles/q"][()], res.runs[0].particles_q)


def test_results_outlive_the_petsc_objects():
    """docs/guide/python-api.md: sim.solve(); sim.destroy(); then the arrays, projected forces included."""
    sim = Simulation(resolve("fig9", dict(load_steps=1)))
    res = sim.solve()
    rr = res.runs[0]
    assert isinstance(rr, RunResult) and rr.frozen
    assert not hasattr(rr, "problem")
    sim.destroy()
    f = rr.particles_f_fe[-1]
    assert isinstance(f, np.ndarray) and f.shape == (21, 3)
    assert (rr.particles_f_de[-1, 0] + f[0])[0] == pytest.approx(1e4, rel=1e-10)
    assert rr.fe_d.shape == (2, 6, 3) and rr.overlap.shape == (2, 20)


# ----------------------------------------------------------------------------- item 17
def test_petsc_options_recorded_with_their_source(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('model = "string"\n[petsc]\nksp_type = "preonly"\nsnes_max_it = 40\n')
    out = tmp_path / "r.h5"
    env = dict(ENV, PETSC_OPTIONS="-snes_linesearch_type bt")
    cli("-scene_file", str(f), "-load_steps", "1", "-quiet", "-snes_rtol", "1e-9", "-snes_max_it", "30",
        "-output", str(out), env=env, code=0)
    with h5py.File(out) as h:
        rec = json.loads(h.attrs["parameters"])["petsc_options"]
    assert rec == {
        "snes_rtol": {"value": "1e-9", "source": "command line", "used": True},
        "snes_max_it": {"value": "30", "source": "command line", "used": True},
        "snes_linesearch_type": {"value": "bt", "source": "environment PETSC_OPTIONS", "used": True},
        "ksp_type": {"value": "preonly", "source": "scene file", "used": True},
    }
    p = cli("-scene_file", str(f), "-snes_rtol", "1e-9", "-print_scene", env=env, code=0)
    petsc = tomllib.loads(p.stdout)["petsc"]
    assert petsc == {"ksp_type": "preonly", "snes_max_it": "40", "snes_rtol": "1e-9", "snes_linesearch_type": "bt"}
    assert 'snes_rtol = "1e-9"  # command line' in p.stdout
    assert 'snes_linesearch_type = "bt"  # environment PETSC_OPTIONS' in p.stdout
