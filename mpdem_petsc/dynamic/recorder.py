"""The record of a dynamic run (`dynamic.integrator`): what the TS monitor and post-step do.

Every step: the external work and dissipation (`system.energy.EnergyBook`), and a check that the
state, the rates and the work are finite (a NaN or Inf ends the run, exit 3, whatever
``-allow_large_deformation`` says).  Every
``-output_every`` steps and the last: a frame (`io.frames.Frame`: state, rate, energies by
model and region) and the validity check of the stored state (`model.validity`, exit 2 unless
``-allow_large_deformation``).  Every 10 steps with ``-relax_tol``: dynamic relaxation's stop,
‖R‖ ≤ tol‖F_ext‖ (the report's reduced residual, eqs. 122, 125-126) and T ≤ tol·max T.  Every
few hundred steps: the progress line (`TimeRecord`).

Each rank reads the state on its window (`system.window.RankWindow`: its own particles, contacts,
nodes and elements and what their sums read, by one gather; every P and Ď unknown in serial):
its frames are its slabs, the energies the ranks' owned sums added by one allreduce, so every
rank sees the same energies, work and stops (docs/design/decisions/parallel.md PA-20).

A stop is requested from the monitor but set by the post-step: TSSolve resets a reason set
in a monitor (TSStep starts with it), and an exception raised in a TS callback comes back as
a bare PETSc error, so a validity failure is kept and raised after TSSolve returns.
"""

from __future__ import annotations

import time

import numpy as np
from petsc4py import PETSc

from mpdem_petsc.dynamic.checkpoint import resumed
from mpdem_petsc.dynamic.stability import GrowthGuard
from mpdem_petsc.errors import ConvergenceError, ValidityError
from mpdem_petsc.io.frames import Frame
from mpdem_petsc.model.validity import WindowState, check_state
from mpdem_petsc.solvers.diagnosis import SNES_REASONS
from mpdem_petsc.system.postprocess import reduced_residual


def own_rows(kin, local, window, from_x):
    """The rows of the own contacts [c0, c1) of ``window`` in kinematics ``kin`` (4, nl) of the
    rank's local contacts ``local`` (sorted contact indices); a contact not among them takes its
    row of ``from_x()`` (the kinematics of x).  A tuple of four arrays."""
    c0, c1 = window.contacts
    own = np.arange(c0, c1)
    pos = np.minimum(np.searchsorted(local, own), max(local.size - 1, 0))
    found = (local[pos] == own) if local.size else np.zeros(own.size, dtype=bool)
    out = np.empty((4, own.size))
    if not found.all():
        out[:] = np.stack(from_x())
    out[:, found] = kin[:, pos[found]]
    return tuple(out)


class TimeRecord:
    """What the progress line shows (`cli.driver`): time, step size, Newton iterations since the
    last line, relative energy balance error, wall seconds."""

    def __init__(self, step, time_, dt, iterations, balance, seconds, note=""):
        self.step, self.time, self.dt, self.iterations = step, time_, dt, iterations
        self.balance, self.seconds, self.note = balance, seconds, note


class Recorder:
    """The TS monitor and post-step of a `dynamic.integrator.TimeIntegrator` ``run`` (module docstring);
    its frames go to ``run.result``."""

    #: False: every step gathers the whole logical state (the path before issue 22; the tests' oracle)
    fast = True

    def __init__(self, run, every: int, progress_every: int):
        self.run, self.every, self.progress_every = run, every, progress_every
        self.pb, self.p, self.result = run.pb, run.p, run.result
        self.energies, self.book, self.history = run.energies, run.book, run.history
        self.monitor, self.on_frame = run.monitor, run.on_frame
        self.alpha_f = run.alpha[1]
        self.x_base = run.x_base  # the base state on the rank's window (`system.window`)
        self.window, self.read = run.window, run.read_window
        self._stop, self.error = False, None
        #: the load dofs (logical, and their storage rows) of the light steps (`_light_step`, serial)
        self._ld = np.asarray(self.book.load_dofs)
        self._ld_s = self.pb.dofmap.storage_index(self._ld) - self.pb.r0

        self.guard = GrowthGuard(self)  # energy that grows without a source ends the run (exit 3)
        if not self.guard.conservative:
            self.result.balance_note = self.guard.nonconservative_note()
        #: a restart (`dynamic.checkpoint`): the Newton iterations before it, its first step number
        #: (TSSolve's monitor call there is the checkpoint's state: not recorded again)
        self.its0, self.resumed_at = 0, None
        self._Tmax, self._its_line = 0.0, 0

    def iterations_so_far(self) -> int:
        """Newton iterations of the implicit integrator since t = 0 (0 for the explicit one)."""
        return self.its0 + (int(self.run.ts.getSNESIterations()) if self.run.explicit is None else 0)

    def _state(self, X):
        """(x, v, U): the state and rate on the rank's window (every P and Ď unknown in
        serial, logical order), read from the TS's Vecs by the window's gather, and U."""
        if self.run.explicit is not None:
            U, V = self.run.explicit.split(X)
        else:
            U, V = self.run.ts.getSolution2()
        return self.x_base + self.read(U), self.read(V).copy(), U

    def kinematics(self, x, U):
        """The own contacts' kinematics (δn, δt, ω^α+ω^β, ω^α-ω^β) at base + U from the increment
        (`system.precision`: no difference of large positions), or None (the energies take them
        from x); on several ranks each own contact among the rank's local contacts takes them
        from there, any other from x (`own_rows`)."""
        pb = self.pb
        if U is None or not pb.Nc:
            return None
        k = pb.state.kinematics(U)
        if pb.mpisize == 1:
            return (k.dn, k.dt, k.wsum, k.wdiff)
        return own_rows(np.stack((k.dn, k.dt, k.wsum, k.wdiff)), pb.contacts.contacts, self.window,
                        lambda: self.energies._kin(x, None))

    def _frame(self, t, x, v, U):
        kin = self.kinematics(x, U)
        return Frame(float(t), x.copy(), v.copy(), self.energies.kinetic(v),
                     self.energies.potential(x, kin), self.book.work.copy(), self.book.dissipated.copy(),
                     self.iterations_so_far(), excess=self.energies.potential_excess(x, kin))

    def _wanted(self, ts, k) -> bool:
        """Does step k need the whole logical state (a frame, a guard check, the relaxation's
        test, a progress line, the dissipation of a damped run, the last step)?"""
        if not self.fast or k == 0 or self.run.damping or self.pb.mpisize > 1 or ts.getConvergedReason() != 0:
            return True
        if k % self.guard.every == 0 or k % self.every == 0:
            return True
        if self.p.get("relax_tol", 0.0) > 0.0 and k % 10 == 0:
            return True
        return self.monitor is not None and k % self.progress_every == 0

    def _light_step(self, k, t, X) -> None:
        """A step that needs no frame (DY-28): the external work from the load dofs alone,
        W += (x₁ - x₀)[load dofs]·F_ext(stage), the same numbers as `EnergyBook.step` (x = base
        + u at those dofs); a finite state checked by the sum of [U; V] (an Inf or NaN anywhere
        makes it non-finite), the whole check only when it is not."""
        a = X.getArray(readonly=True)  # [U; V] (explicit) or U (implicit)
        xl = self.x_base[self.book.load_pos] + a[: self.pb.nloc][self._ld_s]
        tp, xlp = self._prev_load
        af = self.alpha_f
        self.book.work_step(xlp, xl, self.history(tp + af * (t - tp)))
        self._prev_load = (t, xl)
        self.result.steps_taken = k
        total = a.sum() if self.run.explicit is not None else a.sum() + self.run.ts.getSolution2()[1].sum()
        if not (np.isfinite(total) and np.isfinite(self.book.work).all()):
            x, v, _ = self._state(X)
            self._not_finite(k, t, x, v)

    def monitor_step(self, ts, k, t, X):
        if self.resumed_at is not None and k == self.resumed_at:
            self.resumed_at = None
            resumed(self, t, X)
            return
        self._monitor(ts, k, t, X)
        ck = self.run.checkpointer
        if ck is not None and self.error is None and (k > 0 or ts.getConvergedReason() != 0):
            ck.after_step(ts, k, t, ts.getConvergedReason() != 0)

    def _monitor(self, ts, k, t, X):
        if k == 0 and self.result.frames:  # TSSolve's call after a failed first step
            return
        if not self._wanted(ts, k):
            self._light_step(k, t, X)
            return
        x, v, U = self._state(X)
        last = ts.getConvergedReason() != 0  # (TSSolve monitors the last step after its loop)
        if k == 0:
            self._t0 = time.perf_counter()
            self._prev = (t, x, v)
            self._prev_load = (t, self.book.load_values(x))
            self._store(self._frame(t, x, v, U))
            f0 = self.result.frames[0]
            self._E0 = float(f0.kinetic.sum() + f0.potential.sum())
            self._T0 = float(f0.kinetic.sum())
            self._Tmax = self._T0
            self._its_line = 0
            self.guard.start(f0)
            return
        tp, xp, vp = self._prev
        af = self.alpha_f
        if self.fast and not self.run.damping:  # (the previous step may have been a light one)
            tp = self._prev_load[0]
            self.book.work_step(self._prev_load[1], self.book.load_values(x), self.history(tp + af * (t - tp)))
        else:
            self.book.step(xp, x, vp, v, self.history(tp + af * (t - tp)), af, self.run.damping, self.run.mass,
                           self.pb.nD, self.energies)
        self._prev = (t, x, v)
        self._prev_load = (t, self.book.load_values(x))
        self.result.steps_taken = k
        if self._not_finite(k, t, x, v):
            return
        if self.error is None and (k % self.guard.every == 0 or k % self.every == 0 or last):
            self.error = self.guard.check(k, t, x, v, U)
            self._stop = self._stop or self.error is not None
        frame = None
        if k % self.every == 0 or last:
            frame = self._frame(t, x, v, U)
            self._store(frame)
            self._check_validity(k, t, x)
        if self.p.get("relax_tol", 0.0) > 0.0 and not self._stop and (k % 10 == 0 or last):
            frame = frame or self._frame(t, x, v, U)
            self._relaxed(t, x, frame)
        if self.monitor is not None and (k % self.progress_every == 0 or last):
            frame = frame or self._frame(t, x, v, U)
            its = frame.iterations - self._its_line
            self._its_line = frame.iterations
            self.monitor(k, TimeRecord(k, t, ts.getTimeStep(), its, self._balance(frame),
                                    time.perf_counter() - self._t0))

    def _not_finite(self, k, t, x, v) -> bool:
        """A NaN or Inf in the state, the rate or the work ends the run (exit 3, ConvergenceError),
        whatever -allow_large_deformation says: no run completes with a non-finite result
        (issue 20, item 3).  The state that is not finite is not stored."""
        bad = not (np.isfinite(self.book.work).all() and np.isfinite(x).all() and np.isfinite(v).all())
        if not self.window.any(bad):  # (every rank the same answer: each sees its window)
            return False
        if self.error is not None and getattr(self.error, "not_finite", False):
            return True  # (TSSolve's monitor call after its loop: the same step again)

        dt = self.run.ts.getTimeStep()
        self.error = ConvergenceError(
            f"time step {k} at t = {t:.6g} s: the state is not finite (NaN or Inf, dt = {dt:.3g} s): the integration "
            "is unstable or a load is not finite; try a smaller -ts_time_step",
            reason=0, reason_name=SNES_REASONS.get(0, "0"), step=k, load=self.history(t), iterations=0,
            history=np.zeros(0))
        self.error.step_kind = "time step"
        self.error.not_finite = True
        self._stop = True
        return True

    def _check_validity(self, k, t, x):
        """A stored state outside the models' validity (`model.validity`) ends the run (exit 2) unless
        -allow_large_deformation; raised after TSSolve returns (an exception inside a TS
        callback would come back as a bare PETSc error)."""

        if self.p.get("allow_large_deformation") or self.error is not None:
            return
        try:
            view = None if self.window.whole else WindowState(self.pb, self.window, x)
            check_state(self.pb, x, step=k, load=self.history(t), view=view)
        except ValidityError as exc:
            self.error = ValidityError(str(exc).replace(f"load step {k} ", f"time step {k} at t = {t:.6g} s "),
                                        quantity=exc.quantity, value=exc.value, bound=exc.bound, index=exc.index,
                                        step=k, load=exc.load)
            self._stop = True

    def _store(self, frame):
        self.result.frames.append(frame)
        if self.on_frame is not None:
            self.on_frame(self.result)

    def _balance(self, f) -> float:
        """|T + U + D - W - (T + U)(0)| relative to the energy put in (T(0), |W|, max T)."""
        e = float(f.kinetic.sum() + f.potential.sum() + f.dissipated.sum() - f.work.sum()) - self._E0
        scale = max(self._T0, abs(float(f.work.sum())), self._Tmax, 1e-300)
        return abs(e) / scale

    def _relaxed(self, t, x, frame) -> bool:
        """Dynamic relaxation's stop (module docstring); sets the TS's reason when met."""

        T = float(frame.kinetic.sum())
        self._Tmax = max(self._Tmax, T)
        F = self.history(t)
        self.pb.set_load(F)
        self.run.dp._load_now = F
        RQ, RD = reduced_residual(self.pb, self._whole_state(x))
        r = float(np.sqrt(RQ @ RQ + RD @ RD))
        tol = self.p["relax_tol"]
        if r <= tol * max(float(np.linalg.norm(F)), 1e-300) and T <= tol * self._Tmax:
            self._stop = True  # TSSolve resets a reason set in a monitor: the post-step sets it
            self.result.stop_reason = f"relaxed: |R| = {r:.3e} N, T = {T:.3e} J at t = {t:.6g} s"
            return True
        return False

    def _whole_state(self, x):
        """The whole logical state (relaxation's reduced residual, `system.postprocess`, is not
        per rank yet): x itself in serial; on several ranks gathered (every 10 steps, only
        with -relax_tol)."""
        if self.window.whole:
            return x
        pb = self.pb
        U = self.run.explicit.split(self.run.X)[0] if self.run.explicit is not None else self.run.ts.getSolution2()[0]
        return pb.base_x + pb.to_logical(pb.gather_all(U))

    def post_step(self, ts):
        if self._stop:
            ts.setConvergedReason(PETSc.TS.ConvergedReason.CONVERGED_USER)


__all__ = ["Recorder", "TimeRecord", "own_rows"]
