"""Checkpoints of a static run and its restart with further load stages (issue 23; DY-32's static
counterpart, decision IO-13).

A static checkpoint (`io.checkpoint`, kind "static") holds, after every ``-checkpoint_every k``
accepted load steps and at the end of the path: the resolved parameters and PETSc options, the
layout's fingerprint, the base state of `system.precision` (`IncrementalState.snapshot`: the
accepted state is the base, its increment zero) and the record of every accepted step (load,
state rows, iterations, reason, residual, Newton history, seconds, Jacobians, note).  A restart
restores the base and the steps and follows the rest of its load path from the last accepted
load (`io.checkpoint.remaining_path`): the same path's remaining targets, or, with another ``Fy`` / ``M`` /
``load_steps``, the new path's targets beyond the stored load (its transverse load must be on
the new one's line).  A run to Fy = 5 kN restarted to 10 kN ends at the direct run's answer to
the solver's tolerance (tests/static/test_static_checkpoint.py).
"""

from __future__ import annotations

import os
from contextlib import contextmanager

import numpy as np

from mpdem_petsc.errors import SceneError
from mpdem_petsc.io.checkpoint import (jsonable, layout_fingerprint, signals_deferred, stored_options,
                                       write_checkpoint)
from mpdem_petsc.solvers.loadpath import StepRecord

__all__ = ["StaticCheckpointer", "deferred_static_signals", "restored_steps"]


class StaticCheckpointer:
    """Writes a static run's checkpoints (module docstring) from its accepted steps: every
    ``every`` steps, at the end, and before a signal ends the run (``signals``: the driver's
    `cli.signals.SignalGuard`, whose signals wait for the end of the load step,
    `deferred_static_signals`)."""

    def __init__(self, solver, p: dict, path: str, every: int, signals=None):
        self.solver, self.p, self.path, self.every, self.signals = solver, p, path, int(every), signals
        self.written_at = None

    def pending_signal(self) -> bool:
        s = self.signals
        hit = s is not None and s.signum is not None
        pb = self.solver.problem
        return bool(pb.comm.tompi4py().allreduce(hit)) if pb.mpisize > 1 else hit

    def after_step(self, result, final: bool = False) -> None:
        k = len(result.steps)
        signal = not final and self.pending_signal()
        if k and self.written_at != k and (final or signal or (self.every and k % self.every == 0)):
            self.write(result)
        if signal:
            raise KeyboardInterrupt  # (the driver knows the signal: exit 130, the steps so far kept)

    def write(self, result) -> int:
        pb = self.solver.problem
        steps = result.steps
        arrays = dict(zip(("base_rows", "base_kin", "L_hi", "L_lo"), (np.asarray(a) for a in pb.state.snapshot())))
        arrays["steps_load"] = np.array([s.load for s in steps], dtype=float).reshape(-1, 3)
        arrays["steps_rows"] = np.array([s.rows for s in steps], dtype=float).reshape(len(steps), -1)
        for name in ("iterations", "reason", "jacobians"):
            arrays["steps_" + name] = np.array([getattr(s, name) for s in steps], dtype=np.int64)
        arrays["steps_residual"] = np.array([s.residual for s in steps], dtype=float)
        arrays["steps_seconds"] = np.array([s.seconds for s in steps], dtype=float)
        hist = [np.asarray(s.history, dtype=float).ravel() for s in steps]
        arrays["steps_history"] = np.concatenate(hist) if hist else np.zeros(0)
        arrays["steps_history_len"] = np.array([h.size for h in hist], dtype=np.int64)
        state = {"parameters": jsonable({k: v for k, v in self.p.items() if k != "petsc_options"}),
                 "options": stored_options(self.solver.prefix, self.solver.inserted_options),
                 "layout": layout_fingerprint(pb), "notes": [s.note for s in steps],
                 "fx_min": result.fx_min, "cwd": os.getcwd()}
        self.written_at = len(steps)
        return write_checkpoint(self.path, "static", self.p.get("scene", ""), state, arrays,
                                comm=pb.comm.tompi4py() if pb.mpisize > 1 else None)


@contextmanager
def deferred_static_signals(checkpointer):
    """While a checkpointed static run steps, a signal waits for the end of the load step, whose
    checkpoint is then written (`StaticCheckpointer.after_step`); a step that fails instead ends
    the run as it would have (the driver still exits 130, its signal remembered)."""
    with signals_deferred(checkpointer.signals if checkpointer is not None else None):
        yield


def restored_steps(pb, state, arrays) -> list:
    """The checkpoint's base into ``pb`` and its accepted steps (`StepRecord` objects)."""
    if layout_fingerprint(pb) != state["layout"]:
        raise SceneError(f"-restart {state.get('path', '')!r}: the layout built from its scene is not the checkpoint's")
    pb.state.restore(tuple(arrays[k] for k in ("base_rows", "base_kin", "L_hi", "L_lo")))
    ends = np.cumsum(arrays["steps_history_len"])
    out = []
    for i in range(arrays["steps_load"].shape[0]):
        h = arrays["steps_history"][ends[i] - arrays["steps_history_len"][i] : ends[i]]
        out.append(StepRecord(arrays["steps_load"][i].copy(), arrays["steps_rows"][i].copy(),
                              int(arrays["steps_iterations"][i]), int(arrays["steps_reason"][i]),
                              float(arrays["steps_residual"][i]), h.copy(), float(arrays["steps_seconds"][i]),
                              note=state["notes"][i], jacobians=int(arrays["steps_jacobians"][i]),
                              whole=pb.state.owned.whole))
    return out
