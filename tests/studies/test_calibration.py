"""Calibration of the continuum (issue 16): TAO fits of the rod alone to a target response.

Numbers asserted: recovery of known parameters from an FE-generated target (the misfit is zero
there and the parameters identifiable); the axial scaling of the fit to the string against its
closed form q̄_u = Fx·D/(EA·δn) (`model.exact.StringSolution`: both u fields are linear in x, so the u
misfit vanishes there); the hand-tuned misfit of fig8 recomputed independently.
"""

import os
import subprocess
import sys

import numpy as np
import pytest

from mpdem_petsc.studies import fitting as cb
from mpdem_petsc import solve
from mpdem_petsc.studies.calibration import calibrate, check_fit_input, fit_response
from mpdem_petsc.model.exact import StringSolution
from mpdem_petsc.model.fields import fe_field_at
from mpdem_petsc.errors import SceneError
from mpdem_petsc.scene.runs import law_of, section_of
from mpdem_petsc.scene.resolve import resolve

from paths import DOCS, ROOT, TESTS  # noqa: E402,F401 (tests/conftest.py puts tests/ on sys.path)

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")


def fe_target(p, fit, values):
    """The rod's answer with known ``values`` at 21 centroids over [0, 20 cm] (stage ends)."""
    kw = {k: p[k] for k in cb._FE_KEYS if k in p}
    kw.update(cb.scene_overrides(fit, values, p), quiet=True, output="")
    rr = solve("beam", **kw).runs[0]
    rows = cb.fitted_rows(rr.load, cb.path_targets(p, "stages"))
    x = np.linspace(p["mesh_start"], p["mesh_end"], 21)
    return x, fe_field_at(rr.layout.nodes, rr.fe_dofs[rows], x)


@pytest.mark.parametrize("fit, known, tao_type", [
    ("moduli", (0.9e10, 1.3e10, 2.0e9, 6.0e8), "brgn"),
    ("moduli", (0.9e10, 1.3e10, 2.0e9, 6.0e8), "blmvm"),
    ("qbar", (0.3, 2.0, 0.7), "brgn"),
])
def test_fit_recovers_known_parameters_from_an_fe_target(fit, known, tao_type):
    """An end moment makes every parameter identifiable: with Fy alone the rod's answer depends
    on (λ+2μ+κ), (μ+κ) and κ/DI only (exact.CantileverSolution), with M also on DI."""
    p = resolve("fig8", dict(M=200.0))
    x, q = fe_target(p, fit, np.array(known))
    lo, hi, w = check_fit_input(p, fit, None, None, "stages", "field", (1, 1, 1))
    cal = fit_response(p, x, q, fit=fit, bounds=(lo, hi), fit_steps="stages", fit_target="field", weights=w,
                       tao={"tao_type": tao_type})
    assert cal.converged and cal.tao.tao_type == tao_type
    assert np.max(np.abs(cal.values / np.array(known) - 1.0)) < 1e-6
    assert cal.residual < 1e-8 and not cal.insensitive and not cal.at_bound


def test_qbar_fit_to_the_string_matches_its_closed_form_axial_stiffness(tmp_path):
    p = resolve("fig8")
    cal = calibrate("fig8")
    assert cal.converged and cal.fit == "qbar"
    # u: both linear in x at the fitted loads, so q̄_u·EA = Fx·D/δn(Fx) exactly
    law, sec = law_of(p), section_of(p)
    dn = StringSolution(law, p["particles"], p["Fx"]).overlap
    assert cal.values[0] == pytest.approx(p["Fx"] * 2 * p["de_radius"] / (sec.EA * dn), rel=1e-9)
    assert cal.components["max_u"] < 1e-9
    # no end moment: q̄_θ scales θ rows whose right-hand side is zero; it is held, and said so
    assert cal.insensitive == ["qbar_theta"] and cal.values[2] == 1.0
    # the hand-tuned misfit, recomputed from the scene's own fig8 runs
    res = solve("fig8", quiet=True)
    de, fe = res.run("de"), res.run("fe")
    rows = [3, 7]  # the stage ends of 4 steps a stage
    rel = (fe_field_at(fe.layout.nodes, fe.fe_dofs[rows], de.layout.xp) - de.particles_q[rows])
    rel /= np.max(np.abs(de.particles_q[rows]), axis=(0, 1))
    rms = np.sqrt(np.mean(rel[..., :2] ** 2, axis=(0, 1)))
    assert cal.residual_hand == pytest.approx(float(np.hypot(*rms)), rel=1e-9)
    assert cal.residual < 0.2 * cal.residual_hand


def test_the_fitted_scene_file_runs_and_other_scenes_include_it(tmp_path):
    cal = calibrate("fig8", fit_steps="all", load_steps=2)
    path = tmp_path / "cal.toml"
    path.write_text(cal.to_toml())
    p = resolve(scene_file=path)
    assert p["model"] == "fig8" and p["qbar"] == pytest.approx(tuple(cal.values), rel=1e-15)
    assert p["load_steps"] == 2
    user = tmp_path / "partial.toml"
    user.write_text('model = "partial"\ninclude = "cal.toml"\n[coupling]\nqhat = [0.0, 0.0, 0.5]\n')
    q = resolve(scene_file=user)
    assert q["qbar"] == pytest.approx(tuple(cal.values), rel=1e-15)  # the material, from the include
    assert q["load_steps"] == 4 and q["particles"] == 11  # not its loads or geometry
    user.write_text('model = "partial"\ninclude = "cal.toml"\n[fe]\nqbar = [1.0, 2.0, 3.0]\n')
    assert resolve(scene_file=user)["qbar"] == (1.0, 2.0, 3.0)  # the file's own keys win
    user.write_text('model = "partial"\ninclude = "partial.toml"\n')
    with pytest.raises(SceneError, match="includes itself"):
        resolve(scene_file=user)


@pytest.mark.parametrize("kw, msg", [
    (dict(fit="stiffness"), "fit = 'stiffness' is not allowed; allowed: one of qbar, moduli"),
    (dict(fit_lower="1,1,1", fit_upper="2,0.5,2"), "fit_lower = 1 > fit_upper = 0.5 for qbar_v; allowed"),
    (dict(fit_lower="0,1,1"), r"fit_lower = 0 for qbar_u is out of range; allowed: \(0, 1e\+06\]"),
    (dict(fit_lower="1,1"), "fit_lower = '1,1' cannot be read; allowed: 3 comma-separated"),
    (dict(fit_weights=(0, 0, 0)), "fit_weights .* allowed: three numbers >= 0, not all 0"),
    (dict(fit_target="middle"), "fit_target = 'middle' is not allowed; allowed: one of field, tip"),
    (dict(fit="moduli", beam_form="symmetric"), "fit = moduli needs beam_form = seed"),
    (dict(tao={"tao_type": "newton_raphson"}), "option -calib_.*tao_type newton_raphson: unknown TAO type"),
])
def test_bad_calibration_input_is_one_line_naming_the_option(kw, msg):
    with pytest.raises(SceneError, match=msg) as err:
        calibrate("fig8", **kw)
    assert "\n" not in str(err.value)
    with pytest.raises(SceneError, match="model fig8"):
        calibrate("partial")


def test_cli_fits_and_refuses_bad_options(tmp_path):
    out = tmp_path / "q.toml"
    p = subprocess.run([sys.executable, "-m", "mpdem_petsc", "calibrate", "-load_steps", "1", "-fit_output", str(out)],
                       capture_output=True, text=True, env=ENV, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "TAO brgn CONVERGED" in p.stdout and out.is_file()
    assert resolve(scene_file=out)["qbar"][0] == pytest.approx(0.0778564, rel=1e-5)
    for args, msg in ((["-tao_type", "foo"], "option -tao_type foo: unknown TAO type 'foo'; allowed: "),
                      (["-fit", "bar"], "fit = 'bar' is not allowed; allowed: one of qbar, moduli"),
                      (["-fit_lower", "2,2,2", "-fit_upper", "1,3,3"], "fit_lower = 2 > fit_upper = 1 for qbar_u"),
                      (["-snes_monitor"], "unknown option -snes_monitor"),
                      (["-tao_max_itt", "3", "-load_steps", "1"], "-tao_max_itt: not read by TAO")):
        p = subprocess.run([sys.executable, "-m", "mpdem_petsc", "calibrate", *args], capture_output=True, text=True,
                           env=ENV, timeout=120)
        assert p.returncode == 2, (args, p.stderr)
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and msg in lines[0], (args, p.stderr)


def test_fe_field_at_points_is_the_elements_interpolation():
    """At the corner and middle nodes the dofs themselves; between them N^u, N^v of eqs. 52-53
    reproduce a field the element spans (u, θ linear, v quadratic per element) exactly."""
    nodes = np.array([0.0, 0.1, 0.25, 0.3])
    Ne = nodes.size - 1
    u = lambda x: 2.0 - 3.0 * x  # noqa: E731
    th = lambda x: 0.5 * x  # noqa: E731
    v = lambda x: 1.0 + x - 4.0 * x**2  # noqa: E731
    D = np.zeros(4 * Ne + 3)
    D[0::4], D[1::4], D[2::4] = u(nodes), v(nodes), th(nodes)
    D[3::4][:Ne] = v(0.5 * (nodes[:-1] + nodes[1:]))
    x = np.array([0.0, 0.03, 0.1, 0.175, 0.2, 0.3])
    F = fe_field_at(nodes, D, x)[0]
    assert F == pytest.approx(np.stack([u(x), v(x), th(x)], axis=-1), rel=1e-14, abs=1e-15)
    with pytest.raises(ValueError, match="outside the mesh"):
        fe_field_at(nodes, D, [0.31])


def test_a_tao_option_tao_never_read_is_a_warning_in_the_api():
    with pytest.warns(UserWarning, match="tao_max_itt"):
        cal = calibrate("fig8", load_steps=1, tao={"tao_max_itt": 3})
    assert cal.unused_options == ["tao_max_itt"] and cal.converged


@pytest.mark.parametrize("tao_type", ["brgn", "pounders", "blmvm"])
def test_every_tao_type_the_readme_names_fits_the_fig8_qbar(tao_type):
    """q̄_θ has no effect without an end moment: it is held, so not one of TAO's variables (a
    zero-width box of it stopped pounders, whose trust region must fit inside the bounds).
    Every type reaches the closed form q̄_u = Fx·D/(EA·δn) of the axial fit."""
    p = resolve("fig8")
    cal = calibrate("fig8", fit="qbar", tao={"tao_type": tao_type})
    assert cal.converged and cal.tao.tao_type == tao_type
    assert cal.tao.variables == 2 and cal.insensitive == ["qbar_theta"] and cal.values[2] == 1.0
    dn = StringSolution(law_of(p), p["particles"], p["Fx"]).overlap
    assert cal.values[0] == pytest.approx(p["Fx"] * 2 * p["de_radius"] / (section_of(p).EA * dn), rel=1e-6)


def test_cli_pounders_fits_the_qbar_with_its_own_options():
    for args in (["-tao_pounders_delta", "0.01"], ["-fit_upper", "10,10,10"]):
        p = subprocess.run([sys.executable, "-m", "mpdem_petsc", "calibrate", "-load_steps", "1", "-tao_type", "pounders",
                            *args], capture_output=True, text=True, env=ENV, timeout=120)
        assert p.returncode == 0, (args, p.stderr)
        assert "TAO pounders CONVERGED" in p.stdout, p.stdout


def test_a_pounders_trust_region_wider_than_the_box_names_the_option():
    """The user's box of q̄_u, [0.077, 0.078], is in TAO's variables p_ref/q̄ narrower than
    pounders's initial step 0.1: the message names -tao_pounders_delta and the width."""
    with pytest.raises(SceneError, match=r"tao_pounders_delta = 0.1 .* qbar_u .*allowed: tao_pounders_delta <= 0.0128"):
        calibrate("fig8", load_steps=1, fit_lower="0.077,1,1", fit_upper="0.078,10,10", tao={"tao_type": "pounders"})


def test_the_written_scene_file_names_itself_in_its_comments(tmp_path):
    p = subprocess.run([sys.executable, "-m", "mpdem_petsc", "calibrate", "-load_steps", "1", "-fe_kappa", "0",
                        "-fit_output", "k0.toml"], capture_output=True, text=True, env=ENV, timeout=120, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    text = (tmp_path / "k0.toml").read_text()
    assert "#   python -m mpdem_petsc -scene_file k0.toml\n" in text and '# include = "k0.toml"' in text
    assert "THIS" not in text
    cal = calibrate("fig8", load_steps=1)
    cal.write_toml(tmp_path / "api.toml")
    assert "-scene_file " + str(tmp_path / "api.toml") in (tmp_path / "api.toml").read_text()


def test_the_readme_quotes_the_fits_as_the_code_gives_them():
    """The hand-tuned q̄ below the fit by 1 − q̄_hand/q̄_fit, and the moduli fit's iterations
    (blmvm, deterministic given the FE solves), as docs/guide/calibration-truth.md states them."""
    text = open(DOCS / "guide" / "calibration-truth.md", encoding="utf-8").read()
    section = " ".join(text.split())
    cal = calibrate("fig8")
    below = 100 * (1 - cal.hand / cal.values)
    assert f"are {below[0]:.1f} % (q̄_u) and {below[1]:.1f} % (q̄_v) below the fit" in section
    assert f"q̄ = ({cal.values[0]:.4g}, {cal.values[1]:.4g}, 1)" in section
    mod = calibrate("fig8", fit="moduli", tao={"tao_type": "blmvm"})
    # the iteration count of a quasi-Newton fit moves by a few with the BLAS's summation order
    # (threads): the guide's count must be within 10 % (at least 3) of this run's
    import re

    quoted = re.search(r"moduli \(blmvm, (\d+) iterations\)", section)
    assert mod.converged and quoted is not None
    assert abs(int(quoted.group(1)) - mod.tao.iterations) <= max(3, 0.1 * mod.tao.iterations), \
        (quoted.group(1), mod.tao.iterations)
