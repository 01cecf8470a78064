"""Property-based fuzzing with hypothesis (issue 6 item 6).

Random *valid* scenes (sizes, materials, q̂/q̄, loads, overlap windows) must solve and pass the
physics invariants: finite states, positive overlaps, final ‖R‖ ≤ 1e-10‖F‖, the report's
reduced residual (eqs. 122/125-126, evaluated with the KSP projection) small, the support
reactions balancing the loads, and on small cases the Jacobian equal to central finite
differences.  A refusal is not a pass by itself: every "contact k would open" is re-proved
by the independent dense mechanics check of `tests/mechanics.py` (contact k is in tension at
the one equilibrium of the tension-capable problem, and the admissible range it states is
right on both sides), every load path that had to start at the smallest admissible load is
checked likewise, and every validity refusal is re-measured on the state of a run that
accepts large deformations.  Random *invalid* inputs must raise `SceneError` naming the
parameter.

`make test` runs a short derandomized pass; `make fuzz` runs ≥ 1000 cases per property
(MPDEM_FUZZ_EXAMPLES) and counts outcomes (MPDEM_FUZZ_LOG).
"""

import json
import math
import os
import signal

import numpy as np
import pytest

hyp = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from mpdem_petsc.model.regions import FE_CLAMPED, FIXED
from mpdem_petsc.errors import SceneError
from mpdem_petsc.scene.runs import build_runs
from mpdem_petsc.scene.resolve import resolve
from mpdem_petsc.simulation import Simulation
from mpdem_petsc.errors import ContactOpeningError, ConvergenceError, ValidityError

from mechanics import DenseAxial  # noqa: E402
from dense import dense_jacobian, dense_residual  # noqa: E402

N_EXAMPLES = int(os.environ.get("MPDEM_FUZZ_EXAMPLES", "15"))
LOG = os.environ.get("MPDEM_FUZZ_LOG")
SETTINGS = settings(max_examples=N_EXAMPLES, deadline=None, derandomize=LOG is None,
                    suppress_health_check=list(HealthCheck), database=None)


def _log(kind, outcome, detail=""):
    if LOG:
        with open(LOG, "a") as f:
            f.write(json.dumps(dict(kind=kind, outcome=outcome, detail=detail[:1500])) + "\n")


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang()


S = 0.01  # sphere spacing 2R with R = 5 mm


@st.composite
def valid_scenes(draw):
    model = draw(st.sampled_from(["string", "full", "partial"]))
    ov = {}
    ov["de_E"] = draw(st.floats(1e8, 1e11))
    ov["de_nu"] = draw(st.floats(-0.5, 0.45))
    ov["de_B"] = draw(st.floats(1e-2, 1e3))
    ov["contact_radius"] = draw(st.sampled_from(["seed", "mindlin"]))
    ov["contact_moment"] = draw(st.sampled_from(["seed", "consistent"]))
    ov["Fx"] = draw(st.floats(1.0, 1e5))
    # |Fy| ≤ 100 Fx: beyond, the glued Mindlin law (f_y = k0 √δn δt, no Coulomb cap) puts the
    # tangential displacement orders of magnitude above the overlap; a 1000-case run found
    # every stall (Newton at ~1e-10‖F‖) and every FD-check miss at |Fy|/Fx ≥ 174 (bench/REPORT.md section j2)
    ov["Fy"] = draw(st.floats(-100.0, 100.0)) * ov["Fx"] * draw(st.sampled_from([0.0, 1.0]))
    ov["load_steps"] = draw(st.integers(1, 3))
    ov["allow_large_deformation"] = draw(st.booleans())
    if model == "string":
        ov["particles"] = draw(st.integers(2, 60))
        return model, ov
    ov["fe_E"] = draw(st.floats(1e8, 1e11))
    ov["fe_nu"] = draw(st.floats(-0.5, 0.45))
    ov["fe_gamma"] = draw(st.floats(0.01, 1e3))
    ov["beam_form"] = draw(st.sampled_from(["seed", "symmetric"]))
    ov["qhat"] = tuple(draw(st.floats(0.0, 0.9)) for _ in range(3))
    ov["qbar"] = tuple(draw(st.floats(0.01, 10.0)) for _ in range(3))
    m = draw(st.integers(2, 5))  # particles per element spacing: h = m·2R (≥ 3 centroids)
    if model == "full":
        ne = draw(st.integers(1, 10))
        ov["particles"] = ne * m + 1
        ov["elements"] = ne
        return model, ov
    a = draw(st.integers(0, 6))  # open-window spheres before the mesh
    nh = draw(st.integers(1, 4))
    nt = draw(st.integers(0, 3))
    nb = draw(st.integers(1, 3))
    g = draw(st.integers(1, max(1, nt * m))) if nt else 0  # spheres beyond hat_end (ghosts)
    x0 = a * S
    h = m * S
    ov.update(particles=a + nh * m + g + 1, elements=nh + nt + nb, mesh_start=x0,
              mesh_end=x0 + (nh + nt + nb) * h, hat_end=x0 + nh * h, tilde_end=x0 + (nh + nt) * h)
    return model, ov


def _invariants(model, p, res, sim):
    F = math.hypot(p["Fx"], p["Fy"])
    for rr, pb in zip(res.runs, sim.problems):
        assert np.all(rr.reason > 0)
        q = rr.particles_q
        assert np.all(np.isfinite(q)) and np.all(np.isfinite(rr.fe_dofs))
        assert np.all(rr.overlap > 0)
        assert rr.residual[-1] <= 1e-10 * F + 1e-300
        x = rr.steps[-1].x
        RQ, RD = pb.reduced_residual(x)
        assert np.linalg.norm(np.concatenate([RQ, RD])) <= 1e-7 * F
        if model == "string":
            f = rr.particles_f_de[-1]
            assert f[-1, 0] == pytest.approx(-p["Fx"], rel=1e-9)
            assert f[-1, 1] == pytest.approx(-p["Fy"], rel=1e-9, abs=1e-9 * F)
        if model == "partial" and not np.any(pb.layout.particle_role == FIXED):
            KD = pb.fe_force(rr.fe_dofs[-1])
            clamped = np.nonzero(pb.fe_role == FE_CLAMPED)[0]
            assert KD[clamped[0]] == pytest.approx(-p["Fx"], rel=1e-7, abs=1e-7 * F)
            assert KD[clamped[1]] == pytest.approx(-p["Fy"], rel=1e-7, abs=1e-7 * F)
        if pb.n <= 250:
            J = dense_jacobian(pb, x)
            # FD steps on the scale of the smallest overlap (rotations: overlap / R)
            h = 1e-4 * float(np.min(rr.overlap[-1]))
            eps = np.full(pb.n, h)
            eps[2 : pb.nP : 3] = h / pb.law.radius
            k = np.random.default_rng(0).choice(pb.n, size=min(pb.n, 12), replace=False)
            for j in k:
                e = np.zeros(pb.n)
                e[j] = eps[j]
                rp, rm = dense_residual(pb, x + e), dense_residual(pb, x - e)
                if rp is None or rm is None:
                    continue
                fd = (rp - rm) / (2 * eps[j])
                scale = max(np.max(np.abs(J[:, j])), 1e-12)
                assert np.max(np.abs(fd - J[:, j])) <= 1e-4 * scale


def _verify_opening(p, err):
    """The refusal's claim, re-proved densely: contact k pulls at the one equilibrium of the
    tension-capable problem under the refused Fx, with the tension stated, and the stated
    smallest admissible Fx is admissible while a load 0.1 % below it is not."""
    dense = DenseAxial(p)
    Fx = float(err.load[0])
    dn, f, r = dense.solve(Fx)
    assert r <= 1e-9 * Fx
    k = err.contact - 1
    assert dn[k] < 0.0 and k == int(np.argmin(dn)), (dn, err)
    assert -f[k] == pytest.approx(err.tension, rel=1e-6, abs=1e-9 * Fx)
    if err.fx_min is not None:
        assert err.fx_min > Fx
        assert np.min(dense.solve(err.fx_min)[0]) > 0.0
        assert np.min(dense.solve(err.fx_min / 1.001)[0]) < 0.0


def _verify_start(p, res):
    """A load path that starts at the smallest admissible Fx: right on both sides."""
    fx_min = res.parameters["admissible_Fx_min"]
    dense = DenseAxial(p)
    assert np.min(dense.solve(fx_min)[0]) > 0.0
    assert np.min(dense.solve(fx_min / 1.001)[0]) < 0.0
    assert res.runs[0].load[0, 0] == fx_min


def _measure(rr, radius, step, quantity):
    """The validity quantities recomputed from the results arrays (independently of
    `model.validity`: v_,x from the parabola through the two corner nodes and the middle node)."""
    q = rr.particles_q[step]
    x = rr.layout.xp
    if quantity == "overlap/radius":
        return np.max((q[:-1, 0] - q[1:, 0]) / radius)
    if quantity == "|omega|":
        return np.max(np.abs(q[:, 2]))
    if quantity == "|dq_y|/spacing":
        return np.max(np.abs(q[:-1, 1] - q[1:, 1]) / np.diff(x))
    d, vm, h = rr.fe_d[step], rr.fe_v_mid[step], np.diff(rr.layout.nodes)
    if quantity == "|theta|":
        return np.max(np.abs(d[:, 2]))
    if quantity == "|v_,x|":
        v1, v2 = d[:-1, 1], d[1:, 1]
        return np.max(np.maximum(np.abs(-3 * v1 + 4 * vm - v2), np.abs(v1 - 4 * vm + 3 * v2)) / h)
    return np.max(np.abs(np.diff(d[:, 0])) / h)


def _verify_validity(model, ov, p, err):
    """The refusal's claim, re-measured: the same scene accepting large deformations reaches
    the refused step, and its state there exceeds the bound by the value stated."""
    if err.step == 0:  # the string's closed form before solving
        assert model == "string" and err.quantity == "overlap/radius"
        law = build_runs(p)[0].law
        assert float(law.overlap_for_force(err.load[0])) / law.radius == pytest.approx(err.value, rel=1e-12)
        assert err.value > err.bound
        return
    res = Simulation(resolve(model, dict(ov, quiet=True, allow_large_deformation=True))).solve()
    rr = res.runs[-1]
    assert len(rr.steps) >= err.step, "the accepting run did not reach the refused step"
    assert np.array_equal(rr.load[err.step - 1], err.load)
    value = _measure(rr, p["de_radius"] if "de_radius" in p else 0.0, err.step - 1, err.quantity)
    assert value == pytest.approx(err.value, rel=1e-6)
    assert value > err.bound


@SETTINGS
@given(valid_scenes())
def test_random_valid_scenes_solve(case):
    model, ov = case
    p = resolve(model, dict(ov, quiet=True))
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(120)
    try:
        sim = Simulation(p)
        res = sim.solve()
        if isinstance(res.error, ContactOpeningError):
            # a load the coupled model can only carry with tension in some contact: the claim
            # is re-proved by the independent mechanics check, not taken on trust
            assert "would open" in str(res.error) and "load step" in str(res.error)
            _verify_opening(p, res.error)
            _log("valid", "contact_opening_verified", f"{model} {ov} {res.error}")
            return
        if isinstance(res.error, ValidityError):
            assert not p["allow_large_deformation"]
            _verify_validity(model, ov, p, res.error)
            _log("valid", "large_deformation_verified", f"{model} {ov} {res.error}")
            return
        if res.error is not None:
            _log("valid", "solver_error", f"{model} {ov} {res.error}")
            raise res.error
        if not all(np.all(np.isfinite(rr.particles_q)) and np.all(np.isfinite(rr.fe_dofs)) for rr in res.runs):
            _log("valid", "nan", f"{model} {ov}")
            raise AssertionError("non-finite state")
        _invariants(model, p, res, sim)
        if "admissible_Fx_min" in res.parameters:
            _verify_start(p, res)
            _log("valid", "ok_from_fx_min", f"{model} {ov}")
        else:
            _log("valid", "ok")
        sim.destroy()
    except Hang:
        _log("valid", "hang", f"{model} {ov}")
        raise
    except AssertionError as exc:
        _log("valid", "invariant", f"{model} {ov} {exc}")
        raise
    except ConvergenceError:
        raise  # logged above as solver_error
    except Exception as exc:
        _log("valid", "crash", f"{model} {ov} {type(exc).__name__}: {exc}")
        raise
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


BAD = {
    "fe_E": [0.0, -1.0, float("nan"), float("inf"), "abc"],
    "de_E": [0.0, -5.0, float("nan")],
    "fe_nu": [0.5, -1.0, 0.7, float("nan")],
    "de_nu": [0.5, -1.2],
    "de_radius": [0.0, -0.01],
    "fe_radius": [0.0],
    "particles": [1, 0, -3, 2.5, "x"],
    "elements": [0, -1],
    "qhat": [(0.1, 1.0, 0.0), (-0.1, 0, 0), (0, 0, float("nan")), "0.1,0.2"],
    "qbar": [(0.0, 1.0, 1.0), (1.0, -1.0, 1.0)],
    "Fx": [0.0, -1.0, float("inf")],
    "load_steps": [0, -2],
    "contact_moment": ["sead", ""],
    "beam_form": ["sym"],
    "hat_end": [0.07, 0.5, -1.0],
}


@SETTINGS
@given(st.sampled_from(sorted(BAD)), st.data())
def test_random_invalid_inputs_name_the_parameter(key, data):
    value = data.draw(st.sampled_from(BAD[key]))
    model = "partial"
    try:
        p = resolve(model, {key: value, "quiet": True})
        Simulation(p)  # layout errors surface at set-up
    except SceneError as exc:
        assert key in str(exc) or "regions out of order" in str(exc) or "mesh node" in str(exc) \
            or "open contact" in str(exc), str(exc)
        _log("invalid", "named_error")
        return
    _log("invalid", "accepted", f"{key}={value!r}")
    raise AssertionError(f"{key} = {value!r} was accepted")
