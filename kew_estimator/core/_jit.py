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
from typing import Callable, cast, TypeVar

F = TypeVar('F', bound=Callable)

_HERE = Path(__file__).resolve().parent.parent


def kernel_modules(package: Path = _HERE) -> list[Path]:
    """
    Return the package's modules that define compiled kernels (with ``@jit``).

    Parameters
    ----------
    package : Path
        The package folder.

    Returns
    -------
    list of Path
        Sorted; this module first.
    """
    found = sorted(p for p in package.rglob('*.py')
                   if p.name != '_jit.py' and '@jit' in p.read_text(errors='replace'))
    return sorted(package.rglob('_jit.py')) + found


def drop_stale_caches(package: Path = _HERE) -> bool:
    """
    Delete the package's numba caches when a kernel module differs from when they were made.

    The digest of :func:`kernel_modules` is kept in the package's
    ``__pycache__/kernels.sha256``.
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
    modules = kernel_modules(package)
    for path in modules:
        digest.update(str(path.relative_to(package)).encode())
        try:
            digest.update(path.read_bytes())
        except OSError:
            pass
    caches = sorted({path.parent / '__pycache__' for path in modules})
    stamp = package / '__pycache__' / 'kernels.sha256'
    try:
        if stamp.read_text() == digest.hexdigest():
            return False
    except OSError:
        pass
    try:
        stamp.parent.mkdir(exist_ok=True)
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
    return cast(F, numba.njit(cache=True, nogil=True)(fn))


def py(fn: Callable) -> Callable:
    """Return the plain Python function behind a possibly compiled kernel."""
    return getattr(fn, 'py_func', fn)
