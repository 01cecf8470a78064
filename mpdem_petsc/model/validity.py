"""Validity of the models: refuse answers outside the small-deformation theories they rest on.

Hertz–Mindlin contact (§2.3, eqs. 60-66) holds for overlaps small against the sphere radius,
and both it and the linear micropolar element (§2.2) use small-rotation kinematics (eq. 61
takes R·ω for the arc, eq. 60 the normal along x; the element is geometrically linear).  A
converged answer outside that range is a silently wrong answer (typing GPa for Pa gives a
455 m overlap between 5 mm spheres), so every accepted load step is checked against

    overlap/radius          δn/R at every contact                        ≤ 0.2
    |omega|                 sphere rotation ω                           ≤ 0.5 rad
    |dq_y|/spacing          chord rotation of the string, |Δq_y|/|Δx|    ≤ 0.5
    |theta|                 rod micro-rotation θ at the corner nodes    ≤ 0.5 rad
    |v_,x|                  rod axis rotation at both ends of an element ≤ 0.5
    |u_,x|                  rod axial strain per element                ≤ 0.5

(docs/guide/validity.md; docs/design/decisions/validity.md VA-2 gives the reasons for each bound).  A
violation raises `ValidityError` (exit 2 in the CLI) naming the quantity, its value, where,
the load step and the bound; the steps before it are kept.  ``-allow_large_deformation``
accepts such answers for studies that want them.

The check is vectorized (numpy over all contacts, particles and elements of a rank's share)
and collective: every rank checks a contiguous share of the replicated state and one
``allgather`` of a few numbers makes every rank raise the same error.
"""

from __future__ import annotations

import numpy as np

from mpdem_petsc.errors import ValidityError

__all__ = ["WholeState", "WindowState", "measures", "check_state", "check_string_before_solving", "OVERLAP_RATIO", "ROTATION", "STRAIN",
           "QUANTITIES"]

OVERLAP_RATIO = 0.2
ROTATION = 0.5
STRAIN = 0.5

#: (quantity, unit, bound, where, the theory it bounds), in the order they are reported
QUANTITIES = (
    ("overlap/radius", "", OVERLAP_RATIO, "contact", "Hertz-Mindlin contact (small overlaps)"),
    ("|omega|", " rad", ROTATION, "particle", "contact kinematics (small rotations, eq. 61)"),
    ("|dq_y|/spacing", "", ROTATION, "contact", "contact kinematics (normal along x, small rotations, eq. 60)"),
    ("|theta|", " rad", ROTATION, "node", "linear micropolar element (small rotations)"),
    ("|v_,x|", "", ROTATION, "element", "linear micropolar element (small rotations)"),
    ("|u_,x|", "", STRAIN, "element", "linear micropolar element (small strains)"),
)


def _share(n, rank, size):
    """The contiguous share [a, b) of n items that ``rank`` checks."""
    return n * rank // size, n * (rank + 1) // size


def _worst(values, offset):
    """(value, 1-based index) of the largest value of a share, or (−1, 0) when empty."""
    if values.size == 0:
        return (-1.0, 0)
    top = float(np.max(values))
    i = int(np.argmax(values >= top - 1e-9 * abs(top)))  # the first of equal values (uniform strain)
    return (top, offset + i + 1)


class WholeState:
    """A logical state of every unknown checked by shares (`_share`): the view `measures`
    reads (``shares``: entity → [a, b); ``P(a, b)``: the particles' (q_x, q_y, ω); ``D(j)``: FE
    dofs).  `system.slabs.SlabStates.view` is the other one: a rank's own slabs."""

    def __init__(self, pb, x, rank=0, size=1):
        dm = pb.dofmap
        self._P, self._D = dm.particles(x), dm.block(x, "D")
        n = {"contacts": pb.Nc, "particles": dm.Np, "nodes": dm.Ne + 1 if dm.Ne else 0, "elements": dm.Ne}
        self.shares = {k: _share(v, rank, size) for k, v in n.items()}

    def P(self, a, b):
        return self._P[a:b]

    def D(self, j):
        return self._D[j]


class WindowState:
    """A rank's window of a dynamic run's state (`system.window.RankWindow`, duck-typed: its
    ``particles``, ``contacts``, ``nodes``, ``elements`` ranges, ``d0`` and ``P(x)``, ``D(x)``)
    as the view `measures` reads: the window's own entities are its shares."""

    def __init__(self, pb, window, x):
        c0, c1 = window.contacts
        self.shares = {"contacts": (min(c0, pb.Nc), min(c1, pb.Nc)), "particles": window.particles,
                       "nodes": window.nodes, "elements": window.elements}
        self._P, self._p0 = window.P(x), window.particles[0]
        self._D, self._d0 = (window.D(x), window.d0) if pb.dofmap.Ne else (None, 0)

    def P(self, a, b):
        return self._P[a - self._p0 : b - self._p0]

    def D(self, j):
        return self._D[np.asarray(j) - self._d0]


def measures(pb, x, rank=0, size=1, view=None):
    """The worst value and its 1-based location of every quantity of `QUANTITIES` over this
    rank's share of the logical state ``x`` of problem ``pb`` (or of a ``view``'s shares, x
    unused): a list of (value, index)."""
    out = []
    view = WholeState(pb, x, rank, size) if view is None else view
    sh = view.shares
    Np, Ne = pb.dofmap.Np, pb.dofmap.Ne
    # contacts
    a, b = sh["contacts"]
    if pb.Nc:
        R = pb.law.radius
        Pab = view.P(a, b + 1)
        Pa, Pb = Pab[:-1], Pab[1:]
        dn = Pa[:, 0] - Pb[:, 0]
        xab = pb.layout.xp_in(a, b + 1)  # (by index: no global array)
        dx = np.abs(xab[1:] - xab[:-1])
        chord = np.abs(Pa[:, 1] - Pb[:, 1]) / dx
        out.append(_worst(dn / R, a))
    else:
        out.append((-1.0, 0))
        chord = np.zeros(0)
    pa, pb_ = sh["particles"]
    out.append(_worst(np.abs(view.P(pa, pb_)[:, 2]), pa) if Np else (-1.0, 0))
    out.append(_worst(chord, a))
    # FE: corner-node θ, v_,x at both ends of every element, u_,x per element
    if Ne:
        na, nb = sh["nodes"]
        out.append(_worst(np.abs(view.D(4 * np.arange(na, nb) + 2)), na))
        ea, eb = sh["elements"]
        e = np.arange(ea, eb)
        h = pb.layout.h_in(ea, eb)
        v1, v2, v3 = view.D(4 * e + 1), view.D(4 * e + 5), view.D(4 * e + 3)
        # B^v = (2/h)[ξ-½, ξ+½, -2ξ] (eq. 53) at ξ = -1 and ξ = +1
        left = (2.0 / h) * (-1.5 * v1 - 0.5 * v2 + 2.0 * v3)
        right = (2.0 / h) * (0.5 * v1 + 1.5 * v2 - 2.0 * v3)
        out.append(_worst(np.maximum(np.abs(left), np.abs(right)), ea))
        out.append(_worst(np.abs(view.D(4 * e + 4) - view.D(4 * e)) / h, ea))
    else:
        out += [(-1.0, 0)] * 3
    return out


def _combine(per_rank):
    """Worst (value, index) of every quantity over the ranks (lowest index on ties)."""
    best = []
    for q in range(len(QUANTITIES)):
        vals = [r[q] for r in per_rank]
        top = max(v for v, _ in vals)
        # the lowest index among the values equal to the largest up to rounding (as in serial)
        best.append(min((t for t in vals if t[0] >= top - 1e-9 * abs(top)), key=lambda t: t[1]))
    return best


def _step_text(step, load):
    Fx, Fy, M = (float(v) for v in load)
    return f"load step {step} (Fx={Fx:g} N, Fy={Fy:g} N, M={M:g} N*m)"


def check_state(pb, x, *, step, load, view=None):
    """Raise `ValidityError` if the accepted state ``x`` (logical, replicated on every rank;
    or this rank's ``view`` of it: its slabs) of load step ``step`` lies outside the validity
    bounds.  Collective."""
    comm = pb.comm
    size, rank = comm.getSize(), comm.getRank()
    mine = measures(pb, x, rank, size, view)
    per_rank = comm.tompi4py().allgather(mine) if size > 1 else [mine]
    for (name, unit, bound, where, theory), (value, index) in zip(QUANTITIES, _combine(per_rank)):
        if value > bound:
            raise ValidityError(
                f"{name} = {value:.3g}{unit} at {where} {index}, {_step_text(step, load)} exceeds {bound:g}{unit}: "
                f"outside the validity of the {theory}; -allow_large_deformation accepts it",
                quantity=name, value=value, bound=bound, index=index, step=step, load=load,
            )


def check_string_before_solving(pb, Fx):
    """The string alone is statically determinate: every contact carries f_x = Fx (eq. 60),
    so its overlap δn(Fx) is known in closed form before any step.  Raise `ValidityError`
    (step 0, nothing solved) when δn(Fx)/R already exceeds the bound."""
    R = pb.law.radius
    ratio = float(pb.law.overlap_for_force(Fx)) / R
    if ratio > OVERLAP_RATIO:
        raise ValidityError(
            f"overlap/radius = {ratio:.3g} at every contact under Fx = {Fx:g} N (closed form, before load step 1) "
            f"exceeds {OVERLAP_RATIO:g}: outside the validity of the Hertz-Mindlin contact (small overlaps); "
            "-allow_large_deformation accepts it",
            quantity="overlap/radius", value=ratio, bound=OVERLAP_RATIO, index=1, step=0, load=(Fx, 0.0, 0.0),
        )
