"""Per-run options prefixes (issue 11): in a scene of several runs (fig8's de and fe, fig4's
ne2 … ne20) each run reads ``-<run>_<option>``; an unprefixed option reaches every run that
does not give its own; a scene of one run keeps no run prefix."""

import os
import re
import subprocess
import sys

import h5py
import numpy as np
import pytest
from petsc4py import PETSc

import mpdem_petsc.simulation as simulation
from mpdem_petsc.errors import SceneError
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import Simulation, solve
from mpdem_petsc.static.solver import RunOptions, run_prefixes

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
ENV.pop("PETSC_OPTIONS", None)
R = PETSc.SNES.ConvergedReason


def cli(*args, code=None):
    p = subprocess.run([sys.executable, "-m", "mpdem_petsc", *args], capture_output=True, text=True, env=ENV,
                       timeout=180)
    if code is not None:
        assert p.returncode == code, p.stderr + p.stdout
    return p


def _db(prefix):
    return {k: v for k, v in PETSc.Options().getAll().items() if k.startswith(prefix)}


def _viewed(stdout):
    """The options prefixes of the SNES objects PETSc viewed (``SNES Object: (de_) …``)."""
    return set(re.findall(r"^SNES Object: (?:\((\w+)_\) )?\d+ MPI process", stdout, flags=re.M))


def test_run_prefixes_only_for_several_runs():
    assert run_prefixes(["de", "fe"]) == ["de_", "fe_"]
    assert run_prefixes(["ne2", "ne5", "ne10", "ne20"]) == ["ne2_", "ne5_", "ne10_", "ne20_"]
    assert run_prefixes(["fig9"]) == [""]


def test_run_options_copy_unclaimed_object_options_and_record_their_use():
    """The mechanism alone, under a base prefix of its own: an unprefixed object option is
    copied under the run's prefix unless the run (or another run) claims it; a global
    option is not; `release` removes the copies and marks an original used only when PETSc
    read its copy."""
    opts = PETSc.Options()
    base = "tro_"
    given = {"snes_rtol": "1e-3", "ksp_type": "gmres", "fe_ksp_type": "cg", "de_pc_type": "jacobi",
             "log_trace": None}
    for k, v in given.items():
        opts.setValue(base + k, v)
    try:
        run = RunOptions(base, "fe_", ("de_", "fe_"))
        run.inherit()
        assert run.copies == {"tro_fe_snes_rtol": "tro_snes_rtol"}  # fe's own ksp_type wins
        assert _db(base + "fe_") == {"tro_fe_snes_rtol": "1e-3", "tro_fe_ksp_type": "cg"}
        assert opts.getReal(base + "fe_snes_rtol") == 1e-3  # PETSc reads the copy …
        run.release()
        assert _db(base + "fe_") == {"tro_fe_ksp_type": "cg"}  # … the copy is gone …
        assert opts.used(base + "snes_rtol")  # … and the original counts as read
        run = RunOptions(base, "de_", ("de_", "fe_"))
        run.inherit()
        assert set(run.copies) == {"tro_de_snes_rtol", "tro_de_ksp_type"}
        run.release()  # nothing read the copy of ksp_type: its original stays unread
        assert not opts.used(base + "ksp_type")
        single = RunOptions(base, "", ("",))
        single.inherit()
        assert single.copies == {} and single.prefix == base
    finally:
        for k in list(_db(base)):
            opts.delValue(k)


def test_fig8_runs_take_their_own_options():
    """-de_snes_max_it / -fe_snes_rtol reach their run alone; each run keeps the other
    defaults (before: every run read the same unprefixed options, and these were unused)."""
    sim = Simulation(resolve("fig8", dict(load_steps=2)), petsc={"de_snes_max_it": 1, "fe_snes_rtol": 1e-3})
    try:
        de, fe = sim.solvers
        assert de.snes.getOptionsPrefix() == sim.prefix + "de_" and fe.snes.getOptionsPrefix() == sim.prefix + "fe_"
        rtol_de, _, _, max_it_de = de.snes.getTolerances()
        rtol_fe, _, _, max_it_fe = fe.snes.getTolerances()
        assert (max_it_de, rtol_de) == (1, 1e-14) and (max_it_fe, rtol_fe) == (50, 1e-3)
        assert de.user_tolerances == ("snes_max_it",) and fe.user_tolerances == ("snes_rtol",)
        res = sim.solve(write=False)
    finally:
        sim.destroy()
    assert res.complete and res.unused_options == []
    ref = solve("fig8", load_steps=2)
    assert np.all(res.run("de").iterations <= 1) and ref.run("de").iterations.max() > 1
    for key in ("iterations", "fe_dofs"):
        assert np.array_equal(getattr(res.run("fe"), key), getattr(ref.run("fe"), key))


def test_unprefixed_option_reaches_every_run_unless_it_gives_its_own():
    sim = Simulation(resolve("fig8", dict(load_steps=1)), petsc={"snes_max_it": 0})
    try:
        assert [s.snes.getTolerances()[3] for s in sim.solvers] == [0, 0]
        assert all(s.user_tolerances == ("snes_max_it",) for s in sim.solvers)
    finally:
        sim.destroy()
    sim = Simulation(resolve("fig8", dict(load_steps=1)), petsc={"snes_max_it": 7, "de_snes_max_it": 3})
    try:
        assert [s.snes.getTolerances()[3] for s in sim.solvers] == [3, 7]
        res = sim.solve(write=False)
        # the run's copies have left the database; the user's options are recorded as read
        assert _db(sim.prefix) == {sim.prefix + "snes_max_it": "7", sim.prefix + "de_snes_max_it": "3"}
    finally:
        sim.destroy()
    assert res.complete and res.unused_options == []
    rec = res.parameters["petsc_options"]
    assert rec["snes_max_it"]["used"] and rec["de_snes_max_it"]["used"]
    assert set(rec) == {"snes_max_it", "de_snes_max_it"}


def test_driver_run_prefixes_and_late_read_viewers(tmp_path):
    """From the command line: -snes_view (read at the end of every solve) reaches both runs
    of fig8 and is accepted; -fe_snes_view only fe; fig4's -ne5_snes_view only ne5; a
    single-run scene views its unprefixed SNES."""
    assert _viewed(cli("-scene", "fig8", "-load_steps", "1", "-quiet", "-snes_view", code=0).stdout) == {"de", "fe"}
    assert _viewed(cli("-scene", "fig8", "-load_steps", "1", "-quiet", "-fe_snes_view", code=0).stdout) == {"fe"}
    assert _viewed(cli("-scene", "fig4", "-load_steps", "1", "-quiet", "-ne5_snes_view", code=0).stdout) == {"ne5"}
    assert _viewed(cli("-scene", "string", "-load_steps", "1", "-quiet", "-snes_view", code=0).stdout) == {""}
    out = tmp_path / "f8.h5"
    cli("-scene", "fig8", "-load_steps", "2", "-quiet", "-de_snes_max_it", "1", "-output", str(out), code=0)
    with h5py.File(out) as h:
        assert np.all(h["runs/de/steps/iterations"][()] <= 1)


def test_option_of_a_run_the_scene_does_not_have_is_reported():
    """-ne2_snes_rtol names a run of fig4, not of fig8: PETSc never reads it (exit 2 after
    the run, as any unread option)."""
    p = cli("-scene", "fig8", "-load_steps", "1", "-quiet", "-ne2_snes_rtol", "1e-3", code=2)
    assert "unknown option(s) -ne2_snes_rtol: not read by PETSc" in p.stderr


def test_bad_value_of_a_run_option_is_refused_before_the_problems_are_built(monkeypatch):
    monkeypatch.setattr(simulation, "CoupledProblem", lambda *a, **k: pytest.fail("set-up reached"))
    with pytest.raises(SceneError, match=r"option -mpdem_\d+_de_snes_max_it abc: PETSc cannot use this value"):
        Simulation(resolve("fig8"), petsc={"de_snes_max_it": "abc"})
    assert not any(k.startswith("mpdem_") for k in PETSc.Options().getAll())
    p = cli("-scene", "fig8", "-load_steps", "1", "-quiet", "-fe_snes_max_it", "x", code=2)
    assert p.stderr.startswith("mpdem_petsc: error: option -fe_snes_max_it x: PETSc cannot use this value")
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr


# ----------------------------------------------------------------------------- fieldsplit
class _FieldsFromThePermutation:
    """The owned storage rows of the fields P, D, Z from the problem's logical layout
    x = [P, Ď, Z] and its storage permutation: a stand-in for the problem's dof map
    (`problem.dofmap.field_is()`) while the problem has none."""

    def __init__(self, pb):
        self.pb = pb

    def field_is(self):
        pb = self.pb
        out = {}
        for name, lo, hi in (("P", 0, pb.nP), ("D", pb.oD, pb.oZ), ("Z", pb.oZ, pb.n)):
            rows = np.sort(pb.perm[lo:hi])
            rows = rows[(rows >= pb.r0) & (rows < pb.r1)]
            if hi > lo:
                out[name] = PETSc.IS().createGeneral(rows.astype(PETSc.IntType), comm=pb.comm)
        return out


def test_fieldsplit_splits_are_the_named_fields(monkeypatch):
    """-pc_type fieldsplit: the splits are the fields P, D, Z by name, their options
    (-fieldsplit_P_pc_type …) are read, and the answer is the LU run's (before: PETSc's
    default split by block size found one field and PCSetUp failed)."""
    real = simulation.CoupledProblem

    def with_dofmap(*a, **k):
        pb = real(*a, **k)
        if not hasattr(pb, "dofmap"):
            pb.dofmap = _FieldsFromThePermutation(pb)
        return pb

    monkeypatch.setattr(simulation, "CoupledProblem", with_dofmap)
    petsc = {"pc_type": "fieldsplit", "pc_fieldsplit_type": "multiplicative"}
    for f in "PDZ":
        petsc[f"fieldsplit_{f}_pc_type"] = "lu"
        petsc[f"fieldsplit_{f}_pc_factor_mat_ordering_type"] = "natural"
    sim = Simulation(resolve("fig9", dict(load_steps=1)), petsc=petsc)
    try:
        res = sim.solve(write=False)
        ksp = sim.solvers[0].snes.getKSP()
        subs = ksp.getPC().getFieldSplitSubKSP()
        assert ksp.getType() == "gmres"  # an iterative PC without -ksp_type
        assert [k.getOptionsPrefix() for k in subs] == [sim.prefix + f"fieldsplit_{f}_" for f in "PDZ"]
        assert [k.getPC().getType() for k in subs] == ["lu"] * 3
        sizes = [k.getOperators()[0].getSize()[0] for k in subs]
    finally:
        sim.destroy()
    assert res.complete and res.unused_options == []
    rr = res.runs[0]
    assert sizes[0] == 3 * rr.Np and sizes[1] == 4 * rr.Ne + 3 and sum(sizes) == rr.n
    ref = solve("fig9", load_steps=1).runs[0].particles_q[-1]
    assert np.max(np.abs(rr.particles_q[-1] - ref)) <= 1e-8 * np.max(np.abs(ref))
