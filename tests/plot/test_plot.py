"""The figures (issue 10, item 20): what each panel shows, checked on the Figure objects.

Results files come from the CLI; the expected numbers come from the closed forms and the
report (docs/theory/verification.md, "The numbers of a run"), not from the plotter.
"""

import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

pytest.importorskip("matplotlib")
from mpdem_petsc.plot import command as plot_command
from mpdem_petsc.plot import static as plot

import paths  # noqa: E402 (tests/conftest.py puts tests/ on sys.path)

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
SCENES = ("fig4", "beam", "string", "fig8", "fig9", "fig12", "fig13")
# §2.2.4 cantilever (L = 20 cm, Fx = Fy = 1 kN), docs/theory/verification.md: exact loaded-end values
# and the tip-v error -cLh²/12 of the 2- and 5-element meshes
U_EXACT, V_EXACT = 1.839124e-04, 2.978469e-02
V_ERR = {2: -1.824e-03, 5: -2.918e-04}
# string of 21 spheres, Fx = 10 kN: particle 1 moves 20 δn = 9.0955 mm
QX_STRING = 9.0955e-03


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("plots")
    out = {}
    for s in SCENES:
        out[s] = str(d / f"{s}.h5")
        r = subprocess.run([sys.executable, "-m", "mpdem_petsc", "-scene", s, "-quiet", "-output", out[s]],
                           capture_output=True, text=True, env=ENV, timeout=120)
        assert r.returncode == 0, r.stderr
    return out


def lines(ax):
    return {ln.get_label(): ln for ln in ax.get_lines()}


def legend(ax):
    return [t.get_text() for t in ax.get_legend().get_texts()]


def test_partial_overlap_shows_the_loaded_particle_and_the_fe_node_where_it_is(files):
    fig = plot.figure(files["fig12"])
    axes = fig.get_axes()
    assert len(axes) == 5  # three profiles, two load paths, no force split
    with h5py.File(files["fig12"]) as h:
        xp, xn = h["particles/x"][()], h["fe/x"][()]
        q, d, load = h["particles/q"][()], h["fe/d"][()], h["steps/load"][()]
    assert xp[0] == 0.0 and xn[0] == pytest.approx(0.04)  # §2.4.4: the mesh starts at 4 cm
    for k, ax in enumerate(axes[3:5]):
        ls = lines(ax)
        assert set(ls) == {"particle 1 (x = 0 cm, loaded)", "particle 5 (x = 4 cm)", "FE node 1 (x = 4 cm)"}
        # (each path from the unloaded state: a zero row before the steps)
        np.testing.assert_allclose(ls["particle 1 (x = 0 cm, loaded)"].get_xdata()[1:], q[:, 0, k] * 1e3)
        np.testing.assert_allclose(ls["particle 5 (x = 4 cm)"].get_xdata()[1:], q[:, 4, k] * 1e3)
        np.testing.assert_allclose(ls["FE node 1 (x = 4 cm)"].get_xdata()[1:], d[:, 0, k] * 1e3)
        np.testing.assert_allclose(ls["FE node 1 (x = 4 cm)"].get_ydata()[1:], load[:, k] / 1e3)
    # the regions of the partial overlap are named on the profiles, in their order along x
    for ax in axes[:3]:
        assert [t.get_text() for t in ax.texts] == ["B$^{DE}$", "B̂", "B̃", "B̄"]
        assert [t.get_position()[0] for t in ax.texts] == pytest.approx([2.0, 6.0, 10.0, 16.0])
    assert "final state" in fig.get_suptitle()


def test_full_overlap_force_split_adds_up_to_the_applied_load(files):
    fig = plot.figure(files["fig9"])
    axes = fig.get_axes()
    assert len(axes) == 6
    split = axes[5]
    assert split.get_title() == "force split of particle 1 (eq. 122)"
    ls = lines(split)
    for c, F in (("x", "Fx"), ("y", "Fy")):
        de = ls[f"{c}: weighted DE (1-q̂)F_INT"].get_ydata()
        fe = ls[f"{c}: projected FE"].get_ydata()
        applied = ls[f"{c}: applied {F}"].get_ydata()
        np.testing.assert_allclose(de + fe, applied, rtol=1e-8, atol=1e-9 * np.abs(applied).max())
    # the report's fig. 9 remark: ≈ 6.3 kN + ≈ 3.6 kN axial on particle 1 (docs/theory/verification.md: 6.393 / 3.607)
    assert ls["x: weighted DE (1-q̂)F_INT"].get_ydata()[-1] == pytest.approx(6.393, abs=2e-3)
    # in a full overlap the first FE node sits under particle 1, at the load
    assert set(lines(axes[3])) == {"particle 1 (x = 0 cm, loaded)", "FE node 1 (x = 0 cm)"}


@pytest.mark.parametrize("scene", ["beam", "string", "fig8", "fig12"])
def test_no_force_split_where_it_means_nothing(files, scene):
    fig = plot.figure(files[scene])
    assert len(fig.get_axes()) == 5
    assert all("force split" not in a.get_title() for a in fig.get_axes())


def test_beam_figure_has_the_exact_cantilever(files):
    fig = plot.figure(files["beam"])
    axial, transverse = fig.get_axes()[3:5]
    ex_u = lines(axial)["exact rod, node 1"].get_xdata()
    ex_v = lines(transverse)["exact rod, node 1"].get_xdata()
    assert ex_u[-1] == pytest.approx(U_EXACT * 1e3, rel=1e-6)
    assert ex_v[-1] == pytest.approx(V_EXACT * 1e3, rel=1e-6)
    fe_v = lines(transverse)["FE node 1 (x = 0 cm, loaded)"].get_xdata()
    assert fe_v[-1] - ex_v[-1] == pytest.approx(V_ERR[5] * 1e3, rel=2e-3)
    # the profile of v: exact curve from the clamp (0) to the tip
    prof = lines(fig.get_axes()[1])["exact rod"]
    assert prof.get_ydata()[0] == pytest.approx(V_EXACT * 1e3, rel=1e-6) and abs(prof.get_ydata()[-1]) < 1e-12


def test_string_and_fig8_figures_have_the_exact_string(files):
    for scene in ("string", "fig8"):
        axial = plot.figure(files[scene]).get_axes()[3]
        ls = lines(axial)
        assert ls["exact string, particle 1"].get_xdata()[-1] == pytest.approx(QX_STRING * 1e3, rel=1e-4)
        assert ls["particle 1 (x = 0 cm, loaded)"].get_xdata()[-1] == pytest.approx(QX_STRING * 1e3, rel=1e-4)
    # fig. 8's rod alone, q̄-scaled: its closed form with (Fx/q̄u, Fy/q̄v) (docs/theory/verification.md: u1 = 9.1967 mm)
    ls = lines(plot.figure(files["fig8"]).get_axes()[3])
    assert ls["FE node 1 (x = 0 cm, loaded)"].get_xdata()[-1] == pytest.approx(9.1967, abs=1e-4)
    assert ls["exact rod, node 1"].get_xdata()[-1] == pytest.approx(9.1967, abs=1e-4)  # u is exact


def test_fig4_exact_curve_and_legend_ordered_by_elements(files):
    fig = plot.figure(files["fig4"])
    axial, transverse = fig.get_axes()
    want = ["2 elements", "5 elements", "10 elements", "20 elements", "exact (§2.2 cantilever)"]
    assert legend(axial) == want and legend(transverse) == want
    ls = lines(transverse)
    ex = ls["exact (§2.2 cantilever)"].get_xdata()
    assert ex[-1] == pytest.approx(V_EXACT * 1e3, rel=1e-6)
    for ne, err in V_ERR.items():
        assert ls[f"{ne} elements"].get_xdata()[-1] - ex[-1] == pytest.approx(err * 1e3, rel=2e-3)
    for ne in (2, 5, 10, 20):  # u is exact on every mesh
        assert lines(axial)[f"{ne} elements"].get_xdata()[-1] == pytest.approx(U_EXACT * 1e3, rel=1e-6)


def _truncate(src, dst, keep, error="solver failure: test"):
    """A copy of a results file that stops after ``keep`` recorded steps, marked incomplete."""
    with h5py.File(src) as a, h5py.File(dst, "w") as b:
        S = a["steps/load"].shape[0]
        for k, v in a.attrs.items():
            b.attrs[k] = v
        b.attrs["complete"] = False
        b.attrs["error"] = error

        def copy(name, obj):
            if isinstance(obj, h5py.Dataset):
                data = obj[()]
                stepped = name.split("/")[0] in ("steps", "contacts") or name in (
                    "particles/q", "particles/f_de", "particles/f_fe", "fe/d", "fe/v_mid")
                b[name] = data[:keep] if stepped and data.shape[:1] == (S,) else data
        a.visititems(copy)
    return dst


@pytest.mark.parametrize("keep", [3, 0])
def test_incomplete_file_is_titled_incomplete(files, tmp_path, keep):
    src = files["fig9"]
    with h5py.File(src) as h:
        S = h["steps/load"].shape[0]
    assert S == 8  # 4 axial + 4 transverse steps (the preset's load_steps = 4), no cut
    f = _truncate(src, str(tmp_path / "part.h5"), keep)
    fig = plot.figure(f)
    title = fig.get_suptitle()
    assert f"incomplete: {keep} of 8 steps" in title and "final state" not in title
    assert "solver failure: test" in title
    out = plot_command.plot_file(f, str(tmp_path / "part.png"))
    with open(out, "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_complete_file_counts_all_steps(files):
    with h5py.File(files["fig9"]) as h:
        p = plot.json.loads(h.attrs["parameters"])
        load = h["steps/load"][()]
    assert plot.steps_reached(load, plot.planned_targets(p)) == 8
    assert plot.steps_reached(load[:5], plot.planned_targets(p)) == 5
    # a cut sub-step (half a step) is recorded but is not a planned step
    half = 0.5 * (load[0] + load[1])
    assert plot.steps_reached(np.vstack([load[:1], half, load[1:2]]), plot.planned_targets(p)) == 2


def test_plot_main_writes_pngs(files, tmp_path):
    import shutil

    f = shutil.copy(files["string"], tmp_path / "s.h5")
    assert plot_command.main([str(f)]) == 0
    assert (tmp_path / "s.png").stat().st_size > 10_000



# ---------------------------------------------------------------------- issue 20, item 8
_FIGS = {}


def drawn(path):
    """The figure of ``path``, drawn once and shared by the item-8 tests (they only read it)."""
    if path not in _FIGS:
        _FIGS[path] = plot.figure(path)
        _FIGS[path].canvas.draw()
    return _FIGS[path]


def quadratic_v(xn, v, v_mid, x):
    """v of the mixed element at x, computed here independently of the project: on each
    element, the parabola through its three nodes (x₁, v₁), ((x₁+x₂)/2, v_mid), (x₂, v₂) in
    Lagrange form (report eq. 53 is this parabola)."""
    x = np.asarray(x, float)
    e = np.clip(np.searchsorted(xn, x, side="right") - 1, 0, len(xn) - 2)
    a, b = xn[e], xn[e + 1]
    m = 0.5 * (a + b)
    return (v[e] * (x - m) * (x - b) / ((a - m) * (a - b)) + v_mid[e] * (x - a) * (x - b) / ((m - a) * (m - b))
            + v[e + 1] * (x - a) * (x - m) / ((b - a) * (b - m)))


@pytest.mark.parametrize("scene", ["fig12", "fig13"])
def test_fe_v_is_drawn_quadratic_through_the_ghost_particles(files, scene):
    """Item 8: the FE v is quadratic in each element; drawn as straight lines between the
    corner nodes, the ghost particles (which carry the FE field at their position) look off
    the curve.  The curve drawn must be the parabola, and pass through every ghost."""
    fig = drawn(files[scene])
    ax = fig.get_axes()[1]  # q_y / v
    with h5py.File(files[scene]) as h:
        xp, q, role = h["particles/x"][()], h["particles/q"][-1], h["particles/role"][()]
        xn, d, vm = h["fe/x"][()], h["fe/d"][-1], h["fe/v_mid"][-1]
    gh = role == 2
    assert gh.sum() >= 2
    v_gh = quadratic_v(xn, d[:, 1], vm, xp[gh])
    np.testing.assert_allclose(q[gh, 1], v_gh, rtol=1e-12)  # the constraint itself (eq. 115)
    ls = lines(ax)
    fe = ls.get("FE field (shape functions)", ls.get("FE nodes"))  # (main: the corner polyline)
    x, y = np.asarray(fe.get_xdata(), float) / 100, np.asarray(fe.get_ydata(), float) / 1e3
    seen = np.interp(xp[gh], x, y)  # what the eye reads between the drawn points
    np.testing.assert_allclose(seen, v_gh, rtol=1e-12, atol=1e-15)
    # and the whole drawn curve is the parabola, from the first node to the last
    assert x[0] == pytest.approx(xn[0]) and x[-1] == pytest.approx(xn[-1])
    np.testing.assert_allclose(y, quadratic_v(xn, d[:, 1], vm, x), rtol=1e-12, atol=1e-15)
    # u and θ are linear (eq. 52): their drawn fields join the corner nodes
    for k in (0, 2):
        f = lines(fig.get_axes()[k])["FE field (shape functions)"]
        xx = np.asarray(f.get_xdata(), float) / 100
        np.testing.assert_allclose(np.asarray(f.get_ydata()) / 1e3, np.interp(xx, xn, d[:, k]), rtol=1e-12,
                                   atol=1e-15 * np.abs(d[:, k]).max())


@pytest.mark.parametrize("scene", ["fig4", "beam", "string", "fig8", "fig9", "fig12", "fig13"])
def test_every_load_path_starts_at_rest(files, scene):
    """Item 8: a load path starts at the unloaded state (0, 0), not at the first load step."""
    fig = drawn(files[scene])
    axes = fig.get_axes()[:2] if scene == "fig4" else fig.get_axes()[3:5]
    for ax in axes:
        assert ax.get_lines()
        for ln in ax.get_lines():
            assert (ln.get_xdata()[0], ln.get_ydata()[0]) == (0.0, 0.0), (ax.get_title(), ln.get_label())


@pytest.mark.parametrize("scene", ["fig12", "fig13"])
def test_region_names_are_not_hidden(files, scene):
    """Item 8: the names of B^DE, B̂, B̃, B̄ are not covered by a legend (fig13's B̄ was)."""
    fig = drawn(files[scene])
    for ax in fig.get_axes()[:3]:
        boxes = [t.get_window_extent() for t in ax.texts]
        assert len(boxes) == 4
        leg = ax.get_legend().get_window_extent()
        for b in boxes:
            assert not b.overlaps(leg), (ax.get_ylabel(), b, leg)
        for i in range(4):
            for j in range(i + 1, 4):
                assert not boxes[i].overlaps(boxes[j])


def _load(path, name):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


ROOT = str(paths.ROOT)


def test_wave_figure_is_drawn_from_its_data_and_marks_the_overlap():
    """Item 8: docs/img/wave_reflection.png is redrawn from bench/wave_data.json (no 5-minute
    run), and marks the overlap: λ equal to the overlap's length (n̂ + 1)h — B̂ of n̂ elements
    and the one element of B̃ (`mpdem_petsc.scene.wave`) — for every n̂ drawn."""
    import json

    from matplotlib.figure import Figure

    wave = _load(os.path.join(ROOT, "bench", "wave.py"), "bench_wave")
    draw = getattr(wave, "draw", None)
    assert draw is not None, "bench/wave.py cannot draw its figure from bench/wave_data.json"
    with open(os.path.join(ROOT, "bench", "wave_data.json")) as f:
        data = json.load(f)
    fig = draw(Figure(), data)
    for ax, pulse in zip(fig.get_axes(), ("u", "v")):
        vertical = sorted({ln.get_xdata()[0] for ln in ax.get_lines() if len(set(ln.get_xdata())) == 1
                           and len(ln.get_xdata()) == 2})
        assert vertical == [2, 3, 5]  # B̂ of 1, 2, 4 elements + B̃ of 1
        assert sum("overlap" in t.get_text() for t in ax.texts) == 3
        # the curves are the data: the sharp interface's reflected fraction at each λ/h
        sharp = next(ln for ln in ax.get_lines() if ln.get_label() == "sharp interface (no overlap)")
        want = [data[pulse][f"{lam:g}"]["sharp_lumped"]["reflected"] for lam in sharp.get_xdata()]
        np.testing.assert_allclose(sharp.get_ydata(), want, rtol=1e-15)
    assert "overlap" in fig.get_suptitle()


def test_qhat_sweep_names_its_scene():
    """Item 8: the q̂ sweep's figure says which scene, sizes and loads it shows; its force
    split adds up to the applied Fx (eq. 122) at every q̂."""
    sweep = _load(os.path.join(ROOT, "examples", "qhat_sweep.py"), "qhat_sweep")
    rows, p = sweep.sweep([0.0, 0.65])
    np.testing.assert_allclose(rows[:, 3] + rows[:, 4], p["Fx"], rtol=1e-8)
    title = sweep.figure(rows, p).get_suptitle()
    assert "fig9" in title and "full overlap" in title
    assert f"{p['particles']} spheres" in title and f"{p['elements']} elements" in title
    assert f"Fx = {p['Fx'] / 1e3:g} kN" in title


@pytest.mark.parametrize("scene", ["fig4", "fig8", "fig9", "fig13"])
def test_no_legend_hides_data(files, scene):
    """Item 8: no curve point or marker lies behind a legend (fig9's force-split legend covered
    the applied Fx)."""
    fig = drawn(files[scene])
    for ax in fig.get_axes():
        leg = ax.get_legend()
        if leg is None:
            continue
        box = leg.get_window_extent()
        for ln in ax.get_lines():
            xy = ax.transData.transform(np.column_stack([ln.get_xdata(), ln.get_ydata()]).astype(float))
            inside = (xy[:, 0] > box.x0) & (xy[:, 0] < box.x1) & (xy[:, 1] > box.y0) & (xy[:, 1] < box.y1)
            assert not inside.any(), (ax.get_ylabel(), ln.get_label())


# ---------------------------------------------------------------------- dynamic figures (item 8)
def _dynamic(tmp_path, scene, *args):
    out = str(tmp_path / f"{scene}.h5")
    r = subprocess.run([sys.executable, "-m", "mpdem_petsc", "-scene", scene, "-dynamics", "-preload", "-Fy", "0",
                        "-pulse", "u", "-quiet", "-output", out, *args], capture_output=True, text=True, env=ENV,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    return out


def _titles_apart(fig, gap=10.0):
    """No two panel titles closer than ``gap`` pixels (about one character): main's zoom title
    ended 1.6 px before the energies' title began, as if one title."""
    fig.canvas.draw()
    boxes = [(a.get_title(), a.title.get_window_extent().padded(gap / 2)) for a in fig.get_axes() if a.get_title()]
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            assert not boxes[i][1].overlaps(boxes[j][1]), (boxes[i][0], boxes[j][0])


def test_string_pulse_energies_have_no_offset_and_no_rod(tmp_path):
    """Item 8: on the string alone the energy of the motion is constant to round-off; an axis
    offset (main: "1e-11+1.159e-4") made that round-off look like a falling energy.  No axis
    carries an offset, the energy axes start at zero, and the x–t title names no rod."""
    f = _dynamic(tmp_path, "string", "-particles", "101")
    fig = plot.figure(f)
    fig.canvas.draw()
    for ax in fig.get_axes():  # a scale factor (1e-4) may stand above an axis, an added offset may not
        off = ax.yaxis.get_offset_text().get_text()
        assert "+" not in off and "-" not in off.lstrip("1e−-").replace("−", ""), (ax.get_title(), off)
    xt = fig.get_axes()[0]
    assert "rod" not in xt.get_title() and "string" in xt.get_title()
    for ax in [a for a in fig.get_axes() if a.get_ylabel() == "energy [J]"]:  # energies, by region
        assert ax.get_ylim()[0] <= 0.0
        E = max(np.max(ln.get_ydata()) for ln in ax.get_lines())
        assert ax.get_ylim()[1] >= E  # nothing cut at the top
    _titles_apart(fig)


def test_partial_pulse_titles_apart_and_overlap_named(tmp_path):
    """Item 8: the zoom's title ran into the energies' title; the zoom names the regions."""
    f = _dynamic(tmp_path, "partial", "-particles", "101", "-ts_max_steps", "200", "-pulse_center", "0.05")
    fig = plot.figure(f)
    _titles_apart(fig)
    zoom = next(a for a in fig.get_axes() if a.get_title() == "zoom on the overlap")
    assert [t.get_text() for t in zoom.texts] == ["B$^{DE}$", "B̂", "B̃", "B̄"]


def test_full_overlap_has_no_half_empty_zoom(tmp_path):
    """Item 8: in a full overlap the zoom spanned x < 0, where there is nothing (half empty);
    every x–t panel now lies within the string."""
    from mpdem_petsc.plot import dynamic as plot_dynamics

    f = _dynamic(tmp_path, "full", "-particles", "51", "-ts_max_steps", "60")
    r = plot_dynamics.read(f)
    fig = plot.figure(f)
    x, _ = plot_dynamics.line_field(r, 0)
    for ax in fig.get_axes():
        if ax.get_xlabel() == "x [cm]":
            lo, hi = ax.get_xlim()  # (the colour cells reach half a spacing beyond the end spheres)
            half = 50 * (x[1] - x[0])
            assert lo >= 100 * x[0] - half - 1e-9 and hi <= 100 * x[-1] + half + 1e-9, ax.get_title()


def test_wave_xt_marks_the_overlap(tmp_path):
    """Item 8: the wave scene's x–t picture marks the overlap: dashed lines at x_m (the mesh
    start), the B̂/B̃ and B̃/B̄ nodes, from the scene's own bounds."""
    import json

    f = str(tmp_path / "wave.h5")
    r = subprocess.run([sys.executable, "-m", "mpdem_petsc", "-scene", "wave", "-quiet", "-output", f,
                        "-wave_runs", "coupled", "-ts_max_steps", "40"], capture_output=True, text=True, env=ENV,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    with h5py.File(f) as h:
        p = json.loads(h.attrs["parameters"])
    fig = plot.figure(f)
    xt = fig.get_axes()[0]
    vertical = sorted(ln.get_xdata()[0] for ln in xt.get_lines() if len(set(ln.get_xdata())) == 1)
    assert vertical == pytest.approx([100 * p["mesh_start"], 100 * p["hat_end"], 100 * p["tilde_end"]])
