"""Results files: the HDF5 layout of a static run and its XDMF companion (`results`), the frames of a
dynamic run (`frames`), a parallel run's pieces and their master of virtual datasets (`pieces`), and
the checkpoints a dynamic run is continued from (`checkpoint`), and the atomic writer they use, so
that a results file is never left half written and a failed run
never replaces a complete one.
"""

__all__ = ["atomic", "checkpoint", "frames", "pieces", "results"]
