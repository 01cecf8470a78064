"""The driver `python -m mpdem_petsc`: options, PETSc conventions, errors, results contract."""

import json
import os
import re
import subprocess
import sys

import h5py
import numpy as np
import pytest

from mpdem_petsc.element import MicropolarSection
from mpdem_petsc.exact import CantileverSolution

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
    PETSc-shaped name PETSc never reads: refused after it (tests/test_options.py)."""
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
    from mpdem_petsc.cli import singleton_mpi_defaults

    env = {"PATH": "/bin"}
    assert singleton_mpi_defaults(env) == {"OMPI_MCA_pml": "ob1", "OMPI_MCA_btl": "self"}
    assert env["OMPI_MCA_btl"] == "self"
    env = {"OMPI_MCA_btl": "self,vader,tcp"}
    assert singleton_mpi_defaults(env) == {"OMPI_MCA_pml": "ob1"} and env["OMPI_MCA_btl"] == "self,vader,tcp"
    for launcher in ("OMPI_COMM_WORLD_SIZE", "PMIX_RANK", "PMI_RANK"):
        env = {launcher: "2"}
        assert singleton_mpi_defaults(env) == {} and env == {launcher: "2"}
