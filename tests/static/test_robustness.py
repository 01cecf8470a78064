"""Scene files, solver failure, interruption and the results file (issue 6)."""

import os
import signal
import subprocess
import sys
import time
import xml.dom.minidom

import h5py
import numpy as np
import pytest

from mpdem_petsc import solve
from mpdem_petsc.scene.files import SCENE_DIR, SCENE_NAMES, to_toml
from mpdem_petsc.errors import SceneError
from mpdem_petsc.scene.resolve import resolve

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")


def cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "mpdem_petsc", *args], capture_output=True, text=True,
                          env=ENV, timeout=120, **kw)


def test_every_preset_is_a_scene_file():
    for name in SCENE_NAMES:
        assert (SCENE_DIR / f"{name}.toml").is_file()
        p = resolve(name)
        assert p["scene"] == name


def test_print_scene_round_trips(tmp_path):
    p = cli("-scene", "fig13", "-qhat", "0,0.2,0.9", "-load_steps", "3", "-print_scene")
    assert p.returncode == 0, p.stderr
    f = tmp_path / "mine.toml"
    f.write_text(p.stdout)
    a = resolve(scene_file=f)
    b = resolve("fig13", dict(qhat=(0, 0.2, 0.9), load_steps=3))
    for k in a:
        if k not in ("scene", "scene_file", "parameter_sources"):  # (where each value came from)
            assert a[k] == b[k], k
    # and it solves to the same answer as the options did
    r1 = solve("fig13", qhat=(0, 0.2, 0.9), load_steps=1).runs[0].particles_q[-1]
    q = cli("-scene_file", str(f), "-load_steps", "1", "-quiet", "-output", str(tmp_path / "a.h5"))
    assert q.returncode == 0, q.stderr
    with h5py.File(tmp_path / "a.h5") as h:
        assert np.array_equal(h["particles/q"][-1], r1)


def test_user_scene_file_partial_keys_and_petsc_section(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('model = "string"\n[de]\nparticles = 7\n[petsc]\nsnes_linesearch_type = "basic"\n')
    p = cli("-scene_file", str(f), "-load_steps", "1", "-quiet", "-snes_view")
    assert p.returncode == 0, p.stderr
    assert "type: basic" in p.stdout  # the file's PETSc option reached the line search
    p = cli("-scene_file", str(f), "-load_steps", "1", "-quiet", "-snes_view", "-snes_linesearch_type", "bt")
    assert "type: bt" in p.stdout  # the command line wins


@pytest.mark.parametrize(
    "text, words",
    [
        ('model = "string"\n[de]\nparticles = 1\n', "[de] particles: particles = 1 is out of range"),
        ('model = "string"\n[de]\nparticlez = 4\n', "unknown key 'particlez'"),
        ('model = "rod"\n', "key 'model' = 'rod' is not allowed"),
        ('model = "full"\n[coupling]\nqhat = [0.1, 1.0, 0.0]\n', "qhat = 1.0 is out of range"),
        ('model = "beam"\n[fe]\nfe_E = -1.0\n', "fe_E = -1.0 is out of range"),
        ('model = "beam"\n[fe\n', "is not valid TOML"),
    ],
)
def test_scene_file_errors_name_file_key_and_range(tmp_path, text, words):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(SceneError) as e:
        resolve(scene_file=f)
    assert words in str(e.value)
    assert str(f) in str(e.value)
    p = cli("-scene_file", str(f))
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and words in p.stderr


def test_missing_scene_file():
    p = cli("-scene_file", "/nonexistent/x.toml")
    assert p.returncode == 2 and "does not exist" in p.stderr


def test_solver_failure_exit_3_keeps_completed_steps(tmp_path):
    out = tmp_path / "f.h5"
    # the closed-form first guess solves the Fx stage in 0 Newton iterations; the transverse
    # stage needs one, which -snes_max_it 0 refuses: every cut of step 2 fails
    p = cli("-scene", "string", "-load_steps", "1", "-quiet", "-snes_max_it", "0", "-output", str(out))
    assert p.returncode == 3, p.stderr
    assert "SNES reason DIVERGED_MAX_IT" in p.stderr and "load step 2" in p.stderr
    assert "Traceback" not in p.stderr
    assert not out.exists()  # a failed run writes its completed steps beside the name
    with h5py.File(tmp_path / "f.partial.h5") as h:
        assert not h.attrs["complete"]
        assert h["steps/load"].shape[0] == 1
        assert np.allclose(h["steps/load"][0], [1e4, 0, 0])


def test_xdmf_companion(tmp_path):
    out = tmp_path / "p.h5"
    p = cli("-scene", "fig12", "-load_steps", "1", "-quiet", "-output", str(out), "-xdmf")
    assert p.returncode == 0, p.stderr
    doc = xml.dom.minidom.parse(str(tmp_path / "p.xdmf"))
    grids = [g.getAttribute("Name") for g in doc.getElementsByTagName("Grid")]
    assert grids.count("particles") == 2 and grids.count("mesh") == 2
    with h5py.File(out) as h:
        for item in doc.getElementsByTagName("DataItem"):
            if item.getAttribute("Format") == "HDF":
                text = item.firstChild.nodeValue.strip()
                path = text.split(":", 1)[1]
                dims = tuple(int(d) for d in item.getAttribute("Dimensions").split())
                assert h[path].shape == dims


def _start_long_run(out):
    return subprocess.Popen(
        [sys.executable, "-m", "mpdem_petsc", "-scene", "string", "-particles", "200000",
         "-load_steps", "200", "-output", str(out)],
        stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=ENV,
    )


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_keeps_the_completed_steps_beside_the_file(tmp_path, sig):
    out = tmp_path / "run.h5"
    out.write_bytes(b"an existing file of the same name")
    proc = _start_long_run(out)
    lines = []
    t0 = time.time()
    while len(lines) < 3 and time.time() - t0 < 60:
        line = proc.stderr.readline()
        if line.startswith("[string] step"):
            lines.append(line)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert f"kept in '{tmp_path / 'run.partial.h5'}'" in err
    assert out.read_bytes() == b"an existing file of the same name"  # replaced only by a complete run
    with h5py.File(tmp_path / "run.partial.h5") as h:
        assert not h.attrs["complete"]
        S = h["steps/load"].shape[0]
        assert S >= 3
        assert h["particles/q"].shape[0] == S
    assert not [f for f in os.listdir(tmp_path) if f.endswith(".tmp")]


def test_hard_kill_never_damages_an_existing_file(tmp_path):
    out = tmp_path / "run.h5"
    out.write_bytes(b"an existing file of the same name")
    proc = _start_long_run(out)
    t0 = time.time()
    while time.time() - t0 < 60:
        if proc.stderr.readline().startswith("[string] step"):
            break
    proc.kill()
    proc.wait(timeout=30)
    assert out.read_bytes() == b"an existing file of the same name"


def test_progress_lines_and_quiet():
    p = cli("-scene", "string", "-load_steps", "2")
    assert p.returncode == 0
    lines = [ln for ln in p.stderr.splitlines() if ln.startswith("[string] step")]
    assert len(lines) == 4 and "SNES its" in lines[0] and "|R|=" in lines[0] and " ms" in lines[0]
    p = cli("-scene", "string", "-load_steps", "2", "-quiet")
    assert p.stderr == ""


def test_to_toml_is_valid_toml():
    import tomllib

    for name in SCENE_NAMES:
        data = tomllib.loads(to_toml(resolve(name)))
        assert data["model"] == resolve(name)["model"]


def test_coupled_load_that_needs_tension_is_named(tmp_path):
    """Full overlap of 3 spheres on one element with a stiff rod and q̂_u = 0.5: the least-
    squares projection hands the rod's force to the spheres with weights that would pull
    contact 2 open; the error names the contact and the step (exit 2, one line)."""
    out = tmp_path / "o.h5"
    p = cli("-scene", "full", "-particles", "3", "-elements", "1", "-de_E", "1e8", "-fe_E", "1e8", "-Fx", "1",
            "-Fy", "0", "-qhat", "0.5,0,0", "-qbar", "1", "-load_steps", "1", "-quiet", "-output", str(out))
    assert p.returncode == 2, p.stderr
    assert p.stderr.count("\n") == 1
    assert "contact 2 would open under Fx = 1 N (load step 1)" in p.stderr
    assert not os.listdir(tmp_path)  # refused before the first step: nothing written


@pytest.mark.parametrize("args, words", [
    (["-scene", "fig9", "-output", "/tmp"], "is a folder"),
    (["-scene", "fig9", "-output", "/nonexistent_dir/x.h5"], "does not exist"),
    (["-scene", "fig9", "-output", "/proc/x.h5"], "cannot create files"),
    (["-scene", "fig9", "-print_scene", "-output", "/nonexistent_dir/x.h5"], "does not exist"),
    (["-scene", "fig9", "-help", "-output", "/proc/x.h5"], "cannot create files"),
    (["-scene", "fig9", "-xdmf"], "give -output"),
    (["-scene", "fig4", "-elements", "7"], "does not apply to scene 'fig4'"),
])
def test_output_and_option_misuse_is_refused_before_the_run(args, words):
    p = cli(*args, "-quiet")
    assert p.returncode == 2 and words in p.stderr and p.stderr.count("\n") == 1, p.stderr
    assert not os.path.exists("/nonexistent_dir")


def test_readme_scene_file_example_and_layout_by_model(tmp_path):
    f = tmp_path / "ex.toml"
    f.write_text('model = "partial"\n[de]\nparticles = 21\n[coupling]\nqhat = [0.0, 0.0, 0.9]\n'
                 '[petsc]\nsnes_linesearch_type = "bt"\n')
    p = cli("-scene_file", str(f), "-load_steps", "1", "-quiet")
    assert p.returncode == 0, p.stderr
    # a copy of the fig8 preset under another name keeps fig8's results layout
    g = tmp_path / "my8.toml"
    g.write_text((SCENE_DIR / "fig8.toml").read_text())
    out = tmp_path / "my8.h5"
    assert cli("-scene_file", str(g), "-load_steps", "1", "-quiet", "-output", str(out)).returncode == 0
    with h5py.File(out) as h:
        assert "fe" in h and "particles" in h and sorted(h["runs"]) == ["de", "fe"]
    assert os.stat(out).st_mode & 0o044  # readable by group/others, like any results file


def test_other_snes_types_leaving_the_domain_are_solver_failures():
    p = cli("-scene", "fig9", "-load_steps", "1", "-quiet", "-snes_type", "nrichardson")
    # its axial step is restarted from the exact axial equilibrium; the transverse one fails
    assert p.returncode == 3 and "solver failure" in p.stderr and "SNES reason DIVERGED_" in p.stderr
