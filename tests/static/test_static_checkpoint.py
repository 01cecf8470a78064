"""Static checkpoints and a restart with a further load stage (issue 23, `static.checkpoint`): a
run to Fy = 5 kN restarted to Fy = 10 kN ends where the direct run to 10 kN ends, to the
solver's tolerance (its accepted steps have ‖R‖ ≤ 5e-11‖F_ext‖: the two states differ by the
solver's residual over the chain's stiffness, far below 1e-8 of the displacement)."""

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
