"""The report's load path (§2.4.3) and the record a solve of it leaves: used by the static load
stepper (`mpdem_petsc.static.continuation`), by a dynamic run's static preload, by the
calibration and by the results writer.

* `load_path`: Fx first in ``steps`` increments, then Fy (and M) with Fx held.
* `StepRecord`: one accepted load step (load, state on the rank's owned rows, Newton iterations,
  reason, residual).
* `SolveResult`: the steps of a path, whether it completed, and the error that stopped it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

__all__ = ["SolveResult", "StepRecord", "load_path"]


@dataclass
class StepRecord:
    load: np.ndarray
    rows: np.ndarray  # the state on this rank's owned rows (storage order)
    iterations: int
    reason: int
    residual: float
    history: np.ndarray
    seconds: float
    note: str = ""  # e.g. why the load path starts where it does (first step only)
    jacobians: int = 0  # Jacobian evaluations (numeric factorizations) of the step, failures included
    #: owned rows → the whole logical state (the problem's `whole_state`; collective on several ranks)
    whole: Callable | None = None

    @property
    def x(self) -> np.ndarray:
        """The whole logical state of the step, made on each use (collective on several ranks:
        the readers not yet per rank)."""
        return self.rows if self.whole is None else self.whole(self.rows)


@dataclass
class SolveResult:
    steps: list[StepRecord] = field(default_factory=list)
    complete: bool = False
    error: Exception | None = None
    fx_min: float | None = None  # smallest admissible Fx, when the path had to start there


def load_path(Fx, Fy, M=0.0, steps=1):
    """Targets of the load path: Fx in ``steps`` increments, then Fy and M with Fx held."""
    steps = int(steps)
    path = [np.array([Fx * k / steps, 0.0, 0.0]) for k in range(1, steps + 1)]
    if Fy != 0.0 or M != 0.0:
        path += [np.array([Fx, Fy * k / steps, M * k / steps]) for k in range(1, steps + 1)]
    return path
