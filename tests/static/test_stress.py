"""Stress tests of the string (issue 3 item 7): each converges or fails with a clear error."""

import numpy as np
import pytest

from mpdem_petsc import solve
from mpdem_petsc.model.exact import StringSolution
from mpdem_petsc.scene.runs import law_of
from mpdem_petsc.scene.resolve import resolve


def _check(res, Fx, Fy, N=21, **kw):
    rr = res.runs[0]
    assert res.complete and np.all(rr.reason > 0)
    assert np.all(np.isfinite(rr.particles_q))
    assert rr.residual[-1] <= 1e-10 * np.hypot(Fx, Fy)
    p = resolve("string", dict(particles=N, **kw))
    ex = StringSolution(law_of(p), N, Fx, Fy)
    q = rr.particles_q[-1]
    assert q[:, 0] == pytest.approx(ex.qx(), rel=1e-9, abs=1e-15)
    assert q[:, 1] == pytest.approx(ex.qy(), rel=1e-8, abs=1e-14 * max(1.0, abs(ex.qy()[0])))


@pytest.mark.parametrize("factor", [1e-6, 1e-3, 0.5, 2.0, 10.0])
def test_first_guess_far_from_the_solution(factor):
    _check(solve("string", initial_overlap_factor=factor, load_steps=1, quiet=True), 1e4, 1e4)


# 1 MN (overlap/R = 2) and B = 1e-3 (|ω| = 1.1 rad) lie outside the models' validity (the
# run refuses them by default): the solver's robustness is tested there with the refusal off
@pytest.mark.parametrize("F", [1.0, 1e2, 1e4, 1e6])
def test_loads_from_1N_to_1MN(F):
    _check(solve("string", Fx=F, Fy=F, load_steps=1, quiet=True, allow_large_deformation=F > 1e5), F, F)


@pytest.mark.parametrize("B", [1e-3, 1.0, 1e3])
def test_rotational_stiffness_range(B):
    _check(solve("string", de_B=B, load_steps=1, quiet=True, allow_large_deformation=B < 1e-2), 1e4, 1e4, de_B=B)


@pytest.mark.parametrize("N", [2, 3, 1000, 100000])
def test_string_sizes(N):
    _check(solve("string", particles=N, load_steps=1, quiet=True), 1e4, 1e4, N=N)


def test_opening_load_is_a_clear_error():
    with pytest.raises(Exception, match="would open contact 1"):
        solve("string", Fx=-1e3)
    with pytest.raises(Exception, match="would open contact 1"):
        solve("string", Fx=0.0)


def test_domain_is_never_left():
    """From a tiny first guess the raw Newton step would make overlaps negative; the
    fraction-to-boundary pre-check keeps every trial point inside δn > 0, so no residual is
    ever evaluated outside the Hertz domain (no NaN, no domain error)."""
    res = solve("string", initial_overlap_factor=1e-6, load_steps=1, quiet=True)
    rr = res.runs[0]
    assert np.all(rr.overlap > 0)
    assert rr.iterations[0] >= 3
