# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""Compiled and plain-Python kernels are one implementation: they must agree."""
import subprocess
import sys
from pathlib import Path

import numpy as np

from helpers import python_env, REPO

SCRIPT = r'''
import numpy as np
from helpers import self_flight
from kew_estimator.core.params import load_params
from kew_estimator.core.estimator import Estimator
p = load_params({config!r})
est = Estimator(p)
recs = [r for r in (est.process(e) for e in self_flight(p, duration=0.6, seed=2, noise=True))
        if r is not None]
np.save({out!r}, np.array([np.concatenate([r.x, r.P.ravel()]) for r in recs]))
'''


def _run(tmp_path: Path, no_jit: bool) -> np.ndarray:
    out = tmp_path / ('plain.npy' if no_jit else 'jit.npy')
    env = python_env(KEW_NO_JIT='1' if no_jit else '0')
    code = SCRIPT.format(config=str(REPO / 'config' / 'reference.yaml'), out=str(out))
    subprocess.run([sys.executable, '-c', code], check=True, env=env, timeout=600)
    return np.load(out)


def test_compiled_and_plain_python_agree(tmp_path):
    from kew_estimator.core import _jit
    plain = _run(tmp_path, no_jit=True)
    compiled = _run(tmp_path, no_jit=False)
    assert plain.shape == compiled.shape and plain.shape[0] > 50
    np.testing.assert_allclose(compiled, plain, rtol=1e-9, atol=1e-13)
    assert _jit.ENABLED, 'numba is a pinned dependency: the kernels should be compiled'


def test_caches_are_dropped_when_any_kernel_module_changes(tmp_path):
    """A cached step holds the model it was compiled with: an edit of model.py drops it."""
    from kew_estimator.core import _jit
    pkg = tmp_path / 'pkg'
    pkg.mkdir()
    src = Path(_jit.__file__).parent.parent
    for path in _jit.kernel_modules(src):
        rel = path.relative_to(src)
        (pkg / rel).parent.mkdir(parents=True, exist_ok=True)
        (pkg / rel).write_bytes(path.read_bytes())
    cache = pkg / 'core' / '__pycache__'
    cache.mkdir()
    (cache / 'estimator._step-1.py311.nbi').write_bytes(b'index')
    (cache / 'estimator._step-1.py311.1.nbc').write_bytes(b'code')
    (cache / 'other.pyc').write_bytes(b'bytecode')
    assert _jit.drop_stale_caches(pkg)           # no digest yet: dropped
    assert sorted(f.name for f in cache.iterdir()) == ['other.pyc']
    assert (pkg / '__pycache__' / 'kernels.sha256').exists()
    (cache / 'estimator._step-1.py311.nbi').write_bytes(b'index')
    assert not _jit.drop_stale_caches(pkg)       # unchanged sources: kept
    assert (cache / 'estimator._step-1.py311.nbi').exists()
    (pkg / 'core' / 'model.py').write_text((pkg / 'core' / 'model.py').read_text()
                                           + '\n# edited\n')
    assert _jit.drop_stale_caches(pkg)           # another file than the kernel's own
    assert not (cache / 'estimator._step-1.py311.nbi').exists()
