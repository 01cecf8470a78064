"""SIGINT and SIGTERM for the driver: one behaviour from the first line of `cli.driver.main` to the end.

`SignalGuard.install()` (the first thing `main` does, before PETSc is even imported) makes
both signals raise `KeyboardInterrupt` and remembers the first one, so a signal during the
imports, the scene resolution, the set-up (seconds at 10⁶ particles) or the solve ends the
same way: a message on stderr, exit code 130, the completed load steps (if any) kept beside
the results file.  Inside a SNES callback the `KeyboardInterrupt` reaches the driver as a
`PETSc.Error`; the remembered signal tells the two apart.  While the results are written,
`hold()` makes further signals only be remembered, so a file is never left half-written.
No PETSc import here.
"""

from __future__ import annotations

import signal

__all__ = ["SignalGuard", "SIGNALS"]

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class SignalGuard:
    def __init__(self):
        self.signum: int | None = None
        self._raise = True
        self._old: dict = {}

    def _handler(self, signum, frame):
        if self.signum is None:
            self.signum = signum
        if self._raise:
            raise KeyboardInterrupt

    def install(self) -> "SignalGuard":
        """Install (again: PETSc's initialization may install handlers of its own)."""
        for s in SIGNALS:
            old = signal.signal(s, self._handler)
            self._old.setdefault(s, old)
        return self

    def defer(self) -> None:
        """While a checkpointed run steps: a signal is remembered, and the run, seeing it at the
        end of its step, writes its last checkpoint and stops (`dynamic.checkpoint`)."""
        self._raise = False

    def undefer(self) -> None:
        self._raise = True

    def hold(self) -> None:
        """From now on a signal is only remembered (results being written)."""
        self._raise = False

    def restore(self) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old.clear()
