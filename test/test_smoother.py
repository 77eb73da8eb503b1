# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Fixed-interval RTS smoothing (``kew_estimator.core.smoother``, ``reduce --smooth``).

- on a linear-Gaussian toy problem with the core's interval-start update, the smoother
  equals the batch (information-form) solution over all states to 1e-9;
- across a step on which a zero-noise parameter is held, its smoothed value is constant;
- on simulated flights (also with a long gap, which resets the rates) the smoothed
  sigma is nowhere larger than the forward filter's and the time-averaged error of the
  parameters is smaller;
- the disk-backed history gives the same numbers whatever the buffer and block sizes;
- ``write_smoothed`` writes the smoothed rows in time order, every double exactly, with
  interval-weighted averages and errors against a truth;
- ``reduce --smooth`` writes smoothed.csv and a ``smoothed`` summary block and leaves
  the ICD outputs as the forward filter's.
"""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from kew_estimator.core.params import load_params
from kew_estimator.core.estimator import Estimator
from kew_estimator.apps.reduce import main as reduce_main
from kew_estimator.sim.flight import SimOptions, simulate
from kew_estimator.core.smoother import RtsSmoother
from kew_estimator.io.smoothed import write_smoothed

from helpers import sim_events

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config' / 'reference.yaml'
CHECKER = ROOT.parent / 'shared' / 'tools' / 'check_outputs.py'
PARAMS = ('x_cg', 'y_cg', 'dtheta1', 'dphi1')


# ------------------------------------------------------------------ toy problem
def toy_problem(seed: int = 3, n: int = 4, m: int = 2, steps: int = 25):
    rng = np.random.default_rng(seed)
    F = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    A = rng.standard_normal((n, n))
    Q = 0.01 * (A @ A.T + np.eye(n))
    H = rng.standard_normal((m, n))
    R = 0.05 * np.eye(m)
    m0, P0 = rng.standard_normal(n), np.eye(n)
    zs = rng.standard_normal((steps, m))
    return F, Q, H, R, m0, P0, zs


def toy_filter(sm: RtsSmoother, F, Q, H, R, m0, P0, zs, t0: float = 0.0,
               held_at=(), hold=()):
    """The core's step: update the state at the interval start, then propagate."""
    x, P = m0.copy(), P0.copy()
    n = x.size
    for k, z in enumerate(zs):
        held = np.zeros(n, dtype=bool)
        if k in held_at:
            held[list(hold)] = True
        P = decouple(P, held)
        S = H @ P @ H.T + R
        K = np.linalg.solve(S, H @ P).T
        K[held] = 0.0
        IKH = np.eye(n) - K @ H
        xs = x + K @ (z - H @ x)
        Ps = decouple(IKH @ P @ IKH.T + K @ R @ K.T, held)
        x, P = F @ xs, F @ Ps @ F.T + Q
        sm.append(t0 + k, t0 + k + 1, xs, Ps, F, x, P, held)
        sm.mark(t0 + k + 1)
    return x, P


def decouple(P, held):
    out = P.copy()
    for i in np.flatnonzero(held):
        keep = out[i, i]
        out[i, :] = 0.0
        out[:, i] = 0.0
        out[i, i] = keep
    return out


def batch_solution(F, Q, H, R, m0, P0, zs):
    """Posterior of x_0..x_N given z_k = H x_k + v_k (k < N), information form."""
    n, N = m0.size, len(zs)
    dim = (N + 1) * n
    Lam = np.zeros((dim, dim))
    eta = np.zeros(dim)
    Qi, Ri, P0i = np.linalg.inv(Q), np.linalg.inv(R), np.linalg.inv(P0)
    Lam[:n, :n] += P0i
    eta[:n] += P0i @ m0
    for k in range(N):
        a, b = slice(k * n, (k + 1) * n), slice((k + 1) * n, (k + 2) * n)
        Lam[a, a] += F.T @ Qi @ F + H.T @ Ri @ H
        Lam[a, b] -= F.T @ Qi
        Lam[b, a] -= Qi @ F
        Lam[b, b] += Qi
        eta[a] += H.T @ Ri @ zs[k]
    cov = np.linalg.inv(Lam)
    mean = cov @ eta
    return mean.reshape(N + 1, n), [cov[k * n:(k + 1) * n, k * n:(k + 1) * n]
                                    for k in range(N + 1)]


def smoothed_forward(sm: RtsSmoother):
    return list(reversed(list(sm.smooth())))


@pytest.mark.parametrize('buffer, block', [(1024, 4096), (1, 1), (4, 3)])
def test_toy_equals_batch_solution(buffer, block, tmp_path):
    F, Q, H, R, m0, P0, zs = toy_problem()
    sm = RtsSmoother([f's{i}' for i in range(m0.size)], tmp_path, buffer=buffer)
    toy_filter(sm, F, Q, H, R, m0, P0, zs)
    rows = list(reversed(list(sm.smooth(block=block))))
    mean, covs = batch_solution(F, Q, H, R, m0, P0, zs)
    assert len(rows) == len(zs)
    for k, row in enumerate(rows):
        assert row.t == k + 1
        np.testing.assert_allclose(row.x, mean[k + 1], rtol=0, atol=1e-9)
        np.testing.assert_allclose(row.P, covs[k + 1], rtol=0, atol=1e-9)
    sm.close()
    assert not list(tmp_path.iterdir())          # the history file was never linked


def test_toy_restart_is_an_independent_segment(tmp_path):
    F, Q, H, R, m0, P0, zs = toy_problem(steps=12)
    F2, Q2, H2, R2, m02, P02, zs2 = toy_problem(seed=5, steps=9)
    both = RtsSmoother(['a', 'b', 'c', 'd'], tmp_path)
    toy_filter(both, F, Q, H, R, m0, P0, zs, t0=100.0)
    toy_filter(both, F2, Q2, H2, R2, m02, P02, zs2, t0=0.0)     # clock went back
    one = RtsSmoother(['a', 'b', 'c', 'd'], tmp_path)
    toy_filter(one, F, Q, H, R, m0, P0, zs, t0=100.0)
    two = RtsSmoother(['a', 'b', 'c', 'd'], tmp_path)
    toy_filter(two, F2, Q2, H2, R2, m02, P02, zs2, t0=0.0)
    got = smoothed_forward(both)
    want = smoothed_forward(one) + smoothed_forward(two)
    assert [r.t for r in got] == [r.t for r in want]
    for g, w in zip(got, want):
        np.testing.assert_array_equal(g.x, w.x)
        np.testing.assert_array_equal(g.P, w.P)


def test_held_zero_noise_parameter_is_constant_across_held_steps(tmp_path):
    F, Q, H, R, m0, P0, zs = toy_problem(steps=30)
    # state 3 a constant parameter acting on the others; held on steps 10..19
    F[3, :] = 0.0
    F[3, 3] = 1.0
    Q[3, :] = 0.0
    Q[:, 3] = 0.0
    sm = RtsSmoother(['a', 'b', 'c', 'd'], tmp_path)
    toy_filter(sm, F, Q, H, R, m0, P0, zs, held_at=range(10, 20), hold=(3,))
    rows = smoothed_forward(sm)
    vals = [r.x[3] for r in rows]                # at t = 1..30
    # the transition of step k runs over [k, k + 1]: held on k = 10..19
    for k in range(10, 20):
        assert vals[k] == pytest.approx(vals[k - 1], abs=1e-12), k
    for r in rows:
        assert np.all(np.diagonal(r.P) <= np.diagonal(r.P_forward) * (1 + 1e-12))


def test_non_finite_transition_is_dropped(tmp_path):
    F, Q, H, R, m0, P0, zs = toy_problem(steps=6)
    sm = RtsSmoother(['a', 'b', 'c', 'd'], tmp_path)
    x, P = toy_filter(sm, F, Q, H, R, m0, P0, zs)
    bad = np.full(4, np.nan)
    sm.append(6.0, 7.0, bad, P, F, bad, P, np.zeros(4, dtype=bool))
    sm.mark(7.0)
    rows = smoothed_forward(sm)
    assert [r.t for r in rows] == [1, 2, 3, 4, 5, 6]
    np.testing.assert_array_equal(rows[-1].x, x)


def test_write_smoothed_to_a_path(tmp_path):
    F, Q, H, R, m0, P0, zs = toy_problem(steps=7)
    names = ['a', 'b', 'c', 'd']
    sm = RtsSmoother(names, tmp_path)
    toy_filter(sm, F, Q, H, R, m0, P0, zs)
    rows = smoothed_forward(sm)
    path = tmp_path / 'out.csv'
    truth = {'a': 0.5, 'c': -1.0}
    block = write_smoothed(sm, path=path, truth=truth)
    sm.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['out.csv']   # nothing else left
    got = read_csv(path)
    assert list(got[0]) == ['t', *names, *(f'sigma_{s}' for s in names)]
    assert [float(r['t']) for r in got] == [r.t for r in rows]
    for r, row in zip(got, rows):
        assert [float(r[s]) for s in names] == row.x.tolist()
        assert [float(r[f'sigma_{s}']) for s in names] == np.sqrt(np.diagonal(row.P)).tolist()
    w = np.array([r.dt for r in rows])
    xs = np.array([r.x for r in rows])
    xf = np.array([r.x_forward for r in rows])
    assert block['file'] == 'smoothed.csv' and block['records'] == len(rows) == 7
    assert block['t_start'] == rows[0].t and list(block['start'].values()) == rows[0].x.tolist()
    np.testing.assert_allclose(list(block['time_average'].values()), w @ xs / w.sum(),
                               rtol=1e-12)
    np.testing.assert_allclose(list(block['forward_time_average'].values()),
                               w @ xf / w.sum(), rtol=1e-12)
    assert list(block['errors_time_average']) == ['a', 'c']
    assert block['errors_time_average']['c'] == pytest.approx(
        w @ np.abs(xs[:, 2] + 1.0) / w.sum(), rel=1e-12)
    assert block['forward_errors_time_average']['a'] == pytest.approx(
        w @ np.abs(xf[:, 0] - 0.5) / w.sum(), rel=1e-12)


# ------------------------------------------------------------------ simulated flights
def smooth_flight(params, events, tmp_path):
    est = Estimator(params)
    sm = RtsSmoother(est.state_names, tmp_path, resets=est.stats.resets)
    est.history = sm.append
    n = 0
    for ev in events:
        rec = est.process(ev)
        if rec is not None:
            sm.mark(rec.t)
            n += 1
    rows = smoothed_forward(sm)
    sm.close()
    assert len(rows) == n == est.stats.processed
    return est, rows


def check_flight(params, rows, truth):
    idx = [params.state_names.index(s) for s in PARAMS]
    tv = np.array([truth[s] for s in PARAMS])
    worst = max(float(np.max(np.sqrt(np.diagonal(r.P) / np.diagonal(r.P_forward))))
                for r in rows)
    assert worst <= 1.0 + 1e-9, worst
    # in the matrix sense too, on the states the smoother estimates (not the considered)
    sub = [i for i in range(len(params.state_names))
           if any(r.x[i] != r.x_forward[i] for r in rows)]
    ss = np.ix_(sub, sub)
    for r in rows:
        sc = np.sqrt(np.diagonal(r.P_forward)[sub])
        gap = (r.P_forward[ss] - r.P[ss]) / np.outer(sc, sc)
        assert np.linalg.eigvalsh(gap).min() >= -1e-9, r.t
    w = np.array([r.dt for r in rows])
    e_s = np.array([np.abs((r.x[idx] - tv) / tv) for r in rows])
    e_f = np.array([np.abs((r.x_forward[idx] - tv) / tv) for r in rows])
    avg_s, avg_f = w @ e_s / w.sum(), w @ e_f / w.sum()
    assert avg_s.mean() < avg_f.mean(), (avg_s, avg_f)
    return avg_s, avg_f


@pytest.mark.parametrize('seed', [1, 2])
def test_flight_sigma_never_larger_and_error_smaller(seed, tmp_path):
    params = load_params(CONFIG)
    res = simulate(params, SimOptions.for_case('2', duration=3.0, seed=seed))
    est, rows = smooth_flight(params, sim_events(res), tmp_path)
    check_flight(params, rows, res.truth.states())
    # the last record is the forward filter's last state
    np.testing.assert_array_equal(rows[-1].x, rows[-1].x_forward)
    # held parameters barely move across held steps (only their process noise lets them)
    for name in PARAMS:
        i = params.state_names.index(name)
        steps = np.abs(np.diff([r.x[i] for r in rows]))
        sig = np.array([np.sqrt(r.P[i, i]) for r in rows[1:]])
        assert np.median(steps / sig) < 0.05, name


def test_flight_with_long_gap_resets_rates(tmp_path):
    params = load_params(CONFIG)
    res = simulate(params, SimOptions.for_case('2', duration=3.0, seed=4))
    events = sim_events(res)
    t_first = events[0].t
    gap = 2 * params.filter.max_gap
    kept = [ev for ev in events
            if not (hasattr(ev, 'rate') and 1.0 < ev.t - t_first < 1.0 + gap)]
    est, rows = smooth_flight(params, kept, tmp_path)
    assert any(reason == 'gap' for _, reason in est.stats.resets)
    check_flight(params, rows, res.truth.states())


# ------------------------------------------------------------------ reduce --smooth
def read_csv(path: Path):
    with path.open(newline='') as f:
        rows = list(csv.DictReader(f))
    return rows


def test_reduce_smooth_outputs(tmp_path):
    bag = ROOT / 'bags' / 'case2'
    plain, smooth = tmp_path / 'plain', tmp_path / 'smooth'
    args = ['--params', str(CONFIG), '--quiet', '--no-progress']
    assert reduce_main([str(bag), '--out', str(plain), *args]) == 0
    assert reduce_main([str(bag), '--out', str(smooth), '--smooth', *args]) == 0
    assert sorted(p.name for p in smooth.iterdir()) == [
        'estimates.csv', 'estimates.mcap', 'smoothed.csv', 'summary.json']
    s_plain = json.loads((plain / 'summary.json').read_text())
    s_smooth = json.loads((smooth / 'summary.json').read_text())
    for key in ('final', 'sigma', 'samples'):
        assert s_smooth[key] == s_plain[key], key
    block = s_smooth['smoothed']
    names = s_smooth['states']
    for key in ('start', 'sigma_start', 'time_average', 'sigma_time_average',
                'forward_time_average', 'forward_sigma_time_average'):
        assert list(block[key]) == names, key
    assert block['file'] == 'smoothed.csv'
    assert block['records'] == s_smooth['samples']['processed']
    for name in PARAMS:                           # the shipped bags come with truth
        assert block['errors_time_average'][name] < \
            1.5 * block['forward_errors_time_average'][name]
        assert block['sigma_time_average'][name] <= block['forward_sigma_time_average'][name]
    est_rows = read_csv(smooth / 'estimates.csv')
    sm_rows = read_csv(smooth / 'smoothed.csv')
    assert list(sm_rows[0]) == ['t', *names, *(f'sigma_{s}' for s in names)]
    assert len(sm_rows) == len(est_rows)
    assert [r['t'] for r in sm_rows] == [r['t'] for r in est_rows]
    for s in names:
        sig_s = np.array([float(r[f'sigma_{s}']) for r in sm_rows])
        sig_f = np.array([float(r[f'sigma_{s}']) for r in est_rows])
        assert np.all(sig_s <= sig_f * (1 + 1e-9) + 1e-15), s
    # at the last record the smoothed estimate is the forward one, and both files
    # carry every double exactly
    for s in names:
        assert sm_rows[-1][s] == est_rows[-1][s], s
        assert sm_rows[-1][f'sigma_{s}'] == est_rows[-1][f'sigma_{s}'], s
    if CHECKER.is_file():
        done = subprocess.run([sys.executable, str(CHECKER), str(smooth)],
                              capture_output=True, text=True)
        assert done.returncode == 0, done.stdout + done.stderr
