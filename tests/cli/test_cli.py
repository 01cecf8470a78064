"""The driver `python -m mpdem_petsc`: options, PETSc conventions, errors, results contract."""

import json
import os
import re
import subprocess
import sys

import h5py
import numpy as np
import pytest

from mpdem_petsc.model.element import MicropolarSection
from mpdem_petsc.model.exact import CantileverSolution

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")


def run(*args, check=None):
    p = subprocess.run(
        [sys.executable, "-m", "mpdem_petsc", *args], capture_output=True, text=True, env=ENV, timeout=120
    )
    if check is not None:
        assert p.returncode == check, p.stderr + p.stdout
    return p


def test_beam_results_contract_and_exact_tip(tmp_path):
    out = tmp_path / "beam.h5"
    run("-scene", "beam", "-elements", "10", "-load_steps", "2", "-quiet", "-output", str(out), check=0)
    with h5py.File(out) as h:
        assert h.attrs["scene"] == "beam"
        assert h.attrs["complete"]
        params = json.loads(h.attrs["parameters"])
        assert params["elements"] == 10 and params["fe_E"] == 10e9
        load = h["steps/load"][()]
        assert load.shape == (4, 3)
        assert np.allclose(load[-1], [1e3, 1e3, 0.0])
        assert np.allclose(load[1], [1e3, 0.0, 0.0])  # Fx first, then Fy with Fx held
        d = h["fe/d"][()]
        assert d.shape == (4, 11, 3)
        assert h["fe/v_mid"].shape == (4, 10)
        assert np.all(h["steps/reason"][()] > 0)
        x = h["fe/x"][()]
    sec = MicropolarSection(E=10e9, nu=0.3, radius=0.005)
    ex = CantileverSolution(sec, 0.2, 1e3, 1e3)
    assert d[-1, :, 0] == pytest.approx(ex.u(x), rel=1e-12, abs=1e-18)
    assert d[-1, 0, 1] - ex.v(0.0) == pytest.approx(ex.tip_v_error(np.diff(x)), rel=1e-6)


def test_linear_scene_costs_one_factorization():
    p = run("-scene", "beam", "-load_steps", "3", "-quiet", "-log_view", check=0)
    m = re.search(r"^MatLUFactorNum\s+(\d+)", p.stdout, re.M)
    assert m and int(m.group(1)) == 1
    m = re.search(r"^KSPSolve\s+(\d+)", p.stdout, re.M)
    assert m and int(m.group(1)) == 6


@pytest.mark.parametrize("scene", ["string", "fig9", "fig12", "fig13"])
def test_snes_test_jacobian(scene):
    p = run("-scene", scene, "-load_steps", "1", "-quiet", "-snes_test_jacobian", check=0)
    ratios = [float(v) for v in re.findall(r"\|\|J - Jfd\|\|_F/\|\|J\|\|_F = ([0-9.eE+-]+)", p.stdout)]
    assert ratios, p.stdout
    assert max(ratios) < 1e-5


def test_unknown_option_is_an_error_before_the_run():
    """A name that is no scene parameter nor a PETSc option: refused before the run; a
    PETSc-shaped name PETSc never reads: refused after it (tests/solvers/test_options.py)."""
    p = run("-scene", "beam", "-snes_monitr", "-elemnts", "4")
    assert p.returncode == 2
    assert "unknown option(s) -elemnts: neither a parameter" in p.stderr
    assert "Traceback" not in p.stderr and "step" not in p.stderr
    p = run("-scene", "beam", "-snes_monitr", "-quiet")
    assert p.returncode == 2
    assert "unknown option(s) -snes_monitr: not read by PETSc" in p.stderr
    assert "Traceback" not in p.stderr and p.stderr.count("\n") == 1


@pytest.mark.parametrize(
    "args, words",
    [
        (["-scene", "nope"], "unknown scene 'nope'"),
        (["-scene", "beam", "-fe_nu", "0.5"], "fe_nu = 0.5 is out of range"),
        (["-scene", "beam", "-elements", "0"], "elements = 0 is out of range"),
        (["-scene", "beam", "-fe_E", "nan"], "fe_E = nan is not finite"),
        (["-scene", "fig9", "-qhat", "0.5,1.2,0"], "qhat = 1.2 is out of range"),
        (["-scene", "string", "-Fx", "-5"], "would open contact 1"),
        (["-scene", "string", "-particles", "1"], "particles = 1 is out of range"),
        (["-scene", "partial", "-hat_end", "0.07"], "hat_end = 0.07 m is not a mesh node"),
        (["-scene", "beam", "-particles", "5"], "does not apply to scene 'beam'"),
    ],
)
def test_bad_input_one_line_exit_2(args, words):
    p = run(*args)
    assert p.returncode == 2, p.stderr
    assert words in p.stderr
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr


def test_help_lists_parameters_with_units():
    p = run("-scene", "fig9", "-help", check=0)
    for name, unit in (("elements", "-"), ("fe_E", "Pa"), ("Fx", "N"), ("M", "N*m"), ("qhat", "-"), ("de_radius", "m")):
        assert re.search(rf"-{name}\s+\S+\s+\[{re.escape(unit)}\]", p.stdout), name
    assert "-snes_type" in p.stdout  # PETSc's own help follows


def test_petsc_options_reach_the_solver():
    p = run("-scene", "fig9", "-load_steps", "1", "-quiet", "-snes_monitor", "-ksp_type", "gmres",
            "-pc_type", "lu", "-snes_linesearch_type", "basic", "-snes_view", check=0)
    assert "SNES Function norm" in p.stdout
    assert "type: gmres" in p.stdout and "type: basic" in p.stdout


def test_fig4_writes_every_mesh(tmp_path):
    out = tmp_path / "fig4.h5"
    run("-scene", "fig4", "-load_steps", "1", "-quiet", "-output", str(out), check=0)
    with h5py.File(out) as h:
        assert sorted(h["runs"]) == ["ne10", "ne2", "ne20", "ne5"]
        assert h["fe/x"].shape == (6,)  # root: the 5-element mesh the report keeps
        tips = {k: h["runs"][k]["fe/d"][-1, 0, 1] for k in h["runs"]}
    # the tip deflection converges from below (error -cLh²/12 < 0 for Fy > 0)
    assert tips["ne2"] < tips["ne5"] < tips["ne10"] < tips["ne20"]


def test_coupled_contract(tmp_path):
    out = tmp_path / "fig12.h5"
    run("-scene", "fig12", "-load_steps", "1", "-quiet", "-output", str(out), check=0)
    with h5py.File(out) as h:
        S = h["steps/load"].shape[0]
        assert h["particles/q"].shape == (S, 11, 3)
        assert h["particles/f_de"].shape == (S, 11, 3)
        assert h["particles/f_fe"].shape == (S, 11, 3)
        assert list(h["particles/role"][()]) == [0] * 4 + [1] * 5 + [2] * 2
        assert h["contacts/overlap"].shape == (S, 10)
        assert h["fe/qtilde"][1] == pytest.approx(7 / 12)
        assert np.all(h["contacts/overlap"][()] > 0)


def test_singleton_mpi_defaults_leave_launched_runs_and_the_users_settings_alone():
    """A run without mpiexec asks Open MPI for its self transport only (a faster start);
    a process started by a launcher, and any MCA value the user set, are left as they are."""
    from mpdem_petsc.cli.driver import singleton_mpi_defaults

    env = {"PATH": "/bin"}
    assert singleton_mpi_defaults(env) == {"OMPI_MCA_pml": "ob1", "OMPI_MCA_btl": "self"}
    assert env["OMPI_MCA_btl"] == "self"
    env = {"OMPI_MCA_btl": "self,vader,tcp"}
    assert singleton_mpi_defaults(env) == {"OMPI_MCA_pml": "ob1"} and env["OMPI_MCA_btl"] == "self,vader,tcp"
    for launcher in ("OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK"):
        env = {launcher: "2"}
        assert singleton_mpi_defaults(env) == {} and env == {launcher: "2"}


@pytest.mark.parametrize("args, word", [(("fig12",), "fig12"), (("-scene", "fig9", "foo"), "foo"),
                                        (("-scene", "fig9", "-quiet", "1", "2"), "2")])
def test_a_stray_argument_is_refused(args, word):
    """PETSc ignores a word that is neither an option nor its value; the driver names it
    (exit 2) instead of running another scene than the user meant."""
    p = run(*args, check=2)
    assert p.stderr.count("\n") == 1 and repr(word) in p.stderr and "Traceback" not in p.stderr


def test_negative_values_and_flags_are_not_stray():
    from mpdem_petsc.solvers.options import stray_arguments

    assert stray_arguments(["-scene", "fig9", "-Fy", "-5", "-quiet", "-log_view", ":x.txt"]) == []
    assert stray_arguments(["-quiet", "a", "b"]) == ["b"]


def test_ts_options_without_dynamics_are_refused_before_the_set_up():
    p = run("-scene", "fig9", "-ts_type", "foo", "-quiet", check=2)
    assert "-ts_type" in p.stderr and "-dynamics" in p.stderr and p.stderr.count("\n") == 1


def test_counts_in_exponent_notation():
    """-particles 1e3 is the integer 1000 (the benchmarks' notation); 1.5 is not a count."""
    from mpdem_petsc.scene.resolve import resolve

    assert resolve("string", {"particles": "1e3"})["particles"] == 1000
    p = run("-scene", "string", "-particles", "1.5", check=2)
    assert "particles" in p.stderr and "cannot be read" in p.stderr


def test_full_overlap_keeps_its_element_length_when_the_string_grows():
    """-particles N alone: the preset's element spans 4 sphere spacings, so N = 101 gets 25
    elements (a fixed 5 would put 20 spheres in each and, at 10⁵, fill the LU densely)."""
    from mpdem_petsc.scene.resolve import resolve

    p = resolve("full", {"particles": 101})
    assert p["elements"] == 25 and p["mesh_end"] == pytest.approx(1.0)
    assert resolve("full", {"particles": 101, "elements": 10})["elements"] == 10


def test_a_closed_pipe_ends_the_run_quietly():
    """`… | head`: the process ends by SIGPIPE (no PETSc signal report, no MPI abort)."""
    p = subprocess.Popen([sys.executable, "-m", "mpdem_petsc", "-scene", "fig9", "-snes_monitor"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV)
    p.stdout.readline()
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(timeout=120) in (-13, 0) and "PETSC ERROR" not in err and "MPI_ABORT" not in err


@pytest.mark.parametrize("content", [None, b"not hdf5", "hdf5"])
def test_plot_refuses_what_is_not_a_results_file(tmp_path, content):
    path = tmp_path / "x.h5"
    if content == "hdf5":
        with h5py.File(path, "w") as f:
            f["a"] = [1]
    elif content is not None:
        path.write_bytes(content)
    p = subprocess.run([sys.executable, "-m", "mpdem_petsc.plot", str(path)], capture_output=True, text=True,
                       env=ENV, timeout=60)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "Traceback" not in p.stderr
