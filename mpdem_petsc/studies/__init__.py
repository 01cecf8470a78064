"""Studies built on `mpdem_petsc.simulation`: the calibration of the continuum against the string
(`studies.fitting`, with its misfit in `fitting`), the coupled model against the all-particle truth
(`studies.truth`), and the wave benchmark's measurement (`waves`) with its sharp-interface baseline
(`studies.sharp`).
"""

__all__ = ["calibration", "fitting", "sharp", "truth", "waves"]
