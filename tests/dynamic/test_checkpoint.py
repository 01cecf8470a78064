"""Checkpoints and restart of a dynamic run (issue 23, `dynamic.checkpoint`, `io.checkpoint`).

The independent check is the uninterrupted run: a run of 2T stopped at T (by -ts_max_time /
-ts_max_steps, by SIGTERM, by kill -9 after a checkpoint) and restarted to 2T must give its
frames, energies and iteration counts bit for bit on one process, for the implicit and the
explicit integrator, with damping, and with contacts that open; on 2 ranks to 1e-12."""

import os
import shutil
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from mpdem_petsc.errors import SceneError
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import Simulation

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")

OPENING = dict(particles=31, preload=True, Fx=10.0, Fy=0.0, load_steps=1, pulse="u", pulse_amplitude=-0.5,
               contact_moment="consistent")
#: (id, scene, parameters, PETSc options): small scenes, tens of steps
CASES = [
    ("implicit", "string", dict(particles=41, preload=True, Fy=0.0, load_steps=1, pulse="u"), {}),
    ("implicit-damped-coupled", "partial", dict(particles=101, preload=True, Fy=0.0, load_steps=1,
                                                pulse="u", damping=500.0), {}),
    ("explicit-damped-coupled", "partial", dict(particles=101, preload=True, Fy=0.0, load_steps=1,
                                                pulse="u", damping=500.0), {"ts_type": "basicsymplectic"}),
    # a tension packet on a chain preloaded by 10 N: about half its contacts open, and close (DY-3)
    ("implicit-opening", "string", OPENING, {}),
    ("explicit-opening", "string", OPENING, {"ts_type": "basicsymplectic"}),
]
FIELDS = ("time", "particles_q", "particles_v", "fe_d", "fe_v", "fe_v_mid", "iterations", "balance")


def _solve(sim):
    try:
        res = sim.solve(write=True)
    finally:
        sim.destroy()
    assert res.error is None, res.error
    return res.runs[0]


def _datasets(path) -> dict:
    """Every dataset of a results file (name → array)."""
    out = {}
    with h5py.File(path) as h:
        h.visititems(lambda n, o: out.__setitem__(n, o[()]) if isinstance(o, h5py.Dataset) else None)
    return out


def _same_files(a, b, rtol=0.0):
    """Every dataset of results file ``a`` in ``b``, of the same shape, equal (bit for bit when
    ``rtol`` is 0): frames, energies by model and region, times, iteration counts, all."""
    x, y = _datasets(a), _datasets(b)
    assert sorted(x) == sorted(y)
    assert len(x) > 20  # (a results file of a dynamic run: time, particles, fe, energy/..., steps_dynamic)
    for k in x:
        assert x[k].shape == y[k].shape, k
        if rtol == 0.0 or x[k].dtype.kind not in "fc":
            assert np.array_equal(x[k], y[k], equal_nan=x[k].dtype.kind in "fc"), k
        else:
            assert np.max(np.abs(x[k] - y[k]), initial=0.0) <= rtol * max(np.max(np.abs(x[k]), initial=0.0), 1e-300), k


def _run(scene, kw, petsc, **more):
    p = resolve(scene, dict(dynamics=True, quiet=True, **kw, **more), where="argument")
    return _solve(Simulation(p, petsc=petsc))


def _identical(a, b):
    for name in FIELDS:
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        assert x.shape == y.shape, name
        assert np.array_equal(x, y), (name, float(np.max(np.abs(x - y))) if x.size else 0.0)
    for kind in ("kinetic", "potential", "external_work", "dissipated", "potential_excess"):
        for model in (None, "DE", "FE"):
            assert np.array_equal(a.energy(kind, model), b.energy(kind, model)), (kind, model)


@pytest.mark.parametrize("case,scene,kw,petsc", CASES, ids=[c[0] for c in CASES])
def test_a_restart_continues_the_run_bit_for_bit(case, scene, kw, petsc, tmp_path):
    """2n steps at once against n steps, then a restart from the checkpoint to 2n (frames every
    3 steps, a checkpoint every 4: the stop at n = 20 is off both grids)."""
    n = 20
    kw = dict(kw, output_every=3)
    whole = _run(scene, kw, {**petsc, "ts_max_steps": 2 * n}, output=str(tmp_path / "whole.h5"))
    first = _run(scene, kw, {**petsc, "ts_max_steps": n}, output=str(tmp_path / "a.h5"), checkpoint_every=4)
    ck = tmp_path / "a.ckpt.h5"
    assert first.steps_taken == n and ck.exists()
    with h5py.File(ck) as h:
        assert h.attrs["format"] == "mpdem_petsc checkpoint" and ("A" in h["data"]) == ("ts_type" not in petsc)
    sim = Simulation.from_checkpoint(ck, petsc={"ts_max_steps": 2 * n}, output=str(tmp_path / "b.h5"))
    again = _solve(sim)
    assert again.steps_taken == whole.steps_taken == 2 * n
    _identical(whole, again)
    if "opening" in case:  # the scene does open contacts: some overlap of a stored frame <= 0
        q = whole.particles_q[:, :, 0]  # (from the undeformed chain, whose spheres touch)
        assert np.min(q[:, :-1] - q[:, 1:]) < 0.0 < np.max(q[:, :-1] - q[:, 1:])
    with h5py.File(tmp_path / "b.h5") as h:  # the restart's results file: every frame, its provenance
        assert h["time"].shape == (len(whole.time),) and h.attrs["complete"]
    _same_files(tmp_path / "whole.h5", tmp_path / "b.h5")  # every stored dataset, not only FIELDS


def test_restart_by_time_and_the_api_solve(tmp_path):
    """Stopped by -ts_max_time T and restarted to 2T by `solve(restart=…)`: the frames of the
    run to 2T; the checkpoint of the first run's end is the one a restart reads."""
    from mpdem_petsc import solve

    kw = dict(particles=41, preload=True, Fy=0.0, load_steps=1, pulse="u", output_every=2)
    T = 1e-5
    whole = _run("string", kw, {"ts_max_time": 2 * T})
    first = _run("string", kw, {"ts_max_time": T}, output=str(tmp_path / "a.h5"), checkpoint_every=1000)
    assert first.time[-1] >= T and first.steps_taken < whole.steps_taken
    res = solve("string", restart=str(tmp_path / "a.ckpt.h5"), petsc={"ts_max_time": 2 * T},
                output=str(tmp_path / "b.h5"))
    _identical(whole, res.runs[0])


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "mpdem_petsc", *map(str, args)], capture_output=True, text=True,
                          env=ENV, timeout=300, **kw)


#: a longer implicit run of the CLI (~4 s): interrupted, then continued
LONG = ["-scene", "string", "-particles", "201", "-dynamics", "-preload", "-Fy", "0", "-load_steps", "1",
        "-pulse", "u", "-ts_max_steps", "3000", "-ts_max_time", "1", "-output_every", "50", "-quiet"]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("whole") / "whole.h5"
    p = _cli(*LONG, "-output", out)
    assert p.returncode == 0, p.stderr
    return out


def _frames(path):
    with h5py.File(path) as h:
        return {k: h[k][()] for k in ("time", "particles/q", "particles/v", "energy/kinetic", "energy/external_work",
                                      "energy/balance")}


@pytest.mark.parametrize("how", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "kill-9"])
def test_an_interrupted_run_continues_from_its_checkpoint(how, uninterrupted, tmp_path):
    """SIGTERM: the run writes a last checkpoint at the end of its step and exits 130; kill -9:
    the last checkpoint written (every 100 steps) is whole.  Either restarted: the frames of the
    uninterrupted run, bit for bit."""
    out, ck = tmp_path / "a.h5", tmp_path / "a.ckpt.h5"
    proc = subprocess.Popen([sys.executable, "-m", "mpdem_petsc", *LONG, "-output", str(out),
                             "-checkpoint_every", "100"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=ENV)
    t0 = time.time()
    while not ck.exists() and proc.poll() is None and time.time() - t0 < 120:
        time.sleep(0.02)
    assert proc.poll() is None, "the run ended before it could be interrupted"
    time.sleep(0.3)
    proc.send_signal(how)
    _, err = proc.communicate(timeout=120)
    if how == signal.SIGTERM:
        assert proc.returncode == 130, err
        assert "last checkpoint in" in err and (tmp_path / "a.partial.h5").exists()
    else:
        assert proc.returncode == -signal.SIGKILL
    with h5py.File(ck) as h:
        import json

        step = json.loads(h.attrs["state"])["step"]
    assert 0 < step < 3000 and (how == signal.SIGTERM or step % 100 == 0)
    p = _cli("-restart", ck, "-output", tmp_path / "b.h5", "-quiet")
    assert p.returncode == 0, p.stderr
    a, b = _frames(uninterrupted), _frames(tmp_path / "b.h5")
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    _same_files(uninterrupted, tmp_path / "b.h5")


# ------------------------------------------------------------------ what a restart refuses
@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    d = tmp_path_factory.mktemp("ck")
    _run("string", dict(particles=21, preload=True, Fy=0.0, load_steps=1, pulse="u"), {"ts_max_steps": 6},
         output=str(d / "r.h5"), checkpoint_every=3)
    return d / "r.ckpt.h5"


def _copy(src, dst, edit=None):
    data = bytearray(open(src, "rb").read())
    if edit is not None:
        data = edit(data)
    open(dst, "wb").write(bytes(data))
    return dst


def _flip_in_U(path):
    """One bit of the stored U changed in place (the file stays a readable HDF5 file)."""
    with h5py.File(path, "r") as h:
        off = h["data"]["U"].id.get_offset()
    with open(path, "r+b") as f:
        f.seek(off + 8)
        b = f.read(1)
        f.seek(off + 8)
        f.write(bytes([b[0] ^ 1]))


def test_refusals_of_bad_checkpoints(checkpoint, tmp_path):
    bad = []
    truncated = _copy(checkpoint, tmp_path / "t.h5", lambda d: d[: len(d) // 2])
    bad.append((truncated, "not a readable HDF5 file"))
    corrupt = _copy(checkpoint, tmp_path / "c.h5")
    _flip_in_U(corrupt)
    bad.append((corrupt, "do not match its checksum"))
    garbage = _copy(checkpoint, tmp_path / "g.h5", lambda d: bytearray(b"\x00" * 64) + d[64:])
    bad.append((garbage, "not a readable HDF5 file"))
    foreign = tmp_path / "f.h5"
    with h5py.File(foreign, "w") as h:
        h["x"] = np.zeros(3)
    bad.append((foreign, "not a checkpoint of mpdem_petsc"))
    results = checkpoint.parent / "r.h5"  # the results file is not a checkpoint
    bad.append((results, "not a checkpoint of mpdem_petsc"))
    other = _copy(checkpoint, tmp_path / "v.h5")
    with h5py.File(other, "r+") as h:
        h.attrs["version"] = "0.0.1"
    bad.append((other, "written by mpdem_petsc 0.0.1"))
    for key, value, why in (("kind", "static", "do not match its checksum"),  # (the header is covered too:
                            ("scene", "fig9", "do not match its checksum"),  # kind "static" let Fy change)
                            ("petsc_version", "3.20.0", "written with PETSc 3.20.0")):
        edited = _copy(checkpoint, tmp_path / f"h_{key}.h5")
        with h5py.File(edited, "r+") as h:
            h.attrs[key] = value
        bad.append((edited, why))
    bad.append((tmp_path / "missing.h5", "no such file"))
    for path, why in bad:
        with pytest.raises(SceneError, match=why):
            Simulation.from_checkpoint(path)


def test_a_restart_continues_only_its_own_scene(checkpoint, tmp_path):
    for kw, why in ((dict(scene="fig9"), "is of scene 'string', not 'fig9'"),
                    (dict(de_E=1e9), "de_E = 1000000000.0 differs from the checkpoint's"),
                    (dict(particles=22), "particles = 22 differs"),
                    (dict(Fx=1.0), "Fx = 1.0 differs")):
        with pytest.raises(SceneError, match=why):
            Simulation.from_checkpoint(checkpoint, **kw)
    sim = Simulation.from_checkpoint(checkpoint, petsc={"ts_type": "basicsymplectic", "ts_max_steps": 9})
    try:
        res = sim.solve(write=False)
    finally:
        sim.destroy()
    assert isinstance(res.error, SceneError) and "the integrator cannot change" in str(res.error)


def test_cli_refusals_are_one_line_exit_2(checkpoint, tmp_path):
    truncated = _copy(checkpoint, tmp_path / "t.h5", lambda d: d[: len(d) // 3])
    for args in (["-restart", truncated], ["-restart", checkpoint, "-de_E", "1e9"],
                 ["-restart", checkpoint, "-scene", "fig9"], ["-restart", checkpoint, "-output", checkpoint]):
        p = _cli(*args, "-quiet")
        assert p.returncode == 2, p.stderr
        assert p.stderr.count("\n") == 1 and p.stderr.startswith("mpdem_petsc: error: "), p.stderr
        assert "Traceback" not in p.stderr


def test_checkpoints_are_refused_where_not_supported(tmp_path):
    with pytest.raises(SceneError, match="has 2 run"):
        Simulation(resolve("fig8", dict(checkpoint_every=2, output=str(tmp_path / "s.h5")), where="argument"))
    with pytest.raises(SceneError, match="give -output FILE.h5"):
        Simulation(resolve("string", dict(dynamics=True, checkpoint_every=2), where="argument"))
    out = str(tmp_path / "r.h5")
    for name in (out, str(tmp_path / "r.partial.h5")):
        with pytest.raises(SceneError, match="is one of the results' names"):
            Simulation(resolve("string", dict(dynamics=True, checkpoint_every=2, output=out, checkpoint=name),
                               where="argument"))
    with pytest.raises(SceneError, match="checkpoint = .*folder .* does not exist"):  # (before the run, not
        Simulation(resolve("string", dict(dynamics=True, checkpoint_every=2, output=out,  # at its first checkpoint)
                                          checkpoint=str(tmp_path / "no" / "c.h5")), where="argument"))
    with pytest.raises(SceneError, match="not by a scene file's key"):
        Simulation(resolve("string", dict(dynamics=True, restart=str(tmp_path / "x.h5")), where="argument"))


def test_a_restart_writes_its_input_only_whole(checkpoint, tmp_path):
    """The restart's own checkpoint has its input's name: replaced atomically once complete (the
    input read whole first); the continued run's checkpoint is a valid one of a later step."""
    import json

    ck = _copy(checkpoint, tmp_path / "r.ckpt.h5")
    res = _solve(Simulation.from_checkpoint(ck, petsc={"ts_max_steps": 9}, output=str(tmp_path / "r.h5")))
    assert res.steps_taken == 9
    with h5py.File(ck) as h:
        assert json.loads(h.attrs["state"])["step"] == 9
    assert [f for f in os.listdir(tmp_path) if f.endswith(".tmp")] == []


# ------------------------------------------------------------------ two ranks
MPIEXEC = shutil.which("mpiexec")
ENV2 = dict(ENV, OMPI_MCA_rmaps_base_oversubscribe="1")


def _mpi(*args):
    return subprocess.run([MPIEXEC, "-n", "2", sys.executable, "-m", "mpdem_petsc", *map(str, args)],
                          capture_output=True, text=True, env=ENV2, timeout=300)


@pytest.mark.skipif(MPIEXEC is None, reason="no mpiexec (make install provides Open MPI)")
@pytest.mark.parametrize("ts", [[], ["-ts_type", "basicsymplectic", "-damping", "500"]], ids=["implicit",
                                                                                              "explicit-damped"])
def test_a_restart_on_two_ranks_continues_the_two_rank_run(ts, tmp_path):
    """Each rank writes and reads its own piece (its rows, its window's frames) under a master
    (`io.checkpoint`): the restarted frames equal the uninterrupted 2-rank run's to 1e-12 (they
    agree bit for bit today); a restart on another number of ranks is refused in one line."""
    args = ["-scene", "partial", "-particles", "101", "-dynamics", "-preload", "-Fy", "0", "-load_steps", "1",
            "-pulse", "u", "-output_every", "3", "-quiet", *ts]
    for extra in (["-ts_max_steps", "40", "-output", tmp_path / "w.h5"],
                  ["-ts_max_steps", "20", "-output", tmp_path / "a.h5", "-checkpoint_every", "4"]):
        p = _mpi(*args, *extra)
        assert p.returncode == 0, p.stderr
    p = _mpi("-restart", tmp_path / "a.ckpt.h5", "-ts_max_steps", "40", "-output", tmp_path / "b.h5", "-quiet")
    assert p.returncode == 0, p.stderr
    _same_files(tmp_path / "w.h5", tmp_path / "b.h5", rtol=1e-12)  # every dataset
    pieces = sorted(f for f in os.listdir(tmp_path) if f.startswith("a.ckpt."))
    assert len(pieces) == 3  # the master and the two pieces of the last checkpoint only
    p = _cli("-restart", tmp_path / "a.ckpt.h5", "-ts_max_steps", "40", "-output", tmp_path / "c.h5")
    assert p.returncode == 2 and "written by a run on 2 process(es), restarted on 1" in p.stderr, p.stderr
    assert p.stderr.count("\n") == 1


def test_a_checkpoint_that_meets_a_full_disk_leaves_the_earlier_one(tmp_path, tiny_tmpfs):
    """The checkpoint on a 1 MB tmpfs outgrows it as frames are stored (every step): the run ends
    with exit 4 and one line, no temporary file is left, and the last checkpoint that fitted is
    whole (it restarts)."""
    ck = tiny_tmpfs / "r.ckpt.h5"
    p = _cli("-scene", "string", "-particles", "201", "-dynamics", "-preload", "-Fy", "0", "-load_steps", "1",
             "-pulse", "u", "-ts_max_steps", "200", "-output_every", "1", "-checkpoint_every", "5",
             "-checkpoint", ck, "-output", tmp_path / "r.h5", "-quiet")
    assert p.returncode == 4, p.stderr
    assert p.stderr.startswith("mpdem_petsc: error: checkpoint ") and "No space left on device" in p.stderr
    assert p.stderr.count("\n") == 1
    assert sorted(os.listdir(tiny_tmpfs)) == ["r.ckpt.h5"]
    import json

    with h5py.File(ck) as h:
        step = json.loads(h.attrs["state"])["step"]
    assert 0 < step < 200 and step % 5 == 0
    res = Simulation.from_checkpoint(ck, petsc={"ts_max_steps": step + 1}, checkpoint_every=0,
                                     output=str(tmp_path / "b.h5"))
    assert _solve(res).steps_taken == step + 1


# ------------------------------------------------------------------ review of issue 23
def test_a_restart_to_no_later_end_is_refused(checkpoint, tmp_path):
    """The checkpoint is at step 6: a restart to step 6 or earlier (or to the stored end time)
    would write a file without the checkpoint's last frame and report steps it did not take."""
    for petsc in ({"ts_max_steps": 6}, {"ts_max_steps": 3}, {}):
        res = Simulation.from_checkpoint(checkpoint, petsc=petsc, output=str(tmp_path / "b.h5"))
        try:
            out = res.solve(write=False)
        finally:
            res.destroy()
        assert isinstance(out.error, SceneError) and "not before the end asked for" in str(out.error), out.error
        assert not (tmp_path / "b.h5").exists()
    p = _cli("-restart", checkpoint, "-ts_max_steps", "6", "-output", tmp_path / "c.h5", "-quiet")
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "not before the end" in p.stderr, p.stderr


def test_an_adaptive_step_is_refused(tmp_path):
    """TSAdapt's history is not in a checkpoint: a checkpointed adaptive run would restart to
    other steps (seen: 1e-7 of the time grid), so it is refused before its first step."""
    p = resolve("string", dict(dynamics=True, quiet=True, particles=21, preload=True, Fy=0.0, load_steps=1,
                               pulse="u", checkpoint_every=2, output=str(tmp_path / "a.h5")), where="argument")
    sim = Simulation(p, petsc={"ts_adapt_type": "basic", "ts_max_steps": 4})
    try:
        res = sim.solve(write=False)
    finally:
        sim.destroy()
    assert isinstance(res.error, SceneError) and "ts_adapt_type basic" in str(res.error), res.error


def test_tsalpha2_private_state_only_on_the_verified_petsc(monkeypatch, tmp_path):
    """`la.petsc` reads TSALPHA2's A1 and _p_TS's steprestart at offsets verified for one PETSc
    version: on any other the readers raise before touching memory, and a checkpointed implicit
    run is refused in one line before its first step (the explicit one, which reads nothing, runs)."""
    from petsc4py import PETSc

    from mpdem_petsc.la import petsc as la

    assert tuple(PETSc.Sys.getVersion()) in la.ALPHA2_LAYOUT_VERIFIED and la.alpha2_layout_refusal() is None
    monkeypatch.setattr(la, "ALPHA2_LAYOUT_VERIFIED", ((3, 0, 0),))
    ts = PETSc.TS().create(comm=PETSc.COMM_SELF)
    try:
        ts.setType("alpha2")
        v = PETSc.Vec().createSeq(3, comm=PETSc.COMM_SELF)
        for call in (lambda: la.alpha2_acceleration(ts, v), lambda: la.keep_step_history(ts)):
            with pytest.raises(RuntimeError, match="verified for PETSc 3.0.0 only"):
                call()
        v.destroy()
    finally:
        ts.destroy()
    kw = dict(dynamics=True, quiet=True, particles=21, preload=True, Fy=0.0, load_steps=1, pulse="u",
              checkpoint_every=2, output=str(tmp_path / "a.h5"))
    for petsc, refused in (({"ts_max_steps": 4}, True), ({"ts_max_steps": 4, "ts_type": "basicsymplectic"}, False)):
        sim = Simulation(resolve("string", kw, where="argument"), petsc=petsc)
        try:
            res = sim.solve(write=False)
        finally:
            sim.destroy()
        if refused:
            assert isinstance(res.error, SceneError) and "verified for PETSc 3.0.0 only" in str(res.error), res.error
        else:
            assert res.error is None and (tmp_path / "a.ckpt.h5").exists()


def test_a_restart_from_another_folder_names_the_scene_file_from_there(tmp_path, monkeypatch):
    """The stored scene file name is the first run's (relative to its folder, stored with the
    state): the same file named from another folder is the checkpoint's (it was refused)."""
    import mpdem_petsc.scene as scene_pkg

    shutil.copy(os.path.join(os.path.dirname(scene_pkg.__file__), "presets", "string.toml"), tmp_path / "my.toml")
    monkeypatch.chdir(tmp_path)
    p = resolve(None, dict(dynamics=True, quiet=True, particles=21, preload=True, Fy=0.0, load_steps=1, pulse="u",
                           checkpoint_every=2, output="a.h5"), where="argument", scene_file="my.toml")
    _solve(Simulation(p, petsc={"ts_max_steps": 4}))
    (tmp_path / "sub").mkdir()
    monkeypatch.chdir(tmp_path / "sub")
    sim = Simulation.from_checkpoint("../a.ckpt.h5", petsc={"ts_max_steps": 6}, scene_file="../my.toml",  # noref
                                     output="b.h5")
    assert _solve(sim).steps_taken == 6
    with pytest.raises(SceneError, match="leave -scene_file out"):
        Simulation.from_checkpoint("../a.ckpt.h5", scene_file="my.toml")  # noref


def test_a_complete_checkpoint_removes_what_a_killed_writer_left(tmp_path):
    """kill -9 during a write leaves the atomic writer's temporary file (seen: 2 MB of
    `.k.ckpt.h5.XXXX.tmp` beside the intact earlier checkpoint); the next complete checkpoint of
    that name removes it and its pieces' (other files are kept)."""
    left = [tmp_path / ".a.ckpt.h5.3jboacpt.tmp", tmp_path / ".a.ckpt.0123abcd.r1.h5.x_y9zzzz.tmp"]
    kept = [tmp_path / ".b.ckpt.h5.3jboacpt.tmp", tmp_path / "a.ckpt.h5.tmp"]
    for f in left + kept:
        f.write_bytes(b"\0" * 100)
    _run("string", dict(particles=21, preload=True, Fy=0.0, load_steps=1, pulse="u"), {"ts_max_steps": 2},
         output=str(tmp_path / "a.h5"), checkpoint_every=2)
    assert (tmp_path / "a.ckpt.h5").exists()
    assert not any(f.exists() for f in left) and all(f.exists() for f in kept)
