"""``python -m mpdem_petsc [calibrate|truth|plot] ...``: the driver, or one of the tools.

    python -m mpdem_petsc -scene fig9 ...        the driver (`mpdem_petsc.cli.driver`, ``mpdem-petsc``)
    python -m mpdem_petsc calibrate ...          `mpdem_petsc.cli.calibrate` (``mpdem-calibrate``)
    python -m mpdem_petsc truth ...              `mpdem_petsc.cli.truth` (``mpdem-truth``)
    python -m mpdem_petsc plot FILE.h5 ...       `mpdem_petsc.plot.command` (``mpdem-plot``)
"""

import sys

from mpdem_petsc.cli import calibrate, driver, truth
from mpdem_petsc.plot import command as plot

TOOLS = {"calibrate": calibrate.main, "truth": truth.main, "plot": plot.main}


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in TOOLS:
        return TOOLS[argv[0]](argv[1:])
    return driver.main(argv)


if __name__ == "__main__":
    sys.exit(main())
