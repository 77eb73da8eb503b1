# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Optional compilation of the numeric kernels with numba.

The kernels are ordinary Python/numpy functions written so that numba can compile them;
:func:`jit` compiles them when numba is importable and ``KEW_NO_JIT`` is not set, and
otherwise returns them unchanged. Either way there is one implementation: compiled or
not, the same code runs (``test_jit.py`` checks they agree). Compiled code is cached
beside the sources, so only the first run after an install pays the compilation.
"""
from __future__ import annotations

import os
from typing import Callable, TypeVar

F = TypeVar('F', bound=Callable)

ENABLED = False
if os.environ.get('KEW_NO_JIT', '') in ('', '0'):
    try:
        import numba
        ENABLED = True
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
