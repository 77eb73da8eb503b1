# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Optional compilation of the numeric kernels with numba.

The kernels are ordinary Python/numpy functions written so that numba can compile them;
:func:`jit` compiles them when numba is importable and ``KEW_NO_JIT`` is not set, and
otherwise returns them unchanged. Either way there is one implementation: compiled or
not, the same code runs (``test_jit.py`` checks they agree). Compiled code is cached
beside the sources, so only the first run after an install pays the compilation.

numba checks a cached kernel against its own source file only, while a compiled kernel
holds the code of the kernels it calls from other files: after an edit of
``model.py`` alone, ``estimator.py``'s cached step would go on running the old model.
So the caches of this package are dropped whenever any file with kernels changes
(:func:`drop_stale_caches`, on import).
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Callable, TypeVar

F = TypeVar('F', bound=Callable)

#: the modules that define compiled kernels (each imports :func:`jit` from here), relative
#: to the package folder
KERNEL_MODULES = ('core/_jit.py', 'core/diagnostics.py', 'core/ekf.py', 'core/estimator.py',
                  'core/model.py', 'core/valve.py')
_HERE = Path(__file__).resolve().parent.parent


def drop_stale_caches(package: Path = _HERE) -> bool:
    """
    Delete the package's numba caches when a kernel module differs from when they were made.

    The digest of :data:`KERNEL_MODULES` is kept in ``__pycache__/kernels.sha256``.
    Nothing fails when the folder cannot be written (the caches stay as they are).

    Parameters
    ----------
    package : Path
        The package folder.

    Returns
    -------
    bool
        Whether caches were dropped.
    """
    digest = hashlib.sha256()
    for name in KERNEL_MODULES:
        try:
            digest.update((package / name).read_bytes())
        except OSError:
            digest.update(name.encode())
    caches = sorted({(package / name).parent / '__pycache__' for name in KERNEL_MODULES})
    stamp = package / 'core' / '__pycache__' / 'kernels.sha256'
    try:
        if stamp.read_text() == digest.hexdigest():
            return False
    except OSError:
        pass
    try:
        for cache in caches:
            cache.mkdir(exist_ok=True)
            for f in list(cache.glob('*.nbi')) + list(cache.glob('*.nbc')):
                f.unlink(missing_ok=True)
        stamp.write_text(digest.hexdigest())
    except OSError:
        return False
    return True


ENABLED = False
if os.environ.get('KEW_NO_JIT', '') in ('', '0'):
    try:
        import numba
        ENABLED = True
        drop_stale_caches()
    except ImportError:  # pragma: no cover - numba is a pinned dependency
        pass


def jit(fn: F) -> F:
    """
    Compile ``fn`` in nopython mode when numba is available, else return it as is.

    Parameters
    ----------
    fn : callable
        A numba-compatible function.

    Returns
    -------
    callable
        The compiled dispatcher, or ``fn``. ``getattr(result, 'py_func', result)`` is
        always the plain Python function.
    """
    if not ENABLED:
        return fn
    return numba.njit(cache=True, nogil=True)(fn)


def py(fn: Callable) -> Callable:
    """Return the plain Python function behind a possibly compiled kernel."""
    return getattr(fn, 'py_func', fn)
