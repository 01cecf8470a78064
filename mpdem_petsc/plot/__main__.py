"""``python -m mpdem_petsc.plot FILE.h5 ...``: `mpdem_petsc.plot.command.main`."""

import sys

from mpdem_petsc.plot.command import main

sys.exit(main())
