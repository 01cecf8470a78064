"""The per-step fast paths of issue 22, item 4 (decisions DY-26 - DY-28) against the paths they
replace, kept as class switches: the contact residual added in place (`system.contactresidual`)
against `ContactJacobian.residual`, the split acceleration solve (`dynamic.masssolve`) against
one LU of the whole matrix, the residual reused by the next kick, the light monitor steps.  The
old paths are the oracle: the trajectories, energies and work must agree to 1e-12 (they agree
bit for bit today; the bound leaves room for a PETSc whose LU rounds differently)."""

import os
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

from mpdem_petsc.dynamic.explicit import ExplicitVerlet
from mpdem_petsc.dynamic.masssolve import AccelerationSolve
from mpdem_petsc.dynamic.recorder import Recorder
from mpdem_petsc.model.opening import OpeningHertzMindlin
from mpdem_petsc.model.regions import FREE_DE
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import Simulation
from mpdem_petsc.system.contactmap import Kinematics
from mpdem_petsc.system.problem import CoupledProblem

#: large enough that the spheres of B^DE run past `contactresidual._MIN_RUN` (the slice path)
SCENES = [("string", dict(particles=201)), ("partial", dict(particles=201, elements=8)),
          ("full", dict(particles=201, elements=40))]
FIELDS = ("time", "particles_q", "particles_v", "fe_d", "fe_v", "balance")


def _run(scene, oracle: bool, petsc, monkeypatch, grab=None, **kw):
    """One dynamic run, fast paths on (oracle False) or the old paths (True); ``grab`` collects
    the run's `ExplicitVerlet`."""
    monkeypatch.setattr(ExplicitVerlet, "reference", oracle)
    monkeypatch.setattr(CoupledProblem, "fast_residual", not oracle)
    monkeypatch.setattr(Recorder, "fast", not oracle)
    if grab is not None:
        init = ExplicitVerlet.__init__

        def spy(self, dp):
            init(self, dp)
            grab.append(self)

        monkeypatch.setattr(ExplicitVerlet, "__init__", spy)
    p = resolve(scene, dict(dynamics=True, quiet=True, preload=True, Fy=0.0, pulse="u", load_steps=1, **kw),
                where="argument")
    sim = Simulation(p, petsc=petsc)
    try:
        res = sim.solve(write=False)
    finally:
        sim.destroy()
    assert res.error is None, res.error
    return res.runs[0]


def _agree(a, b):
    for name in FIELDS:
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        assert x.shape == y.shape, name
        if x.size:
            scale = max(float(np.max(np.abs(x))), 1e-300)
            assert np.max(np.abs(x - y)) <= 1e-12 * scale, name
    for kind in ("kinetic", "potential", "external_work"):
        x, y = a.energy(kind), b.energy(kind)
        assert np.max(np.abs(x - y)) <= 1e-12 * max(float(np.max(np.abs(x))), 1e-300), kind


@pytest.mark.parametrize("scene,kw", SCENES, ids=[s for s, _ in SCENES])
@pytest.mark.parametrize("damping", [0.0, 500.0])
def test_explicit_fast_path_gives_the_old_trajectory(scene, kw, damping, monkeypatch):
    """40 velocity Verlet steps, a frame every 7 (so most steps are light ones, DY-28)."""
    petsc = {"ts_type": "basicsymplectic", "ts_max_steps": 40}
    kw = dict(kw, damping=damping, output_every=7)
    old = _run(scene, True, petsc, monkeypatch, **kw)
    new = _run(scene, False, petsc, monkeypatch, **kw)
    assert new.steps_taken == old.steps_taken == 40 and new.dt == old.dt
    _agree(old, new)


@pytest.mark.parametrize("scene,kw", SCENES[:2], ids=[s for s, _ in SCENES[:2]])
def test_implicit_fast_residual_and_light_steps_give_the_old_trajectory(scene, kw, monkeypatch):
    petsc = {"ts_max_steps": 12}
    old = _run(scene, True, petsc, monkeypatch, output_every=5, **kw)
    new = _run(scene, False, petsc, monkeypatch, output_every=5, **kw)
    _agree(old, new)


def _split_against_whole(ev):
    """max |x_split - x_whole| / max |x_whole| over random right-hand sides, and the split's sizes."""
    pb = ev.pb
    whole = AccelerationSolve(ev.Aop, pb, whole=True)
    b, x, y = pb.create_vec(), pb.create_vec(), pb.create_vec()
    rng = np.random.default_rng(7)
    err = 0.0
    for _ in range(3):
        b.setArray(rng.standard_normal(pb.nloc))
        ev.solver.solve(b, x)
        whole.solve(b, y)
        err = max(err, float(np.max(np.abs(x.getArray() - y.getArray())) / np.max(np.abs(y.getArray()))))
    for v in (b, x, y):
        v.destroy()
    whole.destroy()
    return err, ev.solver.diag_idx.size, ev.solver.ksp is None, pb


@pytest.mark.parametrize("scene,kw", SCENES, ids=[s for s, _ in SCENES])
def test_split_acceleration_solve_is_the_whole_matrix_solve(scene, kw, monkeypatch):
    """A⁻¹b by the diagonal rows and the factored coupled block against one LU of all of A, on
    random right-hand sides; the string's A is diagonal (nothing factored), the full overlap's
    B̂ spheres are all coupled (their k_s N Z columns)."""
    grab = []
    init = ExplicitVerlet.__init__

    def spy(self, dp):
        init(self, dp)
        grab.append(_split_against_whole(self))

    monkeypatch.setattr(ExplicitVerlet, "__init__", spy)
    _run(scene, False, {"ts_type": "basicsymplectic", "ts_max_steps": 1}, monkeypatch, **kw)
    err, n_diag, nothing_factored, pb = grab[0]
    assert err <= 1e-12
    free_de = 3 * int(np.count_nonzero(pb.layout.particle_role == FREE_DE))
    if scene == "string":
        assert nothing_factored and n_diag == pb.nloc
    elif scene == "partial":  # the spheres of B^DE (all but the few whose columns the overlap reads)
        assert free_de - 3 * 5 <= n_diag <= free_de
    else:
        assert n_diag <= 6 and not nothing_factored  # the fixed sphere's and the clamped node's rows


@pytest.mark.parametrize("scene,kw", SCENES, ids=[s for s, _ in SCENES])
def test_one_residual_per_explicit_step(scene, kw, monkeypatch):
    """Velocity Verlet evaluates the acceleration twice a step at the same displacement (the
    last kick of a step, the first of the next): the fast path evaluates the residual once a
    step, plus once at the start (the old path twice a step)."""
    calls = []
    form = CoupledProblem.formFunction

    def counting(self, snes, X, F):
        calls.append(1)
        return form(self, snes, X, F)

    monkeypatch.setattr(CoupledProblem, "formFunction", counting)
    steps = 20
    _run(scene, False, {"ts_type": "basicsymplectic", "ts_max_steps": steps}, monkeypatch, output_every=10**6, **kw)
    new = len(calls)
    calls.clear()
    _run(scene, True, {"ts_type": "basicsymplectic", "ts_max_steps": steps}, monkeypatch, output_every=10**6, **kw)
    old = len(calls)
    assert old - new == steps - 1  # (both include the same residuals outside the steps)


@pytest.mark.parametrize("scene,kw", SCENES, ids=[s for s, _ in SCENES])
def test_contact_residual_in_place_is_the_old_sum_with_open_contacts(scene, kw):
    """`ContactResidual.add` against `ContactJacobian.residual` at random states, some contacts
    open (the dynamics' law carries nothing there), bit for bit."""
    p = resolve(scene, dict(quiet=True, **kw), where="argument")
    sim = Simulation(p)
    try:
        pb = sim.problems[0]
        law = OpeningHertzMindlin.of(pb.law)
        rng = np.random.default_rng(3)
        cr = pb._contact_residual
        assert cr.fast
        for trial in range(3):
            nl = cr.nl
            kin = Kinematics(*(rng.standard_normal((4, nl)) * [[1e-4], [1e-5], [1e-3], [1e-3]]))
            kin.dn[:] = np.abs(kin.dn) if trial == 0 else kin.dn
            r0 = rng.standard_normal(pb.nloc)
            old = r0 + pb.cjac.residual(law, kin)
            new = r0.copy()
            cr.add(law, kin, new)
            np.testing.assert_array_equal(new, old)
    finally:
        sim.destroy()


@pytest.mark.skipif(shutil.which("mpiexec") is None, reason="no mpiexec (make install provides Open MPI)")
def test_explicit_dynamics_on_two_ranks_gives_the_serial_trajectory(tmp_path):
    """On 2 ranks the fast residual runs per rank, the solve is the whole-matrix one and the monitor
    the whole one (DY-27, DY-28): the frames of the serial run (split solve, light steps)."""
    args = ["-scene", "partial", "-particles", "201", "-elements", "8", "-dynamics", "-preload", "-pulse", "u",
            "-Fy", "0", "-load_steps", "1", "-ts_type", "basicsymplectic", "-ts_max_steps", "60",
            "-output_every", "20", "-quiet"]
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")
    for name, pre in (("s.h5", []), ("p.h5", [shutil.which("mpiexec"), "-n", "2"])):
        p = subprocess.run(pre + [sys.executable, "-m", "mpdem_petsc", *args, "-output", str(tmp_path / name)],
                           capture_output=True, text=True, env=env, timeout=300)
        assert p.returncode == 0, p.stderr[-2000:]
    with h5py.File(tmp_path / "s.h5") as A, h5py.File(tmp_path / "p.h5") as B:
        assert np.array_equal(A["time"][()], B["time"][()])
        # each against its kind's scale: the rod barely moves before the packet reaches it
        # (its velocities 1e-13 m/s of round-off), the parallel LU rounds differently
        scale = {k: max(np.max(np.abs(A[f"particles/{k}"][()])), np.max(np.abs(A[f"fe/{f}"][()])))
                 for k, f in (("q", "d"), ("v", "v"))}
        for name in ("particles/q", "particles/v", "fe/d", "fe/v", "energy/kinetic", "energy/external_work"):
            x, y = A[name][()], B[name][()]
            ref = scale["q"] if name.endswith(("q", "d")) else scale["v"] if name.endswith("v") else np.max(np.abs(y))
            assert np.max(np.abs(x - y)) <= 1e-12 * ref, name
