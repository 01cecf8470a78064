"""A driver whose set-up is replaced by an exit (99): what the option checks do before any
set-up, for tests in any folder."""

_PROBE = """
import sys
import petsc4py
petsc4py.init(["probe"] + sys.argv[1:] + ["-options_left", "0"])
import mpdem_petsc.simulation as s
def setup(*a, **k):
    sys.stderr.write("SETUP REACHED\\n"); sys.exit(99)
s.build_runs = setup
from mpdem_petsc.cli.driver import main
sys.exit(main(sys.argv[1:]))
"""
