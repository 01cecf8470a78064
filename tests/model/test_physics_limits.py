"""Physical sanity (issue 10 items 8-11): validity bounds, q̃ from the rod's section, the
admissible axial loads and the proof behind "contact k would open".

Every number below is a hand computation or an independent (dense) route; see
docs/design/decisions/validity.md (VA-1 to VA-7).
"""

import json
import math
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from mechanics import DenseAxial
from mpdem_petsc import solve
from mpdem_petsc.system.admissible import AxialProblem, smallest_admissible_fx
from mpdem_petsc.system.problem import CoupledProblem
from mpdem_petsc.scene.files import DYNAMIC_SCENES
from mpdem_petsc.scene.files import SCENE_NAMES
from mpdem_petsc.errors import SceneError
from mpdem_petsc.scene.runs import build_runs, law_of, section_of
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import Simulation
from mpdem_petsc.errors import ContactOpeningError, ValidityError
from mpdem_petsc.model.validity import QUANTITIES, measures

from paths import DOCS, ROOT, TESTS  # noqa: E402,F401 (tests/conftest.py puts tests/ on sys.path)

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
           OMPI_MCA_rmaps_base_oversubscribe="1")
MPIEXEC = shutil.which("mpiexec")
README = DOCS / "guide" / "validity.md"  # the guide's page of the limits


def cli(*args, nproc=None):
    cmd = [sys.executable, "-m", "mpdem_petsc", *args]
    if nproc:
        cmd = [MPIEXEC, "-n", str(nproc), *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=300)


def one_line_exit_2(p):
    assert p.returncode == 2, p.stderr
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr, p.stderr
    return p.stderr


# =======================================================================================
# item 9: q̃ = (h A^e - V)/(h A^e) with the rod's section A^e = π fe_radius²
# =======================================================================================
def test_qtilde_uses_the_rod_section():
    """fig12's B̃ element [8, 12] cm holds 2.5 sphere volumes V = (10/3)πR³ (the half sphere
    at 8 cm and the spheres at 9 and 10 cm, §2.4.4).
    With h = 8R: fe_radius = R gives 1 - (10/3)/8 = 7/12; fe_radius = 2R gives
    1 - (10/3)πR³ / (8R·4πR²) = 1 - 10/96 = 43/48."""
    R = 0.005
    same = build_runs(resolve("fig12"))[0].layout
    assert same.qtilde[1] == pytest.approx(7 / 12, rel=1e-13)
    double = build_runs(resolve("fig12", dict(fe_radius=2 * R)))[0].layout
    assert double.qtilde[1] == pytest.approx(43 / 48, rel=1e-13)
    assert np.all(double.qtilde[[0, 2, 3]] == 0.0)
    # the B̃ element's FE weight is q̂ + q̃ (eq. 119): 43/48 for every field at q̂ = 0
    assert double.element_weights((0.0, 0.0, 0.0))[1] == pytest.approx([43 / 48] * 3, rel=1e-13)


def test_qtilde_outside_0_1_is_an_input_error():
    """fe_radius = 2 mm: h π r² = 0.04 π 4e-6 = 5.03e-7 m³ < V = 2.5 (4/3) π R³ = 1.31e-6 m³,
    q̃ = 1 - V/(hA) = -1.604; the smallest rod that holds the spheres has
    r² = V/(π h) = 2.5 (4/3) R³ / h, r = 3.227 mm."""
    R, h = 0.005, 0.04
    V = 2.5 * 4 / 3 * math.pi * R**3
    qt = 1 - V / (h * math.pi * 0.002**2)
    r_min = math.sqrt(V / (math.pi * h))
    with pytest.raises(SceneError) as e:
        Simulation(resolve("fig12", dict(fe_radius=0.002)))
    msg = str(e.value)
    assert f"q-tilde = {qt:.4g}" in msg and "fe_radius = 0.002 m" in msg and "de_radius = 0.005 m" in msg
    assert f"fe_radius >= {r_min:.4g} m" in msg
    err = one_line_exit_2(cli("-scene", "fig12", "-fe_radius", "0.002"))
    assert "q-tilde = -1.604 in B-tilde element 2 [0.08, 0.12] m is outside [0, 1]" in err


# =======================================================================================
# item 8: answers outside the models' validity are refused
# =======================================================================================
def test_gpa_for_pa_in_the_string_is_refused_before_the_first_step():
    """de_E = 29 Pa: δn = (3Fx/(4E0√R0))^(2/3) = 454.7 m at every contact, δn/R = 9.09e4:
    known in closed form (statically determinate string) before any step is solved."""
    law = law_of(resolve("string", dict(de_E=29.0)))
    ratio = float(law.overlap_for_force(1e4)) / 0.005
    assert ratio == pytest.approx(9.09e4, rel=1e-3)
    err = one_line_exit_2(cli("-scene", "string", "-de_E", "29"))
    assert (f"overlap/radius = {ratio:.3g} at every contact under Fx = 10000 N (closed form, before load step 1) "
            "exceeds 0.2") in err
    sim = Simulation(resolve("string", dict(de_E=29.0, quiet=True)))
    res = sim.solve()
    assert isinstance(res.error, ValidityError) and res.error.step == 0
    assert res.runs[0].steps == []  # nothing solved, nothing to keep


def test_gpa_for_pa_in_the_beam_is_refused_at_the_first_step(tmp_path):
    """fe_E = 29 Pa: step 1 carries Fx/4 = 250 N, u_,x = 250/((λ+2μ+κ)A) = 7.93e4 in every
    element (λ = Eν/((1+ν)(1-2ν)), μ = E/(2(1+ν)), κ = 0.1μ, A = π(5 mm)²)."""
    E, nu, A = 29.0, 0.3, math.pi * 0.005**2
    mu = E / (2 * (1 + nu))
    strain = 250.0 / ((E * nu / ((1 + nu) * (1 - 2 * nu)) + 2.1 * mu) * A)
    err = one_line_exit_2(cli("-scene", "beam", "-fe_E", "29"))
    assert f"|u_,x| = {strain:.3g} at element 1, load step 1 (Fx=250 N, Fy=0 N, M=0 N*m) exceeds 0.5" in err
    out = tmp_path / "b.h5"
    p = cli("-scene", "beam", "-fe_E", "29", "-allow_large_deformation", "-quiet", "-output", str(out))
    assert p.returncode == 0, p.stderr
    with h5py.File(out) as h:
        assert json.loads(h.attrs["parameters"])["allow_large_deformation"] is True
        assert h["fe/d"][-1, 0, 1] > 1e6  # the "v = 1e7 m"


def test_a_violation_mid_path_keeps_the_steps_before():
    """String with B = 1e-3: the seed moment law gives ω_i + ω_(i+1) = -R Fy/k_r with ω_21 = 0,
    so |ω_2| = R Fy/k_r (k_r = B·4μ/(2-ν)·R^(5/2) = 46.9 N m): 0.267 rad at Fy = 2.5 kN
    (step 5), 0.533 rad at Fy = 5 kN (step 6) > 0.5 rad."""
    p = resolve("string", dict(de_B=1e-3, quiet=True))
    law = law_of(p)
    omega = 0.005 * 5000.0 / law.k_roll
    res = Simulation(p).solve()
    err = res.error
    assert isinstance(err, ValidityError)
    assert (err.quantity, err.step, err.index) == ("|omega|", 6, 2)
    assert err.value == pytest.approx(omega, rel=1e-9) and 0.5 < omega
    assert len(res.runs[0].steps) == 5 and not res.complete
    assert (f"|omega| = {omega:.3g} rad at particle 2, load step 6 (Fx=10000 N, Fy=5000 N, M=0 N*m) "
            "exceeds 0.5 rad") in str(err)


@pytest.mark.parametrize("scene", [s for s in SCENE_NAMES if s not in DYNAMIC_SCENES])  # static load paths
def test_every_preset_is_within_the_bounds(scene):
    """The report's own loads (every preset, default path) stay accepted, and their largest
    values are below every bound (fig9's overlap/R = 0.136 is the closest: decision VA-2)."""
    sim = Simulation(resolve(scene, dict(quiet=True)))
    res = sim.solve()
    assert res.complete
    for pb, rr in zip(sim.problems, res.runs):
        for s in rr.steps:
            for (name, _, bound, _, _), (value, _) in zip(QUANTITIES, measures(pb, s.x)):
                assert value < bound, (name, value)


@pytest.mark.skipif(MPIEXEC is None, reason="no mpiexec")
def test_validity_refusal_is_collective_on_two_ranks():
    serial = one_line_exit_2(cli("-scene", "string", "-de_B", "1e-3", "-particles", "40", "-quiet"))
    p = cli("-scene", "string", "-de_B", "1e-3", "-particles", "40", "-quiet", nproc=2)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.splitlines()[0] + "\n" == serial and "|omega|" in serial  # then mpiexec's own notice


# =======================================================================================
# items 10-11: the admissible axial loads, decided by the mechanics
# =======================================================================================
THREE = dict(particles=3, elements=1, de_E=1e8, fe_E=1e8, Fy=0.0, qhat=(0.5, 0.0, 0.0), qbar=(1.0, 1.0, 1.0),
             load_steps=1, quiet=True)


def three_sphere_fx_min():
    """Spheres at 0, h/2, h on one element, sphere 3 on the clamp: N^u = (1, ½) at spheres
    1, 2, so M = 1.25, B = (0.8, 0.4), u1 = 0.8 δ1 + 1.2 δ2, and with k = q̂ q̄ (λ+2μ+κ)A/h
    the equilibrium of spheres 1 and 2 gives the contact forces
        (1-q̂) t1 = Fx - 0.8 k u1,   (1-q̂) t2 = Fx - 1.2 k u1.
    At t2 = 0 (δ2 = 0): Fx = 0.96 k δ1 and (1-q̂) c δ1^(3/2) = 0.32 k δ1, so
        δ1 = (0.32 k / ((1-q̂) c))²,   Fx_min = 0.96 k δ1."""
    p = resolve("full", dict(THREE, Fx=1.0))
    sec, law = section_of(p), law_of(p)
    k = 0.5 * 1.0 * sec.EA / 0.02
    c = 4 / 3 * law.E0 * math.sqrt(law.R0)
    return 0.96 * k * (0.32 * k / (0.5 * c)) ** 2


def test_three_sphere_smallest_admissible_load_is_the_closed_form():
    fx_min = three_sphere_fx_min()
    assert fx_min == pytest.approx(448.9, rel=1e-3)
    # the refusal of a load below it names contact 2 and the range
    err = one_line_exit_2(cli("-scene", "full", "-particles", "3", "-elements", "1", "-de_E", "1e8", "-fe_E", "1e8",
                              "-Fx", "1", "-Fy", "0", "-qhat", "0.5,0,0", "-qbar", "1", "-load_steps", "1", "-quiet"))
    found = float(re.search(r"allowed: Fx >= ([0-9.e+]+) N", err).group(1))
    assert "contact 2 would open under Fx = 1 N (load step 1)" in err
    assert found == pytest.approx(fx_min, rel=2e-4)  # the bisection's width is 1e-4
    # a path whose first steps lie below it starts there and completes (these soft spheres
    # overlap by 0.38 R there: beyond Hertz's validity, accepted explicitly)
    res = solve("full", **dict(THREE, Fx=1000.0, load_steps=4, allow_large_deformation=True))
    assert res.complete
    assert res.parameters["admissible_Fx_min"] == pytest.approx(fx_min, rel=2e-4)
    np.testing.assert_allclose(res.runs[0].load[:, 0], [res.parameters["admissible_Fx_min"], 500, 750, 1000])


def test_fig9_32_load_steps_completes_and_equals_8_load_steps():
    """Below ≈ 619 N fig9 has no equilibrium (contact 4 would pull): 32 steps start at the
    smallest admissible Fx.  The problem is elastic with one equilibrium per load (the axial
    energy is strictly convex, the transverse stage linear at the overlaps; the glued Mindlin
    law depends on the total δt, not on its history), so the final state does not depend on
    the path."""
    r32, r8 = solve("fig9", load_steps=32, quiet=True), solve("fig9", load_steps=8, quiet=True)
    assert r32.complete and r8.complete and "admissible_Fx_min" not in r8.parameters
    fx_min = r32.parameters["admissible_Fx_min"]
    assert r32.parameters["load_path_start_Fx"] == fx_min
    a, b = r32.runs[0], r8.runs[0]
    assert a.load[0, 0] == fx_min and a.load[1, 0] == 625.0 and len(a.steps) == 64
    for x, y in ((a.particles_q[-1], b.particles_q[-1]), (a.fe_dofs[-1], b.fe_dofs[-1])):
        assert np.max(np.abs(x - y)) <= 1e-10 * np.max(np.abs(y))
    # the progress line says so
    p = cli("-scene", "fig9", "-load_steps", "32")
    assert p.returncode == 0 and f"load path starts at Fx = {fx_min:.6g} N" in p.stderr


def test_a_long_full_overlap_with_fine_load_steps_equals_the_coarse_path():
    """10⁴ spheres, 20 load steps a stage: the first (Fx = 500 N) is below the admissible range, and
    the tension-capable axial problem that finds the range stalls at Fx = 10 kN with every row at
    its float64 floor but a 2-norm above the floor's single-row bound (≈ √n times a row's); it
    used to end the run with exit 3.  Path independence (the elastic problem has one equilibrium
    a load) is the check: the final state equals the default 4-step path's."""
    fine, coarse = (solve("full", particles=10001, load_steps=k, quiet=True) for k in (20, 4))
    assert fine.complete and coarse.complete and "admissible_Fx_min" in fine.parameters
    a, b = fine.runs[0], coarse.runs[0]
    np.testing.assert_array_equal(a.load[-1], b.load[-1])
    for x, y in ((a.particles_q[-1], b.particles_q[-1]), (a.fe_dofs[-1], b.fe_dofs[-1])):
        assert np.max(np.abs(x - y)) <= 1e-8 * np.max(np.abs(y))


@pytest.mark.skipif(MPIEXEC is None, reason="no mpiexec")
def test_fig9_32_load_steps_on_two_ranks(tmp_path):
    for n, name in ((None, "s.h5"), (2, "p.h5")):
        p = cli("-scene", "fig9", "-load_steps", "32", "-quiet", "-output", str(tmp_path / name), nproc=n)
        assert p.returncode == 0, p.stderr
    with h5py.File(tmp_path / "s.h5") as s, h5py.File(tmp_path / "p.h5") as q:
        assert np.array_equal(s["steps/load"][()], q["steps/load"][()])
        assert np.max(np.abs(s["particles/q"][-1] - q["particles/q"][-1])) <= 1e-10 * np.max(np.abs(s["particles/q"][-1]))


def _axial(scene, **kw):
    p = resolve(scene, dict(kw, quiet=True))
    run = build_runs(p)[0]
    pb = CoupledProblem(run.layout, run.law, run.section, run.beam_form, run.qbar, run.qhat)
    return p, pb, AxialProblem(pb)


@pytest.mark.parametrize("scene", ["fig9", "fig12", "fig13"])
def test_axial_stage_decouples_and_the_axial_problem_is_its_solution(scene):
    """The axial state is a function of Fx alone: it does not change while Fy is applied
    (so no contact can open in the transverse stage), and it is the solution of the
    tension-capable axial problem at Fx (every overlap > 0 there)."""
    sim = Simulation(resolve(scene, dict(quiet=True)))
    rr = sim.solve().runs[0]
    pb = sim.problems[0]
    ax = AxialProblem(pb)
    sol = ax.solve(1e4)
    assert sol.converged and sol.admissible
    x4, x8 = rr.steps[3].x, rr.steps[-1].x
    A = ax.A
    assert np.max(np.abs(x8[A] - x4[A])) <= 1e-10 * np.max(np.abs(x4[A]))  # rounding of the increments
    assert np.max(np.abs(sol.x[A] - x8[A])) <= 1e-10 * np.max(np.abs(x8[A]))


def test_fig9_admissible_loads_are_a_half_line():
    """Bisection needs one sign change of min δn: on a grid from 10 N to 100 kN the verdict of
    the axial problem flips exactly once, at the bisected Fx_min, and agrees with the dense
    reduced check at every point."""
    p, pb, ax = _axial("fig9")
    dense = DenseAxial(p)
    grid = np.geomspace(10.0, 1e5, 25)
    verdict = [ax.solve(f).admissible for f in grid]
    assert verdict == [bool(np.min(dense.solve(f)[0]) > 0) for f in grid]
    flips = np.nonzero(np.diff(np.array(verdict, dtype=int)))[0]
    assert flips.size == 1
    fx_min, _ = smallest_admissible_fx(ax, grid[flips[0]], grid[flips[0] + 1])
    assert grid[flips[0]] < fx_min <= grid[flips[0] + 1]
    assert np.min(dense.solve(fx_min)[0]) > 0 > np.min(dense.solve(fx_min / 1.001)[0])


def test_readme_admissible_range_table_is_what_the_code_finds():
    """The guide's table (docs/guide/validity.md) of the smallest admissible Fx of every coupled preset."""
    text = README.read_text()
    rows = re.findall(r"^\| `(fig\w+)`[^|]*\| ([^|]+) \|", text.split("### Admissible axial loads")[1], re.M)
    assert {r[0] for r in rows} == {"fig9", "fig10", "fig12", "fig12_unscaled", "fig13"}
    for scene, cell in rows:
        p, pb, ax = _axial(scene)
        if cell.strip().startswith("every"):
            # no smallest load: admissible down to 1 mN and at the preset's load
            assert ax.solve(1e-3).admissible and ax.solve(1e4).admissible
        else:
            value = float(cell.replace("N", "").strip())
            lo = 1e-3
            assert not ax.solve(lo).admissible
            fx_min, _ = smallest_admissible_fx(ax, lo, 1e4)
            assert fx_min == pytest.approx(value, rel=1e-3)


def test_opening_refusal_is_proved_by_the_mechanics():
    """fig9 with q̂ = 0.9: 10 kN needs 2.77 kN of tension in contact 4 (dense check), every Fx
    from 20.1 kN on is admissible, and such a load does solve."""
    sim = Simulation(resolve("fig9", dict(qhat=(0.9, 0.9, 0.9), quiet=True)))
    err = sim.solve().error
    assert isinstance(err, ContactOpeningError) and err.contact == 4
    dense = DenseAxial(resolve("fig9", dict(qhat=(0.9, 0.9, 0.9))))
    dn, f, r = dense.solve(1e4)
    assert int(np.argmin(dn)) == 3 and dn[3] < 0
    assert err.tension == pytest.approx(-f[3], rel=1e-6)
    assert np.min(dense.solve(err.fx_min)[0]) > 0 > np.min(dense.solve(err.fx_min / 1.001)[0])
    # (δn/R = 0.45 there: outside the validity of Hertz, refused unless accepted explicitly)
    ok = solve("fig9", qhat=(0.9, 0.9, 0.9), Fx=1.01 * err.fx_min, quiet=True, allow_large_deformation=True)
    assert ok.complete and np.all(ok.runs[0].overlap > 0)


def test_stalled_newton_at_an_admissible_load_is_not_an_opening():
    """fig9 at 620 N (admissible: just above Fx_min = 618.8 N) with Newton cut short
    (-snes_max_it 3): the step fails, its cuts fall below Fx_min where contact 4 is driven
    towards zero overlap, and the old guess called it "contact 4 would open" (bad input,
    exit 2).  The load is admissible, and the axial problem that says so also gives its
    equilibrium exactly: the step is started again from it and solves (exit 0), with the
    answer of an unhindered run."""
    p, pb, ax = _axial("fig9")
    sol = ax.solve(620.0)
    assert sol.admissible
    p = cli("-scene", "fig9", "-Fx", "620", "-Fy", "0", "-load_steps", "1", "-snes_max_it", "3", "-quiet")
    assert p.returncode == 0 and "would open" not in p.stderr, p.stderr
    q1 = float(re.search(r"particle 1 \(x = [^)]*\) q = \(([0-9.e+-]+) m", p.stdout).group(1))
    ref = solve("fig9", Fx=620.0, Fy=0.0, load_steps=1, quiet=True).runs[0].particles_q[-1, 0, 0]
    assert q1 == pytest.approx(ref, rel=1e-6) and q1 == pytest.approx(sol.x[0], rel=1e-6)


def test_failure_in_the_transverse_stage_is_a_solver_failure():
    """Nothing can open under Fy (the axial state is fixed by Fx): a failed transverse step is
    a solver failure (exit 3) naming the SNES reason, never "would open"."""
    p = cli("-scene", "fig9", "-load_steps", "1", "-quiet", "-snes_type", "nrichardson")
    assert p.returncode == 3, p.stderr
    assert "solver failure: SNES failed at load step 2" in p.stderr and "would open" not in p.stderr
