"""Time integration (issue 14): the TS problem, its Jacobian, exact solutions, results, bad input."""

import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from mpdem_petsc.dynamic.driving import LoadHistory, consistent_state, free_dofs
from mpdem_petsc.dynamic.problem import DynamicProblem
from mpdem_petsc.system.mass import mass_model
from mpdem_petsc.system.problem import CoupledProblem
from mpdem_petsc.errors import SceneError
from mpdem_petsc.scene.runs import build_runs
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import Simulation
from mpdem_petsc.static.solver import Solver
from mpdem_petsc.solvers.loadpath import load_path

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")


def dyn(scene, petsc=None, **kw):
    """Solve a scene in time (Python API), the results as plain arrays."""
    xdmf = kw.pop("xdmf", False)
    params = resolve(scene, dict(dynamics=True, quiet=True, **kw), where="argument")
    params["xdmf"] = xdmf
    sim = Simulation(params, petsc=petsc)
    try:
        res = sim.solve(write=bool(kw.get("output")))
    finally:
        sim.destroy()
    if res.error is not None:
        res.error.results = res
        raise res.error
    return res


def test_single_element_axial_oscillator_matches_its_exact_solution():
    """One element clamped at x = L, a step Fx at node 1: the free u dof has the consistent
    mass m = ρAh/3 (eq. 42) and stiffness k = (λ+2μ+κ)A/h, so u(t) = (F/k)(1 - cos ωt),
    ω² = k/m.  The trapezoidal rule (ρ∞ = 1) has the phase error ω³Δt²t/12: second order."""
    F, rho = 1e3, 2500.0
    p = resolve("beam", dict(elements=1, Fx=F, Fy=0.0))
    sec = build_runs(p)[0].section
    h = p["mesh_end"] - p["mesh_start"]
    k, m = sec.EA / h, rho * sec.area * h / 3.0
    w = np.sqrt(k / m)
    T = 2 * np.pi / w
    errs = []
    for n in (100, 200):
        res = dyn("beam", petsc={"ts_time_step": T / n, "ts_max_time": 1.5 * T, "ts_alpha_radius": 1.0},
                  elements=1, Fx=F, Fy=0.0, fe_rho=rho, output_every=1)
        rr = res.runs[0]
        t = rr.time
        u = rr.fe_d[:, 0, 0]
        exact = F / k * (1 - np.cos(w * t))
        errs.append(np.max(np.abs(u - exact)) / (2 * F / k))
        # phase error of the trapezoidal rule: ω³Δt²t/12 over the run
        assert errs[-1] <= 1.2 * w * (w * T / n) ** 2 * t[-1] / 12 + 1e-9
    assert errs[0] / errs[1] == pytest.approx(4.0, rel=0.05)


def _preloaded(scene, damping=0.0, **kw):
    """A preloaded problem (the static solution under Fx as its base) and its DynamicProblem."""
    p = resolve(scene, dict(dynamics=True, preload=True, **kw), where="argument")
    run = build_runs(p)[0]
    pb = CoupledProblem(run.layout, run.law, run.section, run.beam_form, run.qbar, run.qhat)
    solver = Solver(pb)
    solver.solve(load_path(p["Fx"], 0.0, 0.0, 1))
    mm = mass_model(run.layout, run.law.radius, 2500.0, run.section, 2500.0, 0.3)
    dp = DynamicProblem(pb, mm, damping, LoadHistory((p["Fx"], p["Fy"], 0.0), "ramp", 1e-3, True))
    return pb, solver, dp


def _vec(pb, x_logical):
    v = pb.create_vec()
    v.setArray(pb.to_storage(x_logical))
    return v


@pytest.mark.parametrize("scene", ["fig13", "fig9"])
def test_i2jacobian_against_finite_differences(scene):
    """J = K_T + (s_A + a s_V) M_aug is the derivative of I2Function along (δ, s_V δ, s_A δ);
    with zero shifts it is the static Jacobian."""
    pb, solver, dp = _preloaded(scene, damping=300.0)
    rng = np.random.default_rng(7)
    scale = 1e-6
    U = consistent_state(pb, scale * rng.standard_normal(pb.n) * free_dofs(pb))
    V, A = rng.standard_normal(pb.n), 1e3 * rng.standard_normal(pb.n)
    sV, sA = 2.0e5, 3.0e10
    d = consistent_state(pb, scale * rng.standard_normal(pb.n) * free_dofs(pb))
    d[pb.oZ :] = rng.standard_normal(pb.nZ)  # Z is an unknown of the stage too
    F = pb.create_vec()

    def f(u, v, a):
        Uv, Vv, Av = _vec(pb, u), _vec(pb, v), _vec(pb, a)
        dp.I2Function(None, 2e-4, Uv, Vv, Av, F)
        for x in (Uv, Vv, Av):
            x.destroy()
        return pb.to_logical(F.getArray().copy())

    eps = 1e-3
    fd = (f(U + eps * d, V + eps * sV * d, A + eps * sA * d) - f(U - eps * d, V - eps * sV * d, A - eps * sA * d)) / (
        2 * eps)
    Uv, Vv, Av = _vec(pb, U), _vec(pb, V), _vec(pb, A)
    dp.I2Jacobian(None, 2e-4, Uv, Vv, Av, sV, sA, dp.J, dp.J)
    Jd = pb.to_logical(dp.J * _vec(pb, d))
    assert np.linalg.norm(Jd - fd) <= 1e-6 * np.linalg.norm(fd)
    # zero shifts: the static Jacobian at the same state
    dp.I2Jacobian(None, 2e-4, Uv, Vv, Av, 0.0, 0.0, dp.J, dp.J)
    J0 = pb.to_logical(dp.J * _vec(pb, d))
    Js = pb.create_jacobian()
    pb.formJacobian(None, Uv, Js, Js)
    assert np.allclose(J0, pb.to_logical(Js * _vec(pb, d)), rtol=1e-13, atol=0)
    dp.destroy()
    solver.destroy()
    pb.destroy()


@pytest.mark.parametrize("scene", ["string", "full", "partial"])
def test_the_preload_starts_the_run_at_rest(scene):
    """-preload: the static solution under Fx is an equilibrium of the dynamic system (its Z
    force included): nothing moves but what the static residual (≤ 5e-11 Fx, the static
    solver's tolerance) can accelerate, v ≤ (5e-11 Fx/m) t."""
    res = dyn(scene, petsc={"ts_max_steps": 20}, preload=True, Fy=0.0, load_steps=1)
    rr = res.runs[0]
    p = res.parameters
    m = p["de_rho"] * 4 / 3 * np.pi * p["de_radius"] ** 3
    bound = 5e-11 * p["Fx"] / m * rr.time[-1]
    assert np.max(np.abs(rr.particles_v)) <= bound
    assert np.max(np.abs(rr.particles_q - rr.particles_q[0])) <= bound * rr.time[-1]


def test_full_overlap_qhat0_rhat0_moves_like_the_de_string():
    """q̂ = 0, r̂ = 0 (eqs. 108-113): the FE carries neither potential nor kinetic energy, so
    the coupled spheres follow the DE string alone."""
    kw = dict(preload=True, Fy=0.0, load_steps=1, pulse="u", pulse_amplitude=0.05, pulse_center=0.06,
              pulse_width=0.02, output_every=5)
    petsc = {"ts_max_steps": 60, "ts_time_step": 2e-6}
    full = dyn("fig10", petsc=petsc, rhat=0.0, **kw).runs[0]
    de = dyn("string", petsc=petsc, **kw).runs[0]
    dq = full.particles_q - full.particles_q[0] - (de.particles_q - de.particles_q[0])
    assert np.max(np.abs(dq)) <= 1e-9 * np.max(np.abs(de.particles_q - de.particles_q[0]))
    assert np.max(np.abs(de.particles_v)) > 0.01  # the packet moved


def test_dynamic_results_file(tmp_path):
    """/time, states, rates and energies (by model and region) of every stored time; the XDMF
    has one grid per stored time."""
    out = tmp_path / "p.h5"
    res = dyn("partial", petsc={"ts_max_steps": 12}, preload=True, Fy=0.0, load_steps=1, pulse="u",
              output_every=4, output=str(out), xdmf=True)
    rr = res.runs[0]
    with h5py.File(out) as h:
        T = h["time"].shape[0]
        assert T == 4 and np.allclose(h["time"][()], rr.time)
        assert h["particles/q"].shape == h["particles/v"].shape == (T, rr.Np, 3)
        assert h["fe/d"].shape == h["fe/v"].shape == (T, rr.Ne + 1, 3)
        assert h["energy/DE/kinetic_by_region"].shape == (T, 4)
        tot = h["energy/kinetic"][()]
        parts = h["energy/DE/kinetic"][()] + h["energy/FE/kinetic"][()]
        assert np.allclose(tot, parts, rtol=1e-14)
        assert np.allclose(h["energy/kinetic_by_region"][()].sum(axis=1), tot, rtol=1e-14)
        assert h["energy/kinetic"].attrs["units"] == "J"
        assert h.attrs["complete"]
    xml = (tmp_path / "p.xdmf").read_text()
    assert xml.count("<Time Value=") == 4


def test_bad_dynamics_input_names_the_parameter():
    """One line naming the parameter and its range (docs/guide/errors.md, bad input)."""
    cases = [(dict(dynamics=True, de_rho=-1.0), "de_rho"), (dict(dynamics=True, rhat=1.5), "rhat"),
             (dict(pulse="u"), "dynamics"), (dict(dynamics=True, pulse="u", pulse_center=5.0), "pulse_center"),
             (dict(dynamics=True, load_history="ramp"), "load_time"),
             (dict(dynamics=True, relax_tol=1e-6), "damping"), (dict(dynamics=True, fe_rho=0.0), "fe_rho")]
    for kw, name in cases:
        with pytest.raises(SceneError, match=name):
            resolve("partial", kw, where="argument")


def test_driver_refuses_an_explicit_step_above_the_stable_one():
    p = subprocess.run([sys.executable, "-m", "mpdem_petsc", "-scene", "string", "-dynamics", "-preload",
                        "-Fy", "0", "-load_steps", "1", "-ts_type", "basicsymplectic", "-ts_dt", "1e-5",
                        "-options_suppress_deprecated_warnings", "-quiet"],
                       capture_output=True, text=True, env=ENV, timeout=120)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "stable time step" in lines[0] and "ts_dt" in lines[0]


def test_explicit_stable_step_is_set_by_the_largest_frequency():
    """The power iteration's ω_max (with its 1 % margin) of the preloaded string (consistent
    moment law) lies within 2 % above the largest frequency of the infinite chain's
    transverse/rotation branch (the quartic of the issue; the axial 2√(k_n/m) is far below)."""
    from mpdem_petsc.model.chain import de_transverse_omega
    from mpdem_petsc.dynamic.explicit import ExplicitVerlet
    from mpdem_petsc.model.inertia import sphere_mass

    pb, solver, dp = _preloaded("string", contact_moment="consistent", particles=41)
    ex = ExplicitVerlet(dp)
    dt = ex.stable_dt(0.0)
    law = pb.law
    m, Ip = sphere_mass(law.radius, 2500.0)
    dn = float(np.median(pb.state.base_kin[0]))
    q = np.linspace(1e-3, np.pi, 4001) / (2 * law.radius)
    w_max = de_transverse_omega(law, m, Ip, dn, q)[1].max()
    assert 1.0 <= ex.omega_max / w_max <= 1.02
    assert dt == pytest.approx(2.0 / ex.omega_max, rel=1e-15)
    ex.stable_dt(1e5)  # mass-proportional damping: (2/ω)(√(1+ξ²) - ξ), ξ = a/(2ω)
    xi = 1e5 / (2 * ex.omega_max)
    assert ex.dt_stable == pytest.approx(2 / ex.omega_max * (np.sqrt(1 + xi * xi) - xi), rel=1e-12)
    ex.destroy()
    dp.destroy()
    solver.destroy()
    pb.destroy()


@pytest.mark.parametrize("scene", ["string", "partial"])
def test_explicit_velocity_verlet_agrees_with_the_implicit_integrator(scene):
    """The same packet integrated by velocity Verlet (at 0.9 of its stable step) and by
    generalized-α at a small step: the same velocities (both second order)."""
    kw = dict(particles=31, preload=True, Fy=0.0, load_steps=1, pulse="u", pulse_amplitude=0.05,
              pulse_width=0.02, output_every=100000)
    T = 6e-5
    ex = dyn(scene, petsc={"ts_type": "basicsymplectic", "ts_max_time": T}, **kw).runs[0]
    im = dyn(scene, petsc={"ts_time_step": ex.dt, "ts_max_time": T}, **kw).runs[0]
    assert ex.integrator == "basicsymplectic" and ex.dt == pytest.approx(0.9 * ex.dt_stable, rel=1e-12)
    assert ex.time[-1] == pytest.approx(im.time[-1], rel=1e-12)
    vi, ve = im.particles_v[-1], ex.particles_v[-1]
    assert np.max(np.abs(ve - vi)) <= 1e-3 * np.max(np.abs(vi))
    if scene == "partial":
        assert np.max(np.abs(ex.fe_v[-1] - im.fe_v[-1])) <= 1e-3 * np.max(np.abs(vi))


def test_excess_energy_is_the_second_order_remainder():
    """E(s₀ + εd) - E(s₀) - ∇E(s₀)·εd = ½ε² dᵀ∇²E d + O(ε³) for each contact part (the
    second differences of `energy_parts` give ∇²E)."""
    from mpdem_petsc.model.opening import OpeningHertzMindlin

    law = OpeningHertzMindlin.of(build_runs(resolve("string", dict(contact_moment="consistent")))[0].law)
    rng = np.random.default_rng(3)
    s0 = np.array([4e-4, 1e-5, 2e-4, -1e-4])[:, None] * (1 + 0.1 * rng.random((4, 5)))
    d = np.array([1e-6, 3e-6, 1e-5, 2e-5])[:, None] * rng.standard_normal((4, 5))
    for eps in (1.0, 0.5):
        ex = law.excess_parts(s0 + eps * d, s0)
        h = 1e-2 * eps  # ∇²E along d by central second differences
        second = (law.energy_parts(*(s0 + h * d)) - 2 * law.energy_parts(*s0) + law.energy_parts(*(s0 - h * d))) / h**2
        assert np.allclose(ex, 0.5 * eps**2 * second, rtol=2e-3 * eps, atol=1e-30)


def test_wave_energy_is_conserved_through_the_partial_overlap():
    """On a preload, T + (elastic energy above the preload's tangent plane) is the energy of the
    motion: conserved (ρ∞ = 1) while the preload's work moves ~10³ times more energy between
    the models; and shared by the regions as the packet enters the overlap."""
    res = dyn("partial", petsc={"ts_max_time": 1.6e-3}, particles=101, preload=True, Fy=0.0, load_steps=1,
              pulse="u", pulse_width=0.05, output_every=5)
    rr = res.runs[0]
    wave = rr.energy("kinetic") + rr.energy("potential_excess")
    assert np.max(np.abs(wave - wave[0])) <= 1e-5 * wave[0]
    assert np.max(np.abs(rr.energy("external_work"))) > 100 * wave[0]
    by_region = rr.energy("kinetic", by_region=True) + rr.energy("potential_excess", by_region=True)
    assert np.allclose(by_region.sum(axis=1), wave, rtol=1e-12)
    assert by_region[0, 0] == pytest.approx(wave[0], rel=1e-6)  # it starts in B^DE
    assert np.max(by_region[:, 3]) > 0.3 * wave[0]  # and reaches the pure continuum


def test_dynamic_figure(tmp_path):
    """The figure of a dynamic file: the x–t picture (spheres, then the FE nodes beyond them),
    its overlap zoom, the energies and the regions; `plot.static.figure` picks it."""
    pytest.importorskip("matplotlib")
    from mpdem_petsc.plot import command as plot_command
    from mpdem_petsc.plot import dynamic as plot_dynamics
    from mpdem_petsc.plot import static as plot

    out = tmp_path / "d.h5"
    dyn("partial", petsc={"ts_max_steps": 40}, preload=True, Fy=0.0, load_steps=1, pulse="u", pulse_center=0.05,
        output_every=2, output=str(out))
    r = plot_dynamics.read(out)
    x, f = plot_dynamics.line_field(r, 0)
    assert np.all(np.diff(x) > 0) and x[-1] == r["fe_x"][-1] and f.shape == (r["t"].size, x.size)
    fig = plot.figure(out)
    assert len(fig.axes) == 5  # x–t + colour bar, zoom, energies, regions
    png = plot_command.plot_file(out)
    assert os.path.getsize(png) > 10_000


def test_a_state_outside_the_validity_ends_the_run():
    """A stored state outside the models' validity (here |ω| > 0.5 rad) is bad input, named
    with its time step; the frames before it are kept."""
    from mpdem_petsc.errors import ValidityError

    # (the theta packet carries the transverse motion of its branch, issue 20 item 4: its
    # dq_y may cross its bound first)
    with pytest.raises(ValidityError, match=r"(\|omega\||\|dq_y\|/spacing) = .* time step \d+ at t = ") as err:
        dyn("string", particles=31, preload=True, Fy=0.0, load_steps=1, pulse="theta", pulse_amplitude=3e4,
            output_every=1)
    assert err.value.results.runs[0].frames


def test_a_failed_time_step_is_a_solver_failure(tmp_path):
    """A time step whose Newton fails (here: one iteration allowed) ends with exit 3, the TS
    and SNES reasons and the time step named; the initial frame goes to the partial file."""
    out = tmp_path / "f.h5"
    p = subprocess.run([sys.executable, "-m", "mpdem_petsc", "-scene", "string", "-dynamics", "-Fx", "0", "-Fy", "0",
                        "-pulse", "u", "-pulse_center", "0", "-quiet", "-snes_max_it", "1", "-snes_rtol", "1e-30",
                        "-snes_atol", "1e-30", "-output", str(out)], capture_output=True, text=True, env=ENV,
                       timeout=120)
    assert p.returncode == 3, p.stderr
    assert "DIVERGED_NONLINEAR_SOLVE" in p.stderr and "time step 1" in p.stderr
    with h5py.File(tmp_path / "f.partial.h5") as h:
        assert not h.attrs["complete"] and h["time"].shape == (1,)
    assert not out.exists()
