"""Results files: the HDF5 layout of a static run and its XDMF companion (`results`), the frames of a
dynamic run (`frames`), and the atomic writer both use, so that a results file is never left half
written and a failed run never replaces a complete one.
"""

__all__ = ["atomic", "frames", "results"]
