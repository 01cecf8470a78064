"""Accuracy of the default solve against an extended-precision reference (issue: fast and
accurate at scale).  `mpdem_petsc.system.reference.refine` re-solves the augmented system with its
residual in np.longdouble, from the default answer; every field of the default answer must
be within 1e-8 of it, relative to the field's largest magnitude (the issue's target), and
at 10⁴ within N·ε: float64 round-off of one part in ε per contact accumulated coherently
along the chain of N spheres (measured: ≤ 6e-15 at 10⁴, 3e-13 at 10⁵; 1.2e-10 at 10⁴ while
L·base used L's rounded entries, docs/design/decisions/accuracy.md AC-2).  `refine` takes the project's own
operators, so this measures float64 solving only; whether the equations are eq. 122 is
tests/system/test_independent_reference.py's (issue 20, item 6)."""

import numpy as np
import pytest

from mpdem_petsc.system.reference import FIELDS, field_errors, refine, residual
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import Simulation


def _solved(scene, **kw):
    sim = Simulation(resolve(scene, dict(load_steps=1, **kw)), options_prefix="")
    res = sim.solve(write=False)
    assert res.error is None
    return sim, res.runs[0].steps[-1].x


@pytest.mark.parametrize("scene, kw", [("full", dict(particles=10001, elements=2000)),
                                       ("partial", dict(particles=10001)),
                                       ("string", dict(particles=10001))])
def test_default_solve_within_1e_8_of_the_extended_precision_reference(scene, kw):
    sim, x = _solved(scene, **kw)
    pb = sim.problems[0]
    F = float(np.linalg.norm(pb.load))
    ref, norms = refine(pb, x)
    # the reference is an equilibrium far tighter than the float64 answer's own residual (its
    # floor is the extended-precision rounding of the constraint rows, ~1e-19·k_s·|x| a row)
    assert norms[-1] < 1e-2 * norms[0] and norms[-1] < 1e-11 * F
    err = field_errors(pb, x, ref)
    assert set(err) == set(FIELDS)
    assert max(err.values()) <= min(1e-8, pb.Np * np.finfo(float).eps), err
    sim.destroy()


def test_reference_residual_is_the_problems_residual():
    """The extended-precision residual of `system.reference` equals the problem's own float64
    residual (an independent evaluation of the same equations) at a converged state."""
    from dense import dense_residual

    sim, x = _solved("fig9")
    pb = sim.problems[0]
    r_ld = residual(pb, x).astype(float)
    r = dense_residual(pb, x)
    scale = np.max(np.abs(r_ld)) + 1e-300
    assert np.max(np.abs(r_ld - r)) <= 1e-6 * max(scale, 1.0)
    sim.destroy()
