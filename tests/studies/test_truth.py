"""The window layout and the coupled model against the all-particle truth (issue 16).

What is asserted, derived in docs/theory/truth.md:
  * the window scene is the report's partial overlap when W = 4, N_total = 21 (same answer);
  * statics: the window's contacts carry exactly the end loads, so the window's relative
    kinematics are the truth's: the error is one rigid shift of (q_x, q_y) and ±Δω;
  * the calibrated rod (q̄ fitted, κ = 0) carries the string's secant strains, and B̄ carries
    the whole load: the continuum's u, v equal the truth's spheres to round-off;
  * the axial window error is the response to the patch test's ghost forces ±(q̃ − ½)Fx,
    bounded by |q̃ − ½|/q̃ · s contact overlaps δn (zero for s = 2, where q̃ = ½);
  * the window error (relative to the truth's range over the window, and the shift in units
    of δn, docs/theory/truth.md §7) is the same when N_total grows with the same absolute shift: by
    hand on a constructed pair of states, and on two window scenes of 201 and 2001 spheres;
  * a rod calibrated at one load and run at another carries the wrong secant stiffness over
    the whole continuum: its axial shift is (N_total − 1 − W − s)(1 − (Fx/Fx0) δn0/δn) overlaps
    (±the interface's 4/7), docs/theory/truth.md §8; refitted at the run's load it is the interface's;
  * every error `python -m mpdem_petsc truth` prints says what it is relative to.
"""

import os
import subprocess
import sys

import numpy as np
import pytest

from mpdem_petsc.scene import geometry as layouts
from mpdem_petsc import solve
from mpdem_petsc.studies import truth as tr
from mpdem_petsc.studies.calibration import calibrate
from mpdem_petsc.model.exact import StringSolution
from mpdem_petsc.errors import SceneError
from mpdem_petsc.scene.runs import law_of, section_of
from mpdem_petsc.scene.resolve import resolve

from paths import DOCS, ROOT, TESTS  # noqa: E402,F401 (tests/conftest.py puts tests/ on sys.path)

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
    # solves' accuracy: ‖R‖ ≤ 5e-11‖F‖, answers to ~1e-10 relative, bench/REPORT.md part f)
    scale = np.abs(truth.q[:W]).max(axis=0)
    assert np.ptp(d[:, 0]) <= 1e-9 * scale[0] and np.ptp(d[:, 1]) <= 1e-9 * scale[1]
    assert np.abs(d[:-1, 2] + d[1:, 2]).max() <= 1e-9 * scale[2]
    c = tr.compare(p, truth)
    assert c.continuum["u"] < 1e-9 and c.continuum["v"] < 1e-9  # B̄ is exact
    dn = truth.q[:-1, 0] - truth.q[1:, 0]  # the truth's overlap δ at every contact
    rng = truth.q[:W].max(axis=0) - truth.q[:W].min(axis=0)  # the window's own range
    assert rng[0] == pytest.approx((W - 1) * dn[0], rel=1e-9)  # the string is uniform
    assert c.window["qx"] == pytest.approx(abs(d[0, 0]) / rng[0], rel=1e-9)
    assert c.window["qx_dn"] == pytest.approx(abs(d[0, 0]) / dn[0], rel=1e-9)
    # the axial error: response to the ghost forces ±(q̃ − ½)Fx across the B̃ element
    lay = layouts.window_of(p)
    q_t = ((spacings + 1) / 2) * (4 / 3) / (2 * spacings)  # sphere volume over rod volume in B̃
    qtilde = 1.0 - q_t
    from mpdem_petsc.scene.runs import build_runs

    assert build_runs(p)[0].layout.qtilde.max() == pytest.approx(qtilde, rel=1e-12)
    bound = abs(qtilde - 0.5) / qtilde * spacings  # in units of δn
    x_c = 0.5 * (ans.xp[:-1] + ans.xp[1:])
    tilde = (x_c > lay.regions.hat_end) & (x_c <= lay.regions.tilde_end)
    overlap = ans.q[:-1, 0] - ans.q[1:, 0]
    assert np.all(overlap[tilde] > 0) and np.all(overlap[tilde] <= 2 ** (2 / 3) * dn[0])  # premise of the bound
    if spacings == 2:
        assert c.window["qx_dn"] < 1e-9  # q̃ = ½: the uniform state is the answer
    else:
        assert 0.0 < c.window["qx_dn"] <= bound, (c.window["qx_dn"], bound)


def _string_state(N, dn, dy, w):
    """A uniform string of N spheres by hand: q_x = (N − i) δn, q_y = (N − i) Δy, ω alternating
    0, w, 0 … from the fixed sphere N (i = 1 … N)."""
    i = np.arange(1, N + 1)
    return np.column_stack([(N - i) * dn, (N - i) * dy, np.where((N - i) % 2 == 1, w, 0.0)])


@pytest.mark.parametrize("W", [2, 20])
def test_window_measure_is_the_same_when_the_far_field_grows(W):
    """A constructed pair (truth, window model) whose difference over the window is a known
    rigid shift (a, b) and an alternating ±c: the reported errors are the hand computation
    shift / the window's own range and shift / δn, at N_total = 201 and 2001 alike (issue 20,
    item 5: the old measure, shift / the truth's largest value, fell 10× for the same shift)."""
    dn, dy, w = 4.53e-4, 1.78e-5, -3.1e-3
    a, b, c = 1.15e-4, 8.3e-6, 7.6e-4
    got = []
    for N in (201, 2001):
        qt = _string_state(N, dn, dy, w)
        q = qt[:W + 4].copy()  # the window model's spheres: the window, then B̂ and B̃'s
        q[:W + 1, 0] += a
        q[:W + 1, 1] -= b
        q[:W + 1, 2] += c * (-1.0) ** np.arange(W + 1)
        e = tr.window_errors(q, qt, W)
        hand = dict(qx=a / ((W - 1) * dn), qy=b / ((W - 1) * dy), omega=c / abs(w), qx_dn=a / dn, qy_dn=b / dn)
        for k, v in hand.items():
            assert e[k] == pytest.approx(v, rel=1e-9), (N, k, e[k], v)
        assert e["displacement"] == pytest.approx(max(hand["qx"], hand["qy"]), rel=1e-9)
        assert (e["shift_qx"], e["shift_qy"], e["delta_n"]) == pytest.approx((a, b, dn), rel=1e-9)
        got.append(e)
    for k in ("qx", "qy", "omega", "qx_dn", "qy_dn"):
        assert got[0][k] == pytest.approx(got[1][k], rel=1e-9), k
    # a component the truth holds constant over the window has no range: undefined, not 0 or ∞
    qt = _string_state(201, dn, 0.0, w)
    e = tr.window_errors(qt[:W + 4] + [a, b, 0.0], qt, W)
    assert np.isnan(e["qy"]) and e["displacement"] == pytest.approx(a / ((W - 1) * dn), rel=1e-9)


def test_window_error_of_two_scenes_201_and_2001_spheres_is_the_same(calibrated):
    """The calibrated window (W = 20, q̂ = 0, s = 4, a coarse exact B̄) at N_total = 201 and 2001:
    the same absolute shift (the overlap sets it, docs/theory/truth.md §3), hence the same reported
    error, each equal to the shift over the truth's range over the window computed here."""
    W, out = 20, []
    for N in (201, 2001):
        p = resolve("window", dict(total_particles=N, window=W, continuum_elements=16, **calibrated))
        truth = tr.truth_of(p)
        c = tr.compare(p, truth)
        ans = tr.solve_scene("window", dict(total_particles=N, window=W, continuum_elements=16, **calibrated))
        d = np.abs(ans.q[:W, :2] - truth.q[:W, :2]).max(axis=0)
        rng = truth.q[:W, :2].max(axis=0) - truth.q[:W, :2].min(axis=0)
        assert (c.window["qx"], c.window["qy"]) == pytest.approx(tuple(d / rng), rel=1e-6)
        out.append((d, c.window))
    (d1, w1), (d2, w2) = out
    assert d1 == pytest.approx(d2, rel=1e-5)  # the same absolute shift …
    for k in ("qx", "qy", "qx_dn", "qy_dn", "displacement"):  # … reported the same
        assert w1[k] == pytest.approx(w2[k], rel=1e-5), (k, w1[k], w2[k])
    # the axial part within the patch test's bound (§5): 4/7 δn over the window's range (W − 1)δn
    assert 0.0 < w1["qx"] <= (4 / 7) / (W - 1)


def test_a_rod_calibrated_at_one_load_shifts_the_window_at_another(calibrated):
    """The κ = 0 rod fitted at fig8's Fx = Fy = 10 kN, run at 5 kN: the continuum's secant
    stiffness is that of 10 kN, K0 = Fx0 D/δn0, so the interface sphere's q_x is off by
    (N_total − 1 − W − s)(δn − (Fx/Fx0) δn0) (the rod's contacts in series from hat_end to the
    clamp, docs/theory/truth.md §8), up to the B̃ element's share (≤ s|δn − (Fx/Fx0) δn0|) and the
    interface's own ≤ 4/7 δn (§5).  Refitted at 5 kN, only the latter stays."""
    N, W, F = 201, 20, 5000.0
    kw = dict(total_particles=N, window=W, continuum_elements=16)
    p0 = resolve("window", dict(kw, **calibrated))
    t0 = tr.truth_of(p0)
    p = resolve("window", dict(kw, Fx=F, Fy=F, **calibrated))
    t = tr.truth_of(p)
    dn0, dn = t0.q[0, 0] - t0.q[1, 0], t.q[0, 0] - t.q[1, 0]
    r = (F / p0["Fx"]) * dn0 / dn  # the fitted secant stiffness over the one at F
    s = p["overlap_spacings"]
    predicted = (N - 1 - W - s) * (1.0 - r)  # in units of δn: the rod from hat_end to the clamp
    c = tr.compare(p, t)
    got = c.window["qx_dn"]
    assert predicted > 30 and abs(got - predicted) <= 4 / 7 + s * abs(1 - r), (got, predicted)
    assert c.window["qx"] == pytest.approx(c.window["qx_dn"] / (W - 1), rel=1e-9)  # the range is (W − 1)δn
    assert c.window["displacement"] > 1.0  # more than the window's whole range
    refit = calibrate("fig8", fe_kappa=0.0, Fx=F, Fy=F)
    c = tr.compare(resolve("window", dict(kw, Fx=F, Fy=F, qbar=tuple(refit.values), fe_kappa=0.0)), t)
    assert c.window["qx_dn"] <= 4 / 7 and c.continuum["u"] < 1e-9 and c.continuum["v"] < 1e-9


def test_the_truth_cli_says_what_each_error_is_relative_to(tmp_path):
    """Every printed error or shift names its reference (issue 20, item 7)."""
    p = subprocess.run([sys.executable, "-m", "mpdem_petsc", "truth", "-window", "20", "-total_particles", "201"],
                       capture_output=True, text=True, env=ENV, timeout=120, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    lines = [ln for ln in p.stdout.splitlines() if "error" in ln or "shift" in ln]
    assert len(lines) >= 2, p.stdout  # the window's and the continuum's
    for ln in lines:
        assert "relative to the truth's range over" in ln or "in units of the truth's contact overlap" in ln, ln



def _readme_section():
    text = open(DOCS / "guide" / "calibration-truth.md", encoding="utf-8").read()
    section = text
    return " ".join(section.split())  # wrapped lines joined


def test_the_readme_command_sequence_gives_the_calibrated_window_error_it_quotes(tmp_path):
    """calibrate with κ = 0 → scene file → window scene including it → `mpdem_petsc.studies.truth`:
    the printed error is `studies.truth.compare`'s on the same file, docs/guide/calibration-truth.md quotes it and calls the
    goal "window error ≤ 1 % at W = 20" met or missed as the number says (the hand-tuned rod's,
    by its bending, > 1: 100 %)."""
    run = lambda *a: subprocess.run([sys.executable, "-m", *a], capture_output=True, text=True, env=ENV,  # noqa: E731
                                    timeout=120, cwd=tmp_path)
    p = run("mpdem_petsc", "calibrate", "-fe_kappa", "0", "-fit_output", "k0.toml")
    assert p.returncode == 0, p.stderr
    (tmp_path / "window_k0.toml").write_text('model = "window"\ninclude = "k0.toml"\n')
    got = {}
    for name, args in (("calibrated", ["-scene_file", "window_k0.toml"]),
                       ("hand", ["-window", "20", "-total_particles", "201"])):
        p = run("mpdem_petsc", "truth", *args)
        assert p.returncode == 0, p.stderr
        got[name] = float(p.stdout.split("range over the window: displacement ")[1].split()[0])
    c = tr.compare(resolve(scene_file=tmp_path / "window_k0.toml"))
    assert c.params["fe_kappa"] == 0.0 and got["calibrated"] == pytest.approx(c.window["displacement"], rel=1e-3)
    assert got["calibrated"] < 1.0 < got["hand"]
    readme = _readme_section()
    assert f"window displacement error {got['calibrated']:.3e}" in readme
    assert f"hand-tuned rod: {got['hand']:.3e}" in readme
    verdict = "met" if got["calibrated"] <= 1e-2 else "missed"
    assert (f"\"window error ≤ 1 % at W = 20\" is **{verdict}** for the displacements "
            f"({100 * got['calibrated']:.2f} %, the commands above") in readme
    p = run("mpdem_petsc", "truth", "-model", "foo")
    assert p.returncode == 2 and "-model foo: not allowed; allowed: one of window, full" in p.stderr
