"""The one atomic writer of mpdem_petsc: a file is replaced whole or not at all.

The bytes go to a temporary file beside the target (same folder, so the rename needs no
space), written in chunks so that a full disk fails with one clean `OSError`, fsync'ed, given
the permissions of an ordinary new file (0666 & ~umask; mkstemp makes it private), and renamed
over the target with `os.replace`; the folder is fsync'ed after the rename.  On any failure the
temporary file is removed and the earlier file is untouched.  `write_atomically` is the whole
recipe for one file; the results writer (`mpdem_petsc.io.results`) uses its two halves
(`write_temp`, then `os.replace` and `fsync_dir`) to put an HDF5 file and its XDMF companion
in place together.
"""

from __future__ import annotations

import os
import tempfile

__all__ = ["fsync_dir", "write_atomically", "write_temp"]


def write_atomically(path, data) -> None:
    """``data`` (bytes, or str written as UTF-8) to ``path``, replacing it whole or not at all."""
    if isinstance(data, str):
        data = data.encode("utf-8")
    tmp = write_temp(path, data)
    try:
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
    fsync_dir(os.path.dirname(os.path.abspath(path)))


def write_temp(final, data) -> str:
    """``data`` (bytes-like) in a new temporary file beside ``final``, fsync'ed; its name."""
    folder = os.path.dirname(os.path.abspath(final))
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(final) + ".", suffix=".tmp", dir=folder)
    try:
        try:
            os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes it private; a results file is not
            view = memoryview(data)
            chunk = 1 << 26
            for i in range(0, len(view), chunk):
                part = view[i : i + chunk]
                while part:
                    n = os.write(fd, part)
                    part = part[n:]
            os.fsync(fd)
        finally:
            os.close(fd)
    except BaseException:
        os.unlink(tmp)
        raise
    return tmp


def fsync_dir(folder):
    """fsync a folder after a rename in it (ignored where the file system cannot)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems cannot sync a folder; the rename is done
    finally:
        os.close(fd)


def _umask() -> int:
    old = os.umask(0)
    os.umask(old)
    return old
