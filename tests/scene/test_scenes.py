"""Scene layouts as functions of N and R (§2.4.3, §2.4.4), and resolving without side effects.

Hand values: the report's partial overlap has N = 11 spheres of R = 0.5 cm (D = 1 cm, the
last at x_N = 10 cm) on a mesh over [4, 20] cm with B̂ = [4, 8] cm and B̃ = (8, 12] cm
(§2.4.4, figure 6); its full overlap has N = 21 spheres on [0, 20] cm (§2.4.3).
"""

import builtins
import os
import tempfile

import numpy as np
import pytest

from mpdem_petsc.scene import geometry as layouts
from mpdem_petsc.model.regions import GHOST, Layout
from mpdem_petsc.scene.files import SCENE_NAMES
from mpdem_petsc.errors import SceneError
from mpdem_petsc.scene.resolve import resolve


def test_partial_layout_is_the_reports_for_11_spheres():
    r = layouts.partial(11, 0.005)
    assert (r.mesh_start, r.hat_end, r.tilde_end, r.mesh_end) == pytest.approx((0.04, 0.08, 0.12, 0.20), rel=1e-14)
    # 4 elements of 4 cm: B̂ and B̃ end on nodes; spheres 10 and 11 (9, 10 cm) are B̃'s ghosts
    nodes = layouts.mesh(r.mesh_start, r.mesh_end, 4)
    assert nodes == pytest.approx([0.04, 0.08, 0.12, 0.16, 0.20], rel=1e-14)
    lay = Layout(xp=layouts.string(11, 0.005), radius=0.005, nodes=nodes, hat_end=r.hat_end, tilde_end=r.tilde_end)
    assert list(np.flatnonzero(lay.particle_role == GHOST) + 1) == [10, 11]


def test_partial_layout_moves_with_the_strings_end():
    # N = 21, R = 1 cm: D = 2 cm, x_N = 40 cm → mesh [28, 60], B̂ [28, 36], B̃ (36, 44] cm
    r = layouts.partial(21, 0.01)
    assert (r.mesh_start, r.hat_end, r.tilde_end, r.mesh_end) == pytest.approx((0.28, 0.36, 0.44, 0.60), rel=1e-14)
    assert r.as_params() == dict(mesh_start=r.mesh_start, hat_end=r.hat_end, tilde_end=r.tilde_end,
                                 mesh_end=r.mesh_end)


def test_full_layout_puts_the_last_sphere_on_the_clamp():
    assert layouts.full(21, 0.005).mesh_end == pytest.approx(0.20, rel=1e-14)
    r = layouts.full(5, 0.5, mesh_start=1.0)  # 5 spheres 1 m apart: x = 0 … 4 m
    assert (r.mesh_start, r.mesh_end, r.hat_end, r.tilde_end) == (1.0, 4.0, None, None)
    assert r.as_params() == dict(mesh_start=1.0, mesh_end=4.0)
    assert layouts.string(5, 0.5)[-1] == r.mesh_end


def test_string_and_mesh_geometry():
    assert list(layouts.string(4, 0.25)) == [0.0, 0.5, 1.0, 1.5]
    assert layouts.mesh(0.0, 0.2, 5) == pytest.approx([0.0, 0.04, 0.08, 0.12, 0.16, 0.2], abs=1e-16)


def test_presets_are_the_layout_formulas_at_their_own_size():
    """The preset files' bounds are `full` / `partial` at their N and R (so the automatic
    layout leaves a preset as it is)."""
    for name in SCENE_NAMES:
        p = resolve(name)
        if p["model"] == "full":
            assert p["mesh_end"] == pytest.approx(layouts.full(p["particles"], p["de_radius"]).mesh_end, rel=1e-14)
        if p["model"] == "partial":
            want = layouts.partial(p["particles"], p["de_radius"]).as_params()
            assert {k: p[k] for k in want} == pytest.approx(want, rel=1e-14), name


@pytest.mark.parametrize("name, given, changed", [
    ("full", {"particles": 11}, {"mesh_end": 0.10}),                 # (11 - 1) · 1 cm
    ("full", {"de_radius": 0.01}, {"mesh_end": 0.40}),               # (21 - 1) · 2 cm
    ("full", {"mesh_start": 0.05}, {"mesh_start": 0.05, "mesh_end": 0.20}),
    ("full", {"particles": 11, "mesh_end": 0.3}, {"mesh_end": 0.3}),  # a given bound stands
    ("partial", {"particles": 21}, {"mesh_start": 0.14, "hat_end": 0.18, "tilde_end": 0.22, "mesh_end": 0.30}),
    ("partial", {"particles": 21, "hat_end": 0.1}, {"hat_end": 0.1}),  # any given bound: the file's stand
    ("fig12", {"de_radius": 0.01}, {"mesh_start": 0.08, "hat_end": 0.16, "tilde_end": 0.24, "mesh_end": 0.40}),
    ("fig9", {"load_steps": 2}, {}),                                  # no size given: nothing moves
])
def test_automatic_layout_rules(name, given, changed):
    base, p = resolve(name), resolve(name, given)
    for k in ("mesh_start", "mesh_end", "hat_end", "tilde_end"):
        if k in base:
            assert p[k] == pytest.approx(changed.get(k, base[k]), rel=1e-14), k


def _listing(root):
    """Every file and folder under ``root`` (hidden ones included)."""
    return sorted(os.path.relpath(os.path.join(d, n), root) for d, ds, fs in os.walk(root) for n in ds + fs)


def test_resolving_creates_no_file(tmp_path, monkeypatch):
    """Every preset, a user scene file and a scene with an output in a folder resolve without
    creating anything: the file-creating calls fail if called, and the folders' listings
    (the output's folder and the working folder) are the same after."""
    out, cwd = tmp_path / "out", tmp_path / "cwd"
    out.mkdir(), cwd.mkdir()
    f = cwd / "mine.toml"
    f.write_text('model = "partial"\n[de]\nparticles = 21\n')
    monkeypatch.chdir(cwd)
    before = _listing(str(tmp_path))
    real_open = builtins.open

    def refuse(*a, **k):
        raise AssertionError(f"resolve created a file: {a!r}")

    def read_only_open(file, mode="r", *a, **k):
        if any(c in mode for c in "wax+"):
            refuse(file, mode)
        return real_open(file, mode, *a, **k)

    for mod, attr in ((tempfile, "mkstemp"), (tempfile, "mkdtemp"), (tempfile, "NamedTemporaryFile"),
                      (os, "open"), (os, "mkdir"), (os, "makedirs")):
        monkeypatch.setattr(mod, attr, refuse)
    monkeypatch.setattr(builtins, "open", read_only_open)
    for name in SCENE_NAMES:
        resolve(name)
        resolve(name, {"output": str(out / f"{name}.h5")})
        resolve(name, {"output": f"{name}.h5"})  # in the working folder
    resolve(scene_file=f, overrides={"output": str(out / "mine.h5")})
    # resolving no longer looks at the output folder at all: a missing one is the run's business
    resolve("fig9", {"output": str(tmp_path / "missing" / "x.h5")})
    monkeypatch.undo()
    assert _listing(str(tmp_path)) == before


@pytest.mark.parametrize("output, message", [
    ("/nonexistent_dir/x.h5", "output = '/nonexistent_dir/x.h5': folder '/nonexistent_dir' does not exist; "
                              "allowed: a file path in an existing, writable folder"),
    ("/proc/x.h5", "output = '/proc/x.h5': cannot create files in folder '/proc'"),
    ("/tmp", "output = '/tmp' is a folder; allowed: a file path in an existing, writable folder"),
])
def test_api_refuses_an_unusable_output_before_the_set_up(output, message, monkeypatch):
    """The check that left `resolve` runs in `Simulation` (and so `solve`), before any model
    is built, with the driver's message (docs/guide/errors.md, "Bad input")."""
    import mpdem_petsc.simulation as sim

    def no_set_up(p):
        raise AssertionError("set-up reached")

    monkeypatch.setattr(sim, "build_runs", no_set_up)
    p = resolve("string", {"output": output, "load_steps": 1})
    with pytest.raises(SceneError) as exc:
        sim.Simulation(p)
    assert str(exc.value).startswith(message)
    with pytest.raises(SceneError) as exc:
        sim.solve("string", output=output, load_steps=1)
    assert str(exc.value).startswith(message)
    assert not os.path.exists("/nonexistent_dir")


def test_driver_refuses_a_missing_output_folder_with_the_readme_line(tmp_path):
    """docs/guide/errors.md, "Bad input": the driver's one line, exit 2, nothing created."""
    import subprocess
    import sys

    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    p = subprocess.run([sys.executable, "-m", "mpdem_petsc", "-scene", "fig9", "-output", "/nonexistent_dir/x.h5"],
                       capture_output=True, text=True, env=env, timeout=120, cwd=tmp_path)
    assert p.returncode == 2
    assert p.stderr == ("mpdem_petsc: error: output = '/nonexistent_dir/x.h5': folder '/nonexistent_dir' does "
                        "not exist; allowed: a file path in an existing, writable folder\n")
    assert not os.listdir(tmp_path) and not os.path.exists("/nonexistent_dir")
