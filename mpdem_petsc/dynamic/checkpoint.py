"""Checkpoints of a dynamic run and its restart (issue 23): what is stored, how a run goes on.

A checkpoint (`io.checkpoint`: the file, its checks) holds what makes the continued run the
uninterrupted one bit for bit (decision DY-31):

    the scene     the resolved parameters (JSON, exact floats) and the PETSc options in effect
                  (without the run's prefix); the layout's fingerprint (sizes and a SHA-256 of
                  its positions and roles), checked against the layout the restart builds
    the state     the TS's U and V (this rank's storage rows) and, for TSALPHA2, the acceleration it
                  carries to the next step (its A1: `la.petsc.alpha2_acceleration`); the
                  restart sets it back and clears the TS's restart flag, so the next step
                  is the uninterrupted run's next step, not TSALPHA2's backward-Euler start
                  (`la.petsc.keep_step_history`); velocity Verlet carries nothing between steps
                  (its cached acceleration, DY-26, is the same numbers recomputed)
    the base      `system.precision.IncrementalState.snapshot` (base rows, base kinematics, L·base
                  in two parts): the preload is not solved again
    the counters  time, step number, Δt as set up (the default's and the explicit stable step,
                  with ω_max and ω_ex, so the restart computes none of them again from a
                  later state), the Newton iterations so far, the frame spacing
    the record    the stored frames so far, the external work and dissipation accumulators, the
                  largest kinetic energy (relaxation) — the energy balance goes on from them

Frames continuity: the restarted run's frames follow the stored ones and its results file holds
them all (a new file, ``-output``; a frame stored only because it was the interrupted run's last,
off the ``-output_every`` grid, is dropped).  A restart may change what does not change the
motion (`io.checkpoint.RESTART_FREE`: the output, the frame spacing, the monitors, -ts_max_time and the
solver options); every other scene parameter it is given must equal the checkpoint's, and
``-ts_type`` cannot change.
"""

from __future__ import annotations

import os
import time
from contextlib import contextmanager

import numpy as np
from petsc4py import PETSc

from mpdem_petsc.errors import OutputError, SceneError
from mpdem_petsc.io.frames import Frame
from mpdem_petsc.io.checkpoint import jsonable, layout_fingerprint, signals_deferred, stored_options, write_checkpoint
from mpdem_petsc.la.petsc import alpha2_acceleration, alpha2_layout_refusal, keep_step_history

__all__ = ["Checkpointer", "AccelerationRestore", "capture", "check_layout", "continue_ts", "deferred_signals",
           "restore_base", "restore_state", "resumed"]

class Checkpointer:
    """Writes the checkpoints of a `dynamic.integrator.TimeIntegrator` ``run``: every ``every``
    steps, at the end, and before a signal ends the run (``signals``: an object with ``signum``,
    the driver's `cli.signals.SignalGuard`)."""

    def __init__(self, run, path: str, every: int, signals=None):
        self.run, self.path, self.every, self.signals = run, path, int(every), signals
        self.written_at = None
        self.sizes, self.seconds, self.steps = [], [], []  # (bench/checkpoint.py reads them)

    def pending_signal(self) -> bool:
        s = self.signals
        hit = s is not None and s.signum is not None
        pb = self.run.pb
        return bool(pb.comm.tompi4py().allreduce(hit)) if pb.mpisize > 1 else hit

    def after_step(self, ts, k: int, t: float, last: bool) -> None:
        """From the recorder's monitor, once step k is recorded."""
        signal = self.pending_signal()
        if (self.every and k % self.every == 0) or last or signal:
            if self.written_at != k:
                try:
                    self.write(ts, k, t)
                except OutputError as exc:  # (raised after TSSolve: not through a PETSc callback)
                    self.run.recorder.error = exc
                    self.run.recorder._stop = True
                    return
        if signal:
            raise KeyboardInterrupt  # (comes back from TSSolve as a PETSc error; the driver knows the signal)

    def check(self) -> None:
        """Before the first step: what no checkpoint could continue (`_refuse_unsupported`) is one
        `SceneError` line now rather than a failure at the first checkpoint."""
        _refuse_unsupported(self.run, "-checkpoint_every")

    def write(self, ts, k: int, t: float) -> None:
        t0 = time.perf_counter()
        try:
            state, arrays = capture(self.run, ts, k, t)
        except RuntimeError as exc:  # (TSALPHA2's private state not where it was verified: `la.petsc`)
            raise OutputError(f"checkpoint {self.path!r} could not be written ({exc}); the earlier "
                              "checkpoint, if any, is untouched") from None
        pb = self.run.pb
        self.sizes.append(write_checkpoint(self.path, "dynamic", self.run.p.get("scene", ""), state, arrays,
                                           comm=pb.comm.tompi4py() if pb.mpisize > 1 else None))
        self.seconds.append(time.perf_counter() - t0)
        self.steps.append(k)
        self.written_at = k


@contextmanager
def deferred_signals(checkpointer):
    """While a checkpointed run steps, its signals wait for the end of the step (`Checkpointer`)."""
    if checkpointer is not None:
        checkpointer.check()
    with signals_deferred(checkpointer.signals if checkpointer is not None else None):
        yield


def _refuse_unsupported(run, what: str) -> None:
    """What a checkpoint cannot continue bit for bit, refused in one `SceneError` line before the
    first step: an adaptive step (TSAdapt's history of steps and errors is not stored) and, for
    TSALPHA2, a PETSc whose private layout was not verified (`la.petsc.alpha2_layout_refusal`)."""
    adapt = PETSc.Options().getString(run.prefix + "ts_adapt_type", "none")
    if adapt != "none":
        raise SceneError(f"{what} with -{run.prefix}ts_adapt_type {adapt}: a checkpoint does not hold the adaptive "
                         "controller's step history, so the restart would not be the uninterrupted run; allowed: "
                         "a fixed step (-ts_adapt_type none, the default)")
    why = alpha2_layout_refusal() if run.explicit is None else None
    if why is not None:
        raise SceneError(f"{what} with -ts_type alpha2: {why}; allowed: PETSc as pyproject.toml pins it, or "
                         "-ts_type basicsymplectic")


def _vec(X) -> np.ndarray:
    return X.getArray(readonly=True).copy()


def capture(run, ts, k: int, t: float) -> tuple[dict, dict]:
    """(state, arrays) of the module docstring at step ``k``, time ``t``."""
    rec, res = run.recorder, run.result
    if run.explicit is not None:
        U, V = run.explicit.split(run.X)
    else:
        U, V = ts.getSolution2()
    arrays = {"U": _vec(U), "V": _vec(V)}
    if run.explicit is None:
        A = U.duplicate()
        alpha2_acceleration(ts, A)
        arrays["A"] = _vec(A)
        A.destroy()
    for name, a in zip(("base_rows", "base_kin", "L_hi", "L_lo"), run.pb.state.snapshot()):
        arrays[name] = np.asarray(a)
    frames = list(res.frames)
    last_extra = bool(frames) and k % rec.every != 0 and frames[-1].time == t
    for f in ("time", "x", "v", "kinetic", "potential", "work", "dissipated", "iterations", "excess"):
        arrays["frames_" + f] = np.array([getattr(fr, f) for fr in frames])
    arrays["book_work"], arrays["book_dissipated"] = rec.book.work.copy(), rec.book.dissipated.copy()
    state = {
        "parameters": jsonable({k2: v for k2, v in run.p.items() if k2 != "petsc_options"}),
        "options": stored_options(run.prefix, run.solver.inserted_options), "prefix": run.prefix, "layout": layout_fingerprint(run.pb),
        "time": float(t), "step": int(k), "dt": float(ts.getTimeStep()), "dt0": float(run._dt0),
        "kind": run.kind, "iterations": int(rec.iterations_so_far()), "every": int(rec.every),
        "progress_every": int(rec.progress_every), "Tmax": float(rec._Tmax), "its_line": int(rec._its_line),
        "last_extra": last_extra, "steps_taken": int(res.steps_taken),
        "dt_stable": res.dt_stable, "omega_max": None if run.explicit is None else run.explicit.omega_max,
        "omega_excited": float(getattr(run, "omega_excited", 0.0) or 0.0),
        "speeds": jsonable(res.speeds), "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "cwd": os.getcwd(),  # (the folder the relative names of the parameters are relative to)
    }
    return state, arrays


def check_layout(run, state, path) -> None:
    """The layout the restart built must be the checkpoint's."""
    got, want = layout_fingerprint(run.pb), state["layout"]
    if got != want:
        raise SceneError(f"-restart {path!r}: the layout built from its scene ({got['Np']} particles, {got['Ne']} "
                         f"elements, {got['n']} unknowns) is not the checkpoint's ({want['Np']}, {want['Ne']}, "
                         f"{want['n']}, or other positions or roles)")
    if run.kind != state["kind"]:
        raise SceneError(f"-restart {path!r}: -ts_type {run.kind}, but the checkpoint's integrator is {state['kind']}; "
                         f"the integrator cannot change (allowed: -ts_type {state['kind']} or leave it out)")


def frames_of(arrays, state, frame_cls) -> list:
    """The stored frames (the interrupted run's extra last frame dropped)."""
    n = arrays["frames_time"].shape[0]
    out = []
    for i in range(n):
        out.append(frame_cls(float(arrays["frames_time"][i]), arrays["frames_x"][i].copy(),
                             arrays["frames_v"][i].copy(), arrays["frames_kinetic"][i].copy(),
                             arrays["frames_potential"][i].copy(), arrays["frames_work"][i].copy(),
                             arrays["frames_dissipated"][i].copy(), int(arrays["frames_iterations"][i]),
                             excess=arrays["frames_excess"][i].copy()))
    if state.get("last_extra") and out:
        out.pop()
    return out


class AccelerationRestore:
    """The pre-step of a restarted TSALPHA2: before its first step, the acceleration of the
    checkpoint into the TS and the step history kept (module docstring)."""

    def __init__(self, A: PETSc.Vec):
        self.A, self.done = A, False

    def __call__(self, ts):
        if not self.done:
            alpha2_acceleration(ts, self.A, restore=True)
            keep_step_history(ts)
            self.done = True



# ------------------------------------------------------------------ the restart's side
def restore_base(run) -> None:
    """The checkpoint's base state (`system.precision`) into the run's problem: no preload solve."""
    arrays = run.resume[1]
    run.pb.state.restore(tuple(arrays[k] for k in ("base_rows", "base_kin", "L_hi", "L_lo")))


def restore_state(run, U, V):
    """The checkpoint's U, V (and the packet's speeds, the load at its time) into the run."""
    state, arrays = run.resume
    U.setArray(arrays["U"])
    V.setArray(arrays["V"])
    run.result.speeds = tuple(state["speeds"]) if state["speeds"] is not None else None
    run.dp.set_time(float(state["time"]))
    return U, V


def continue_ts(run, ts, state) -> None:
    """A restart: the checkpoint's time, step number, record and (TSALPHA2) acceleration."""
    arrays = run.resume[1]
    k, t, path = int(state["step"]), float(state["time"]), run.p.get("restart", "")
    if ts.getMaxSteps() <= k or ts.getMaxTime() <= t:
        raise SceneError(f"-restart {path!r}: the checkpoint is at step {k}, t = {t:.6g} s, not before the end "
                         f"asked for (-ts_max_time {ts.getMaxTime():g}, -ts_max_steps {ts.getMaxSteps()}); "
                         "allowed: a later end (a restart continues the run, it does not shorten it)")
    _refuse_unsupported(run, f"-restart {path!r}")
    ts.setTime(float(state["time"]))
    ts.setStepNumber(int(state["step"]))
    resume_recorder(run.recorder, {**state, **arrays}, frames_of(arrays, state, Frame))
    if run.explicit is None:
        A = run.pb.create_vec()
        run._vecs.append(A)
        A.setArray(arrays["A"])
        ts.setPreStep(AccelerationRestore(A))


def resume_recorder(rec, state: dict, frames: list) -> None:
    """Continue the record of a checkpoint: its frames, accumulators and counters."""
    rec.result.frames[:] = frames
    rec.book.work[:] = state["book_work"]
    rec.book.dissipated[:] = state["book_dissipated"]
    rec.its0, rec.resumed_at = int(state["iterations"]), int(state["step"])
    rec._Tmax, rec._its_line = float(state["Tmax"]), int(state["its_line"])
    rec.result.steps_taken = int(state["steps_taken"])
    if rec.on_frame is not None:  # (the driver keeps the frames an interruption writes)
        rec.on_frame(rec.result)


def resumed(rec, t, X) -> None:
    """TSSolve's first monitor call of a restart (the checkpoint's state, not recorded again): the
    previous-step state and the energy references, as the uninterrupted run had them."""
    x, v, _ = rec._state(X)
    rec._t0 = time.perf_counter()
    rec._prev = (t, x, v)
    rec._prev_load = (t, rec.book.load_values(x))
    f0 = rec.result.frames[0]
    rec._E0 = float(f0.kinetic.sum() + f0.potential.sum())
    rec._T0 = float(f0.kinetic.sum())
    rec._Tmax = max(rec._Tmax, rec._T0)
    rec.guard.start(f0)
