"""The window layout and the coupled model against the all-particle truth (issue 16).

What is asserted, derived in docs/TRUTH.md:
  * the window scene is the report's partial overlap when W = 4, N_total = 21 (same answer);
  * statics: the window's contacts carry exactly the end loads, so the window's relative
    kinematics are the truth's: the error is one rigid shift of (q_x, q_y) and ±Δω;
  * the calibrated rod (q̄ fitted, κ = 0) carries the string's secant strains, and B̄ carries
    the whole load: the continuum's u, v equal the truth's spheres to round-off;
  * the axial window error is the response to the patch test's ghost forces ±(q̃ − ½)Fx,
    bounded by |q̃ − ½|/q̃ · s/(N_total − 1) (zero for s = 2, where q̃ = ½).
"""

import os
import subprocess
import sys

import numpy as np
import pytest

from mpdem_petsc import layouts, solve
from mpdem_petsc import truth as tr
from mpdem_petsc.calibrate import calibrate
from mpdem_petsc.exact import StringSolution
from mpdem_petsc.scenes import SceneError, law_of, resolve, section_of

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")


def test_window_layout_of_4_spheres_is_the_reports_partial_overlap():
    w = layouts.window(4, 21, 0.005, spacings=4, overlap_elements=1, continuum_elements=2)
    assert w.particles == 11
    r = w.regions
    assert (r.mesh_start, r.hat_end, r.tilde_end, r.mesh_end) == pytest.approx((0.04, 0.08, 0.12, 0.20), rel=1e-14)
    assert w.nodes == pytest.approx([0.04, 0.08, 0.12, 0.16, 0.20], rel=1e-14)
    a = solve("fig12", quiet=True).runs[0]
    b = solve("window", window=4, total_particles=21, continuum_elements=2, qbar=(0.0195, 0.8, 0.85),
              quiet=True).runs[0]
    assert np.array_equal(a.particles_q, b.particles_q) and np.array_equal(a.fe_dofs, b.fe_dofs)
    # W = 20 of 201 spheres, 2 spacings an element: N = 20 + 2 + 1 + 1, B̄ = [24, 200] cm in 11 elements
    w = layouts.window(20, 201, 0.005, spacings=2, overlap_elements=1, continuum_elements=11)
    assert w.particles == 24 and w.nodes[:3] == pytest.approx([0.20, 0.22, 0.24])
    assert np.diff(w.nodes)[2:] == pytest.approx(np.full(11, 0.16)) and w.nodes[-1] == pytest.approx(2.0)


def test_window_bad_input_names_the_parameter_and_range():
    with pytest.raises(SceneError, match=r"total_particles = 29 leaves no continuum .* allowed: total_particles >= 30"):
        resolve("window", dict(total_particles=29))
    with pytest.raises(SceneError, match=r"window = 0 is out of range; allowed: an integer in \[1, 1e\+08\]"):
        resolve("window", dict(window=0))
    with pytest.raises(SceneError, match=r"overlap_spacings = 1 is out of range; allowed: an integer in \[2"):
        resolve("window", dict(overlap_spacings=1))
    p = subprocess.run([sys.executable, "-m", "mpdem_petsc", "-scene", "window", "-window", "300"],
                       capture_output=True, text=True, env=ENV, timeout=60)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
    assert "total_particles = 201 leaves no continuum after window = 300" in p.stderr


@pytest.fixture(scope="module")
def calibrated():
    """q̄ fitted to the fig8 string with κ = 0 (no bending: the seed string carries none)."""
    cal = calibrate("fig8", fe_kappa=0.0)
    p = resolve("fig8")
    s = StringSolution(law_of(p), p["particles"], p["Fx"], p["Fy"])
    D = 2 * p["de_radius"]
    # the fit reproduces the string's secant strains: q̄_u EA = Fx D/δn, q̄_v GA = Fy D/Δq_y
    sec0 = section_of({**p, "fe_kappa": 0.0})
    assert cal.values[0] == pytest.approx(p["Fx"] * D / (sec0.EA * s.overlap), rel=1e-9)
    assert cal.values[1] == pytest.approx(p["Fy"] * D / (sec0.GA * (s.qy()[0] / (p["particles"] - 1))), rel=1e-9)
    return dict(qbar=tuple(cal.values), fe_kappa=0.0)


@pytest.mark.parametrize("spacings", [4, 2])
def test_truth_comparison_201_spheres_window_20(calibrated, spacings):
    N, W = 201, 20
    p = resolve("window", dict(total_particles=N, window=W, overlap_spacings=spacings,
                               continuum_elements=(N - 1 - W - 2 * spacings) // spacings, **calibrated))
    truth = tr.truth_of(p)
    ans = tr.solve_scene("window", {k: p[k] for k in ("total_particles", "window", "overlap_spacings",
                                                      "continuum_elements", "qbar", "fe_kappa")})
    d = ans.q[:W + 1] - truth.q[:W + 1]
    # statics: one rigid shift of (qx, qy) over the window, ω's error alternating in sign (to the
    # solves' accuracy: ‖R‖ ≤ 5e-11‖F‖, answers to ~1e-10 relative, README "Accuracy at scale")
    scale = np.abs(truth.q[:W]).max(axis=0)
    assert np.ptp(d[:, 0]) <= 1e-9 * scale[0] and np.ptp(d[:, 1]) <= 1e-9 * scale[1]
    assert np.abs(d[:-1, 2] + d[1:, 2]).max() <= 1e-9 * scale[2]
    c = tr.compare(p, truth)
    assert c.continuum["u"] < 1e-9 and c.continuum["v"] < 1e-9  # B̄ is exact
    assert c.window["qx"] == pytest.approx(abs(d[0, 0]) / scale[0], rel=1e-12)
    # the axial error: response to the ghost forces ±(q̃ − ½)Fx across the B̃ element
    lay = layouts.window_of(p)
    q_t = ((spacings + 1) / 2) * (4 / 3) / (2 * spacings)  # sphere volume over rod volume in B̃
    qtilde = 1.0 - q_t
    from mpdem_petsc.scenes import build_runs

    assert build_runs(p)[0].layout.qtilde.max() == pytest.approx(qtilde, rel=1e-12)
    bound = abs(qtilde - 0.5) / qtilde * spacings / (N - 1)
    dn = truth.q[:-1, 0] - truth.q[1:, 0]  # the truth's overlap δ at every contact
    x_c = 0.5 * (ans.xp[:-1] + ans.xp[1:])
    tilde = (x_c > lay.regions.hat_end) & (x_c <= lay.regions.tilde_end)
    overlap = ans.q[:-1, 0] - ans.q[1:, 0]
    assert np.all(overlap[tilde] > 0) and np.all(overlap[tilde] <= 2 ** (2 / 3) * dn[0])  # premise of the bound
    if spacings == 2:
        assert c.window["qx"] < 1e-9  # q̃ = ½: the uniform state is the answer
    else:
        assert 0.0 < c.window["qx"] <= bound, (c.window["qx"], bound)


def _readme_section():
    text = open(os.path.join(os.path.dirname(__file__), "..", "README.md"), encoding="utf-8").read()
    section = text.split("## Calibration and truth comparison", 1)[1].split("\n## ", 1)[0]
    return " ".join(section.split())  # wrapped lines joined


def test_the_readme_command_sequence_gives_the_calibrated_window_error_it_quotes(tmp_path):
    """calibrate with κ = 0 → scene file → window scene including it → `mpdem_petsc.truth`:
    the printed error is `truth.compare`'s on the same file, the README quotes it, and it is
    the goal's < 1 % (the hand-tuned rod's, by its bending, > 1: 100 %)."""
    run = lambda *a: subprocess.run([sys.executable, "-m", *a], capture_output=True, text=True, env=ENV,  # noqa: E731
                                    timeout=120, cwd=tmp_path)
    p = run("mpdem_petsc.calibrate", "-fe_kappa", "0", "-fit_output", "k0.toml")
    assert p.returncode == 0, p.stderr
    (tmp_path / "window_k0.toml").write_text('model = "window"\ninclude = "k0.toml"\n')
    got = {}
    for name, args in (("calibrated", ["-scene_file", "window_k0.toml"]),
                       ("hand", ["-window", "20", "-total_particles", "201"])):
        p = run("mpdem_petsc.truth", *args)
        assert p.returncode == 0, p.stderr
        got[name] = float(p.stdout.split("error: displacement ")[1].split()[0])
    c = tr.compare(resolve(scene_file=tmp_path / "window_k0.toml"))
    assert c.params["fe_kappa"] == 0.0 and got["calibrated"] == pytest.approx(c.window["displacement"], rel=1e-3)
    assert got["calibrated"] < 1e-2 < 1.0 < got["hand"]
    readme = _readme_section()
    assert f"window displacement error {got['calibrated']:.3e}" in readme
    assert f"hand-tuned rod: {got['hand']:.3e}" in readme
    assert f"({100 * got['calibrated']:.2f} %, the commands above)" in readme
    p = run("mpdem_petsc.truth", "-model", "foo")
    assert p.returncode == 2 and "-model foo: not allowed; allowed: one of window, full" in p.stderr
