"""Issue 20, item 6: the default solve against a reference that shares no operator code with
it (tests/eq122.py: eq. 122 rebuilt from the scene's parameters, residual in np.longdouble in
difference coordinates, own Jacobian), and the linear rows' response to a rigid motion.

`mpdem_petsc.system.reference.refine` refines with the project's own assembled operators, so it can
only see how well float64 solves the project's equations, not whether those equations are
eq. 122: the rounded entries of L did not annihilate a rigid rotation, and the spurious
force (~1e-16·|L||x| a row, coherent along the chain) moved the tip q_y of the full overlap
by 6e-10 relative at 10⁴ spheres (4.3e-7 at 10⁵, 4e-4 at 10⁶) while `refine` saw 1e-14."""

import numpy as np
import pytest

from eq122 import Eq122
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import Simulation

FIELDS = ("qx", "qy", "omega", "u", "v", "theta", "v_mid")


def field_errors(P, D, Pr, Dr) -> dict:
    """max |x - ref| of each field over the field's largest |ref| (0 for an empty field)."""
    parts = [(P[:, c], Pr[:, c]) for c in range(3)] + [(D[c::4], Dr[c::4]) for c in range(4)]
    out = {}
    for name, (a, b) in zip(FIELDS, parts):
        b = np.asarray(b, dtype=np.longdouble)
        big = float(np.max(np.abs(b))) if b.size else 0.0
        out[name] = float(np.max(np.abs(np.asarray(a, dtype=np.longdouble) - b))) / big if big > 0 else 0.0
    return out


def solve_both(scene, **kw):
    p = resolve(scene, kw)
    sim = Simulation(p, options_prefix="")
    res = sim.solve(write=False)
    assert res.error is None, res.error
    pb = sim.problems[0]
    x = res.runs[0].steps[-1].x
    P, D = pb.particles(x), x[pb.oD : pb.oZ]
    ref = Eq122(p)
    xr, norms = ref.solve()
    Pr, Dr = ref.fields(xr)
    sim.destroy()
    return field_errors(P, D, Pr, Dr), norms, ref


@pytest.mark.parametrize("scene, kw", [("full", dict(particles=10001, elements=2000)),
                                       ("string", dict(particles=10001))])
def test_default_solve_agrees_with_the_independent_reference(scene, kw):
    """Every field of the default solve (4 load steps, default solver) within 1e-10 of the
    independent reference, relative to the field's magnitude (the issue's target at 10⁴ and
    10⁵; 1e-8 at 10⁶, bench part f).  Before the linear rows were evaluated in difference
    coordinates: q_y 6.0e-10 on the full overlap."""
    err, norms, _ = solve_both(scene, **kw)
    # the reference is converged: its residual fell to the extended-precision floor
    assert norms[-1] < 1e-12, norms
    assert max(err.values()) <= 1e-10, err
