# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
An output folder whose contents are replaced as one set.

A reduction writes ``estimates.csv``, ``estimates.mcap``, ``summary.json`` (and
``smoothed.csv``) into a staging folder beside the output folder, then swaps the two
(one ``renameat2(RENAME_EXCHANGE)`` where Linux has it, else two renames). A process
killed at any moment leaves either the old set or the new one, never a mix, and a
later run removes what a killed one left (staging folders whose process is gone).
Files in the output folder that are not a reduction's (a user's notes) are carried over
into the new set; the files of the previous set that this run does not write (a
``smoothed.csv`` of a run with ``--smooth``, the report of the previous outputs) go with
the old set.
"""
from __future__ import annotations

import ctypes
import errno
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Optional

#: what a reduction writes into its folder, and what belongs to that set
SET_NAMES = frozenset({'estimates.csv', 'estimates.mcap', 'summary.json', 'smoothed.csv',
                       'report.html', 'report'})
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _renameat2() -> Optional[Any]:
    """Return glibc's ``renameat2`` (None where it is missing)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                   ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


_RENAMEAT2 = _renameat2()


def exchange(a: Path, b: Path) -> bool:
    """
    Swap two directory entries in one step; whether the system could.

    Parameters
    ----------
    a, b : Path
        Both exist, on one filesystem.

    Returns
    -------
    bool
        False where the exchange is not supported (nothing changed).
    """
    if _RENAMEAT2 is None:
        return False
    rc = _RENAMEAT2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EPERM):
        return False
    raise OSError(err, os.strerror(err), str(b))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class OutputFolder:
    """
    Stage a set of output files and swap them in as one.

    Parameters
    ----------
    final : Path
        The output folder (made if missing).

    Attributes
    ----------
    staging : Path
        Where the files are written until :meth:`commit`.
    """

    def __init__(self, final: Path) -> None:
        self.final = Path(final)
        self.final.mkdir(parents=True, exist_ok=True)
        self._prefix = f'.{self.final.name}.'
        self.clean_stale()
        self.staging = Path(tempfile.mkdtemp(prefix=f'{self._prefix}{os.getpid()}.',
                                             suffix='.partial', dir=self.final.parent))

    def clean_stale(self) -> list[Path]:
        """Remove the staging folders of runs whose process is gone; return them."""
        removed = []
        for p in [*self.final.parent.glob(f'{self._prefix}*.partial'),
                  *self.final.parent.glob(f'{self._prefix}*.old')]:
            try:
                pid = int(p.name[len(self._prefix):].split('.', 1)[0])
            except ValueError:
                continue
            if pid != os.getpid() and not _alive(pid):
                shutil.rmtree(p, ignore_errors=True)
                removed.append(p)
        return removed

    def commit(self) -> None:
        """Swap the staged set in; the previous set is removed."""
        for entry in list(self.final.iterdir()):
            if entry.name not in SET_NAMES and not (self.staging / entry.name).exists():
                os.replace(entry, self.staging / entry.name)    # a user's file: kept
        if not exchange(self.staging, self.final):
            old = self.staging.with_suffix('.old')
            os.replace(self.final, old)
            os.replace(self.staging, self.final)
            self.staging = old
        self._sync_parent()
        shutil.rmtree(self.staging, ignore_errors=True)

    def abort(self) -> None:
        """Remove the staged files; the output folder stays as it was."""
        shutil.rmtree(self.staging, ignore_errors=True)

    def _sync_parent(self) -> None:
        try:
            fd = os.open(self.final.parent, os.O_RDONLY)
        except OSError:
            return
        try:
            os.fsync(fd)
        except OSError:
            pass
        finally:
            os.close(fd)
