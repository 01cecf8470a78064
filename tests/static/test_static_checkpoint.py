"""Static checkpoints and a restart with a further load stage (issue 23, `static.checkpoint`): a
run to Fy = 5 kN restarted to Fy = 10 kN ends where the direct run to 10 kN ends, to the
solver's tolerance (its accepted steps have ‖R‖ ≤ 5e-11‖F_ext‖: the two states differ by the
solver's residual over the chain's stiffness, far below 1e-8 of the displacement)."""

import os
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

from mpdem_petsc import solve
from mpdem_petsc.errors import SceneError
from mpdem_petsc.simulation import Simulation


@pytest.mark.parametrize("scene", ["string", "fig9"])
def test_a_static_run_to_5kN_restarted_to_10kN_is_the_direct_run(scene, tmp_path):
    direct = solve(scene, Fy=10000.0, load_steps=4, quiet=True).runs[0]
    first = solve(scene, Fy=5000.0, load_steps=2, quiet=True, checkpoint_every=1,
                  output=str(tmp_path / "a.h5")).runs[0]
    again = solve(restart=str(tmp_path / "a.ckpt.h5"), Fy=10000.0, load_steps=4, output=str(tmp_path / "b.h5")).runs[0]
    # the stored steps (Fx/2, Fx, then Fy = 2.5, 5 kN), then the direct path's beyond 5 kN
    np.testing.assert_array_equal(again.load[: len(first.load)], first.load)
    np.testing.assert_array_equal(again.load[len(first.load):], direct.load[-2:])
    np.testing.assert_array_equal(again.particles_q[: len(first.load)], first.particles_q)
    for name in ("particles_q", "fe_d"):
        a, b = getattr(direct, name)[-1], getattr(again, name)[-1]
        if a.size:
            assert np.max(np.abs(a - b)) <= 1e-8 * np.max(np.abs(a)), name
    assert again.residual[-1] <= 5e-11 * np.linalg.norm(again.load[-1])


def test_a_static_restart_refuses_another_axial_load_or_layout(tmp_path):
    solve("string", Fy=5000.0, load_steps=2, quiet=True, checkpoint_every=2, output=str(tmp_path / "a.h5"))
    for kw, why in ((dict(Fx=5000.0), "Fx = 5000.0 differs"), (dict(particles=23), "particles = 23 differs"),
                    (dict(dynamics=True), "dynamics = True differs")):
        with pytest.raises(SceneError, match=why):
            Simulation.from_checkpoint(tmp_path / "a.ckpt.h5", **kw)
    # a moment with Fy: off the stored transverse load's line
    with pytest.raises(SceneError, match="not on the line"):
        solve(restart=str(tmp_path / "a.ckpt.h5"), M=10.0)


@pytest.mark.skipif(shutil.which("mpiexec") is None, reason="no mpiexec (make install provides Open MPI)")
def test_a_static_restart_on_two_ranks(tmp_path):
    """fig9 to 5 kN on 2 ranks (per-rank pieces), restarted to 10 kN on 2 ranks: the direct
    2-rank run's final state to the solver's tolerance."""
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")

    def run(*args):
        p = subprocess.run([shutil.which("mpiexec"), "-n", "2", sys.executable, "-m", "mpdem_petsc", "-quiet",
                            *map(str, args)], capture_output=True, text=True, env=env, timeout=300)
        assert p.returncode == 0, p.stderr

    run("-scene", "fig9", "-Fy", "10000", "-load_steps", "4", "-output", tmp_path / "d.h5")
    run("-scene", "fig9", "-Fy", "5000", "-load_steps", "2", "-checkpoint_every", "1", "-output", tmp_path / "a.h5")
    run("-restart", tmp_path / "a.ckpt.h5", "-Fy", "10000", "-load_steps", "4", "-output", tmp_path / "b.h5")
    with h5py.File(tmp_path / "d.h5") as D, h5py.File(tmp_path / "b.h5") as B:
        np.testing.assert_array_equal(D["steps/load"][-2:], B["steps/load"][-2:])
        for k in ("particles/q", "fe/d"):
            a, b = D[k][-1], B[k][-1]
            assert np.max(np.abs(a - b)) <= 1e-8 * np.max(np.abs(a)), k


def test_a_static_restart_never_goes_back(tmp_path):
    """A restart to a smaller Fy, one of the other sign, or off the stored (Fy, M) line is refused
    in one line (exit 2) before the set-up; it used to end, exit 0, at the stored 10 kN with Fy =
    2 kN in the file's parameters (or, for -10 kN, jump from +10 kN to -2.5 kN in one step)."""
    solve("string", Fy=10000.0, load_steps=2, quiet=True, checkpoint_every=2, output=str(tmp_path / "a.h5"))
    ck = tmp_path / "a.ckpt.h5"
    for kw, why in ((dict(Fy=2000.0), "is beyond the new"), (dict(Fy=-10000.0), "is opposite to the new"),
                    (dict(M=10.0), "not on the line")):
        with pytest.raises(SceneError, match=why):
            Simulation.from_checkpoint(ck, **kw)
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    for extra in (["-Fy", "2000"], ["-M", "10"]):
        p = subprocess.run([sys.executable, "-m", "mpdem_petsc", "-restart", str(ck), *extra, "-output",
                            str(tmp_path / "b.h5"), "-quiet"], capture_output=True, text=True, env=env, timeout=300)
        assert p.returncode == 2 and p.stderr.count("\n") == 1 and "Traceback" not in p.stderr, p.stderr
        assert not (tmp_path / "b.h5").exists()
    again = solve(restart=str(ck), Fy=20000.0, load_steps=2, output=str(tmp_path / "c.h5")).runs[0]
    assert again.load[-1][1] == 20000.0


def test_a_signal_ends_a_static_run_with_a_checkpoint_of_its_last_step(tmp_path):
    """SIGTERM during a checkpointed static run (-checkpoint_every larger than the path: no regular
    checkpoint): the load step in progress ends, its checkpoint is written, exit 130; the restart
    to the same path ends at the direct run's answer to the solver's tolerance."""
    import signal
    import time

    args = dict(particles=2001, load_steps=20)
    direct = solve("full", quiet=True, **args).runs[0]
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "mpdem_petsc", "-scene", "full", "-particles", "2001",
                             "-load_steps", "20", "-checkpoint_every", "1000", "-output", str(tmp_path / "a.h5")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    t0, seen = time.time(), []
    for line in proc.stderr:  # the progress lines (stderr): signal once step 3 is accepted
        seen.append(line)
        if "step   3" in line or time.time() - t0 > 120:
            break
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    err = "".join(seen) + err
    assert proc.returncode == 130, err
    assert "last checkpoint in" in err and (tmp_path / "a.partial.h5").exists(), err
    with h5py.File(tmp_path / "a.ckpt.h5") as h:
        stored = h["data/steps_load"][()]
    with h5py.File(tmp_path / "a.partial.h5") as h:
        kept = h["steps/load"][()]
    assert 3 <= len(kept) < len(direct.load)
    np.testing.assert_array_equal(stored, kept)  # the checkpoint holds every step the partial file keeps
    again = solve(restart=str(tmp_path / "a.ckpt.h5"), output=str(tmp_path / "b.h5")).runs[0]
    np.testing.assert_array_equal(again.load, direct.load)
    for name in ("particles_q", "fe_d"):
        a, b = getattr(direct, name)[-1], getattr(again, name)[-1]
        assert np.max(np.abs(a - b)) <= 1e-8 * np.max(np.abs(a)), name
