"""Test-suite set-up: the independent references beside this file (`dense`, `eq122`,
`mechanics`, `spike_apply`, `paths`, `probes`) are importable from every test folder.  The folders mirror
the package's layers (tests/model/ for mpdem_petsc/model/, ...)."""

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
if HERE not in sys.path:
    sys.path.insert(0, HERE)
