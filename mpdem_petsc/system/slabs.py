"""The results of a static run as this rank's slabs (docs/design/per-rank.md §5, §6 step 8).

Each accepted step keeps the state on the rank's owned rows (`solvers.loadpath.StepRecord.rows`);
the results file holds per-entity arrays (particles, contacts, corner nodes, elements), and each
rank writes the slab of the entities it owns (``owned``: `io.pieces.owned_entities`, the owners
of per-rank.md §3).  `SlabStates` forms those slabs from the owned rows and the few values
beyond them (one `system.dofmap.Gather` of the particle dofs of the slab's particles and their
neighbours, and of the rank part's FE dofs), so no rank holds a state of every unknown:

    particles_q       q of the slab's particles
    overlap           δn = q_x^ε - q_x^{ε+1} of the slab's contacts (eq. 60's overlap)
    particles_f_de    Σ_ε w_ε f^INT,ε of the slab's particles (eqs. 62, 114-115), from the
                      contacts ε - 1 and ε of each
    particles_f_fe    B_D̂Qᵀ F^INT,D̂ (eqs. 81, 122): K_w Ď of the rank part's elements
                      (`CoupledProblem.K_local`) on the owned D̂ rows, `L2Projection.apply_BT_vec`
    fe_d, fe_v_mid    the slab's corner nodes' (u, v, θ) and elements' middle v

(``fe_dofs``, every FE dof of each step, is not a per-entity array of the file: its serial
readers, the studies, run on one rank.)

The same arithmetic, element by element and contact by contact, as `system.postprocess` on the
whole state (the serial path, which `simulation.RunResult` keeps), so a slab equals the serial
array's rows (the projected force to the projection's CG tolerance).
"""

from __future__ import annotations

import numpy as np

from mpdem_petsc.system.window import storage_of

__all__ = ["SlabStates"]


class SlabStates:
    """This rank's slabs of the per-entity results of states given as owned rows (module
    docstring); collective (every rank takes part in each gather and projection)."""

    def __init__(self, pb, owned: dict):
        self.pb, self.owned = pb, owned
        dm = pb.dofmap
        p_lo, p_hi, Np = owned["particles"]
        # particles read: the slab's, one more on each side (its contacts' other spheres)
        self.a = max(p_lo - 1, 0) if p_hi > p_lo else p_lo
        self.b = min(p_hi + 1, Np) if p_hi > p_lo else p_lo
        self.f0, self.f1 = pb.part.fedofs if (pb.Ne and pb.part is not None) else (0, pb.nD)
        logical = np.concatenate([np.arange(3 * self.a, 3 * self.b), dm.oD + np.arange(self.f0, self.f1)])
        self._gather = dm.gather(storage_of(dm, logical))
        self._X = pb.create_vec()
        self._fe = None
        if pb.coupled:
            proj = pb.projection
            self._G, self._F = proj.M.createVecRight(), proj.N.createVecLeft()
            self._fe = dm.gather(np.arange(3 * p_lo, 3 * p_hi))

    def arrays(self, rows_list) -> dict:
        """{key: (S, …) slab} of the states ``rows_list`` (each a step's owned rows)."""
        keys = ("particles_q", "overlap", "particles_f_de", "particles_f_fe", "fe_d", "fe_v_mid")
        per = [self._one(rows) for rows in rows_list]
        out = {}
        for k in keys:
            shape = self._empty_shape(k)
            out[k] = np.array([p[k] for p in per]).reshape(len(per), *shape) if per else np.zeros((0, *shape))
        return out

    def _empty_shape(self, k):
        o = self.owned
        n = {"particles_q": (o["particles"][1] - o["particles"][0], 3),
             "particles_f_de": (o["particles"][1] - o["particles"][0], 3),
             "particles_f_fe": (o["particles"][1] - o["particles"][0], 3),
             "overlap": (o["contacts"][1] - o["contacts"][0],),
             "fe_d": (o["nodes"][1] - o["nodes"][0], 3),
             "fe_v_mid": (o["elements"][1] - o["elements"][0],)}
        return n[k]

    def _window(self, rows):
        """(P (b - a, 3) of particles a … b - 1, D of FE dofs f0 … f1 - 1) of a state."""
        self._X.setArray(rows)
        g = np.array(self._gather(self._X))
        nPw = 3 * (self.b - self.a)
        return g[:nPw].reshape(-1, 3), g[nPw:]

    def view(self, rows) -> "_SlabView":
        """The state ``rows`` as the view `model.validity.measures` reads: the slabs as shares."""
        return _SlabView(self, *self._window(rows))

    def _one(self, rows) -> dict:
        pb, o = self.pb, self.owned
        P, D = self._window(rows)
        p_lo, p_hi, _ = o["particles"]
        c_lo, c_hi, _ = o["contacts"]
        a = self.a
        out = {"particles_q": P[p_lo - a : p_hi - a],
               "overlap": P[c_lo - a : c_hi - a, 0] - P[c_lo + 1 - a : c_hi + 1 - a, 0],
               "particles_f_de": self._de_force(P),
               "particles_f_fe": self._fe_force(D)}
        k_lo, k_hi, _ = o["nodes"]
        e_lo, e_hi, _ = o["elements"]
        corner = 4 * np.arange(k_lo, k_hi) - self.f0
        out["fe_d"] = np.stack([D[corner], D[corner + 1], D[corner + 2]], axis=-1) if pb.Ne else np.zeros((0, 3))
        out["fe_v_mid"] = D[4 * np.arange(e_lo, e_hi) + 3 - self.f0] if pb.Ne else np.zeros(0)
        return out

    def _de_force(self, P) -> np.ndarray:
        """(np, 3) Σ_ε w_ε f^INT,ε of the slab's particles: `postprocess.weighted_de_force`'s
        two additions per sphere (β's term of contact ε - 1, then α's of ε), in its order."""
        pb = self.pb
        p_lo, p_hi, Np = self.owned["particles"]
        F = np.zeros((p_hi - p_lo, 3))
        if not pb.Nc or p_hi <= p_lo:
            return F
        ca, cb = max(p_lo - 1, 0), min(p_hi, pb.Nc)  # the contacts of the slab's spheres
        a = self.a
        k = pb.law.kinematics(P[ca - a : cb - a], P[ca + 1 - a : cb + 1 - a])
        f = pb.law.forces(*k)
        w = pb.layout.contact_weights(pb.qhat, ca, cb)  # (by index: no global array)
        fw = f * np.concatenate([w, w], axis=1)
        i = np.arange(p_lo, p_hi)
        beta = i >= 1  # contact i - 1 acts on sphere i as β
        F[beta] += fw[i[beta] - 1 - ca, 3:]
        alpha = i < pb.Nc  # contact i acts on sphere i as α
        F[alpha] += fw[i[alpha] - ca, :3]
        return F

    def _fe_force(self, D) -> np.ndarray:
        """(np, 3) B_D̂Qᵀ (K_w Ď)_D̂ of the slab's particles: K_w of the rank part's elements,
        summed per FE dof in element order (the owned D̂ dofs whole), on M's owned rows
        (D̂ dof m is FE dof m), then `L2Projection.apply_BT_vec` and the slab's dofs gathered."""
        pb = self.pb
        p_lo, p_hi, _ = self.owned["particles"]
        if not pb.coupled:
            return np.zeros((p_hi - p_lo, 3))
        dofs, kw = pb.K_local
        d = dofs - self.f0
        fe = np.einsum("eab,eb->ea", kw, D[d])
        g = np.bincount(d.ravel(), weights=fe.ravel(), minlength=self.f1 - self.f0)
        aZ, bZ = pb.dofmap.owned_range("Z")
        self._G.setArray(g[aZ - self.f0 : bZ - self.f0])
        pb.projection.apply_BT_vec(self._G, self._F)
        return np.array(self._fe(self._F)).reshape(-1, 3)

    def destroy(self):
        self._gather.destroy()
        self._X.destroy()
        if self._fe is not None:
            for obj in (self._fe, self._G, self._F):
                obj.destroy()


class _SlabView:
    """A state's window seen as `model.validity.WholeState`: ``shares`` the rank's slabs."""

    def __init__(self, slabs: SlabStates, P, D):
        self._a, self._f0, self._P, self._D = slabs.a, slabs.f0, P, D
        self.shares = {k: v[:2] for k, v in slabs.owned.items()}

    def P(self, a, b):
        return self._P[a - self._a : b - self._a]

    def D(self, j):
        return self._D[np.asarray(j) - self._f0]
