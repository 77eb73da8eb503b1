# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
Property and fuzz tests: no message, however bad, crashes the estimator or goes uncounted.

The adapters get duck-typed messages with random floats (NaN, infinities, 1e308,
subnormals, huge integers, strings), empty and mismatched arrays and random names. The
core is then driven through the same adapters, reorder buffer and guard the node and
the reducer use, with a shipped flight mutated by random faults (well over 10,000
messages in all): every IRU message must end up processed or counted as rejected by
reason, and the covariance must stay symmetric positive definite. Finally the node
itself, in a subprocess on a private DDS domain, is fed 10,000 good and bad messages
and must still be estimating afterwards. Parameter files get the same treatment: random
YAML trees in place of keys and sections, aliases, huge and tiny numbers, wrong types,
and the bombs of issue 22 through ``reduce``, ``monitor``, ``simulate`` and the node.
"""
from __future__ import annotations

import math
import os
import signal
import time
from collections import Counter
from pathlib import Path
from types import SimpleNamespace as NS
from typing import Any, Optional

import numpy as np
import pytest
import yaml
from hypothesis import given, HealthCheck, settings, strategies as st

from kew_estimator.io.bagio import InputBag
from kew_estimator.core.params import load_params, VALVE_NAMES
from kew_estimator.core.events import IruSample, ValveCommand
from kew_estimator.core.ordering import clock_jump_threshold, CoreGuard, ReorderBuffer
from msg_adapters import AdapterError, imu_to_event, joint_state_to_event

from test_node import (kew_cmd, latest_status, NodeProcess, Probe,  # noqa: F401
                       ros_env, T0, TIMEOUT, write_params)
from test_config import bombs, REFERENCE

from kew_estimator.core import params as P

REPO = Path(__file__).resolve().parents[1]
PARAMS = load_params(REPO / 'config' / 'reference.yaml')
ADAPTER_REASONS = {'malformed', 'valve_length_mismatch', 'implausible'}
NS_PER_S = 1_000_000_000

NASTY = [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, 1e155, -0.0, 1e6, 1e3]
floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(NASTY),
                   st.floats(-1.0, 1.0))
numbers = st.one_of(floats, st.integers(-10 ** 30, 10 ** 30), st.just(10 ** 400))
junk = st.one_of(st.none(), st.text(max_size=3), st.just(b'\x00'), st.just([1.0]))


def _stamp(sec: Any, nanosec: Any) -> NS:
    return NS(stamp=NS(sec=sec, nanosec=nanosec), frame_id='kew_iru')


def duck_imu(t: float, rate, accel, gcov=None, acov=None) -> NS:
    """A duck-typed ``sensor_msgs/Imu`` stamped ``t``."""
    ns = int(round(t * NS_PER_S))
    return NS(header=_stamp(ns // NS_PER_S, ns % NS_PER_S),
              angular_velocity=NS(x=rate[0], y=rate[1], z=rate[2]),
              linear_acceleration=NS(x=accel[0], y=accel[1], z=accel[2]),
              angular_velocity_covariance=[0.0] * 9 if gcov is None else gcov,
              linear_acceleration_covariance=[0.0] * 9 if acov is None else acov,
              orientation_covariance=[-1.0] + [0.0] * 8)


def duck_joint_state(t: float, names, positions) -> NS:
    """A duck-typed ``sensor_msgs/JointState`` stamped ``t``."""
    ns = int(round(t * NS_PER_S))
    return NS(header=_stamp(ns // NS_PER_S, ns % NS_PER_S), name=names, position=positions,
              velocity=[], effort=[])


# --- adapters alone ------------------------------------------------------------------------

@settings(max_examples=400, deadline=None)
@given(sec=st.one_of(st.integers(-2 ** 40, 2 ** 40), floats, junk),
       nanosec=st.one_of(st.integers(-10, 2 * NS_PER_S), floats),
       rate=st.lists(numbers, min_size=3, max_size=3),
       accel=st.lists(numbers, min_size=3, max_size=3),
       gcov=st.one_of(st.lists(numbers, max_size=12), junk),
       acov=st.one_of(st.lists(floats, min_size=9, max_size=9), st.just([1e308] * 9)),
       drop=st.sampled_from(['', 'header', 'angular_velocity', 'linear_acceleration',
                             'angular_velocity_covariance']))
def test_imu_adapter_converts_or_says_why(sec, nanosec, rate, accel, gcov, acov, drop):
    """Any Imu-like object becomes an IruSample or an AdapterError with a known reason."""
    msg = duck_imu(0.0, rate, accel, gcov, acov)
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    if drop:
        delattr(msg, drop)
    notes: Counter = Counter()
    try:
        ev = imu_to_event(msg, receipt=1.0, notes=notes)
    except AdapterError as exc:
        assert exc.reason in ADAPTER_REASONS, exc
        return
    assert isinstance(ev, IruSample) and isinstance(ev.t, float)
    assert all(isinstance(v, float) for v in ev.rate + ev.accel)
    for var in (ev.gyro_var, ev.accel_var):
        assert var is None or (len(var) == 3 and all(0.0 < v <= 1e6 for v in var))
    assert set(notes) <= {'bad_gyro_covariance', 'bad_accel_covariance'}


@settings(max_examples=400, deadline=None)
@given(sec=st.one_of(st.integers(-2 ** 31, 2 ** 31), floats, junk),
       names=st.one_of(st.lists(st.one_of(st.sampled_from(VALVE_NAMES), st.text(max_size=6),
                                          st.integers(), st.none()), max_size=10), junk),
       positions=st.one_of(st.lists(st.one_of(numbers, junk), max_size=10),
                           st.just(np.array([0.5, np.nan])), junk))
def test_joint_state_adapter_converts_or_says_why(sec, names, positions):
    """Any JointState-like object becomes a ValveCommand or an AdapterError with a reason."""
    msg = duck_joint_state(0.0, names, positions)
    msg.header.stamp.sec = sec
    try:
        ev = joint_state_to_event(msg, receipt=1.0)
    except AdapterError as exc:
        assert exc.reason in ADAPTER_REASONS, exc
        return
    assert isinstance(ev, ValveCommand)
    assert all(isinstance(n, str) and isinstance(v, float) for n, v in ev.commands)


# --- adapters, ordering, guard and core together -------------------------------------------

_FLIGHT: list = []


def flight() -> list:
    """The events of the shipped case-2 flight, in stamp order (read once)."""
    if not _FLIGHT:
        bag = REPO / 'bags' / 'case2'
        if not bag.exists():
            pytest.skip('bags/case2 not shipped')
        with InputBag(bag) as b:
            _FLIGHT.extend(b.events())
    return _FLIGHT


FAULTS = ('nan', 'inf', 'huge', 'spike', 'duplicate', 'past', 'future', 'drop', 'gap',
          'cov_garbage', 'cov_offdiag', 'bad_length', 'valve_unknown', 'valve_mismatch',
          'valve_range', 'valve_nan', 'valve_empty', 'valve_stale', 'clock_back')


def mutate(events: list, rng: np.random.Generator, rate: float,
           forced: list[tuple[int, str, float]]) -> list:
    """Turn events into duck messages in arrival order, with faults injected."""
    out: list = []
    forced_at = {i: (kind, v) for i, kind, v in forced}
    shift = 0.0
    for i, ev in enumerate(events):
        kind, value = forced_at.get(i, (None, 0.0))
        if kind is None and rng.random() < rate:
            kind = FAULTS[int(rng.integers(len(FAULTS)))]
            value = float(rng.choice(NASTY + [float(rng.normal(0.0, 10.0))]))
        t = ev.t + shift
        if kind == 'clock_back':
            shift -= 100.0   # the sensor clock jumps back for the rest of the flight
            t = ev.t + shift
        if isinstance(ev, IruSample):
            rate_v, accel_v = list(ev.rate), list(ev.accel)
            gcov, acov = [0.0] * 9, [0.0] * 9
            if kind in ('nan', 'inf', 'huge'):
                bad = {'nan': math.nan, 'inf': -math.inf, 'huge': 1e308}[kind]
                (rate_v if rng.random() < 0.5 else accel_v)[int(rng.integers(3))] = bad
            elif kind == 'spike':
                (rate_v if rng.random() < 0.5 else accel_v)[int(rng.integers(3))] = value
            elif kind == 'cov_garbage':
                gcov = [value] * 9
                acov = [0.0, 0.0, 0.0, 0.0, 1e308, 0.0, 0.0, 0.0, 1e308]
            elif kind == 'cov_offdiag':
                gcov = [1e-6, value, 0.0, value, 1e-6, 0.0, 0.0, 0.0, 1e-6]
            elif kind == 'bad_length':
                gcov = [0.0] * int(rng.integers(0, 9))
            elif kind == 'drop':
                continue
            elif kind == 'gap':
                shift += 0.2 if rng.random() < 0.7 else 0.7
                t = ev.t + shift
            elif kind == 'past':
                t -= float(rng.choice([0.005, 0.03, 0.2, 3.0, 1e6]))
            elif kind == 'future':
                t += float(rng.choice([0.005, 0.03, 0.2, 3.0, 1e6]))
            msg = ('/kew/iru', duck_imu(t, rate_v, accel_v, gcov, acov))
        else:
            names = [n for n, _ in ev.commands]
            pos = [v for _, v in ev.commands]
            if kind == 'valve_unknown':
                names = names[:-1] + ['warp_drive']
            elif kind == 'valve_mismatch':
                pos = pos[:-1]
            elif kind == 'valve_range':
                pos = [value] * len(pos)
            elif kind == 'valve_nan':
                pos = [math.nan] * len(pos)
            elif kind == 'valve_empty':
                names, pos = [], []
            elif kind == 'valve_stale':
                t -= float(rng.choice([0.02, 0.5, 5.0]))
            msg = ('/kew/valve_cmd', duck_joint_state(t, names, pos))
        out.append(msg)
        if kind == 'duplicate':
            out.extend([msg] * int(rng.integers(1, 4)))
    # arrival jitter: neighbours swap places now and then
    for k in range(len(out) - 1):
        if rng.random() < 0.05:
            out[k], out[k + 1] = out[k + 1], out[k]
    return out


class Pipeline:
    """The shells' path: adapters, reorder buffer, guard, estimator, with accounting."""

    def __init__(self) -> None:
        from kew_estimator.core.estimator import Estimator

        self.guard = CoreGuard(lambda: Estimator(PARAMS),
                               sample_period=PARAMS.iru.sample_period)
        self.buffer = ReorderBuffer(PARAMS.filter.reorder_window, clock_jump_threshold(PARAMS))
        self.adapter_rejected: Counter = Counter()
        self.iru_messages = 0
        self.records = 0
        self.notes: Counter = Counter()

    def feed(self, topic: str, msg: Any) -> None:
        try:
            if topic == '/kew/iru':
                self.iru_messages += 1
                ev = imu_to_event(msg, notes=self.notes)
            else:
                ev = joint_state_to_event(msg)
        except AdapterError as exc:
            self.adapter_rejected[(topic, exc.reason)] += 1
            return
        ready, late = self.buffer.push(ev)
        for e in late + ready:
            self._process(e)

    def finish(self) -> None:
        for e in self.buffer.flush():
            self._process(e)

    def _process(self, ev: Any) -> None:
        rec = self.guard.process(ev)
        if rec is None:
            return
        self.records += 1
        P = np.asarray(rec.P)
        assert np.isfinite(rec.x).all() and np.isfinite(P).all()
        assert np.abs(P - P.T).max() <= 1e-9 * np.abs(P).max()
        np.linalg.cholesky(0.5 * (P + P.T))   # positive definite, else LinAlgError

    def accounted(self) -> int:
        stats = self.guard.estimator.stats
        adapter = sum(n for (topic, _), n in self.adapter_rejected.items()
                      if topic == '/kew/iru')
        return (adapter + self.buffer.outliers['iru'] + stats.processed
                + sum(stats.rejected.values()))


N_EXAMPLES = 24
N_EVENTS = 520   # events per example, about 550 messages with duplicates: > 13,000 in all
_TOTAL = Counter()


@settings(max_examples=N_EXAMPLES, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(seed=st.integers(0, 2 ** 32 - 1), start=st.integers(0, 1800),
       rate=st.sampled_from([0.0, 0.01, 0.05, 0.2, 0.5]),
       forced=st.lists(st.tuples(st.integers(0, N_EVENTS - 1), st.sampled_from(FAULTS),
                                 floats), max_size=8))
def test_core_through_adapters_counts_every_sample(seed, start, rate, forced):
    """Faulty flights: no exception escapes, every IRU message is processed or counted."""
    events = flight()[start:start + N_EVENTS]
    msgs = mutate(events, np.random.default_rng(seed), rate, forced)
    pipe = Pipeline()
    for topic, msg in msgs:
        pipe.feed(topic, msg)
    pipe.finish()
    _TOTAL['messages'] += len(msgs)
    assert pipe.accounted() == pipe.iru_messages, (
        pipe.iru_messages, dict(pipe.adapter_rejected), dict(pipe.buffer.outliers),
        pipe.guard.estimator.stats)
    if rate == 0.0 and not forced:
        assert pipe.records == pipe.iru_messages   # nothing lost on a clean flight


def test_fuzzed_message_count_reached():
    """The fuzz test above has driven the core with at least 10,000 messages."""
    if not _TOTAL:
        # run on its own (or before it): drive the fuzz test here rather than skip
        test_core_through_adapters_counts_every_sample()
    assert _TOTAL['messages'] >= 10_000, _TOTAL


@pytest.mark.parametrize('value', [1e3, 99.0, 1e6, 1e300])
def test_absurd_rate_spike_never_kills_the_filter(value):
    """A huge gyro spike is refused or recovered from; the estimation goes on to the end."""
    events = flight()
    idx = [k for k, e in enumerate(events) if isinstance(e, IruSample)][500]
    pipe = Pipeline()
    for k, ev in enumerate(events):
        if isinstance(ev, IruSample):
            rate = (value, 0.0, 0.0) if k == idx else ev.rate
            pipe.feed('/kew/iru', duck_imu(ev.t, rate, ev.accel))
        else:
            pipe.feed('/kew/valve_cmd', duck_joint_state(
                ev.t, [n for n, _ in ev.commands], [v for _, v in ev.commands]))
    pipe.finish()
    assert pipe.accounted() == pipe.iru_messages == 1000
    assert pipe.records >= 999
    last = pipe.guard.estimator.last_record
    assert np.isfinite(last.x).all() and last.t > events[-1].t - 0.1


def test_far_future_stamp_neither_hangs_nor_resets():
    """One sample stamped decades ahead is dropped as an outlier, not coasted to."""
    events = flight()[:800]
    idx = [k for k, e in enumerate(events) if isinstance(e, IruSample)][200]
    pipe = Pipeline()
    start = time.monotonic()
    for k, ev in enumerate(events):
        if isinstance(ev, IruSample):
            t = ev.t + (2.0e9 if k == idx else 0.0)
            pipe.feed('/kew/iru', duck_imu(t, ev.rate, ev.accel))
        else:
            pipe.feed('/kew/valve_cmd', duck_joint_state(
                ev.t, [n for n, _ in ev.commands], [v for _, v in ev.commands]))
    pipe.finish()
    assert time.monotonic() - start < 60.0
    assert pipe.buffer.outliers['iru'] == 1
    assert pipe.guard.estimator.stats.resets == []
    assert pipe.accounted() == pipe.iru_messages


def test_clock_jump_forward_restarts_instead_of_coasting():
    """A confirmed forward jump of a day restarts the core at once (no day-long coast)."""
    events = flight()[:800]
    pipe = Pipeline()
    start = time.monotonic()
    for k, ev in enumerate(events):
        t = ev.t + (86400.0 if k >= 400 else 0.0)
        if isinstance(ev, IruSample):
            pipe.feed('/kew/iru', duck_imu(t, ev.rate, ev.accel))
        else:
            pipe.feed('/kew/valve_cmd', duck_joint_state(
                t, [n for n, _ in ev.commands], [v for _, v in ev.commands]))
    pipe.finish()
    assert time.monotonic() - start < 60.0
    assert pipe.buffer.jumps == 1
    assert [r for _, r in pipe.guard.estimator.stats.resets] == ['clock_jump_forward']
    assert pipe.records == pipe.iru_messages


# --- parameter files -----------------------------------------------------------------------
# Random YAML trees in place of keys, sections and whole files, aliases and anchors, huge
# and tiny numbers, wrong types: every file is accepted with every value inside its
# declared bounds, or refused with exit 2 and one line, within a second and bounded memory.

PARAM_ROOT = P.yaml_load(REFERENCE.read_bytes())['/**']['ros__parameters']
KEY_NAMES = [k.name for k in P.KEYS] + list(P.SECTIONS) + ['ros__parameters', '/**']
NUMBERS = [1e308, -1e308, 5e-324, -5e-324, 1e-300, 0.0, -0.0, 10 ** 400, -(10 ** 25),
           2 ** 63, 1e5 + 1, 0.1000001, math.pi / 2 + 1e-12]
scalars = st.one_of(st.none(), st.booleans(), st.integers(-10 ** 30, 10 ** 30),
                    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(NUMBERS),
                    st.text(max_size=12), st.sampled_from(list(P.VALVE_NAMES) + [
                        'first_order', 'delay', 'rate_only', 'full', '1e-5', '.inf']))
trees = st.recursive(scalars, lambda c: st.one_of(
    st.lists(c, max_size=6),
    st.dictionaries(st.one_of(st.sampled_from(KEY_NAMES), st.text(max_size=8)), c,
                    max_size=5)), max_leaves=40)
SPICE = ['&a ', '*a', '*b ', '<<: *a\n', '!!python/name:os.system ', '!!binary ', '[' * 50,
         '{', '? ', '%YAML 1.1\n---\n', '\t', '\x00', '\udcff', '9' * 60, '1:2:3', '---\n']


def _mutated_root(draw_ops: list) -> Any:
    """The reference parameters with the drawn operations applied."""
    import copy

    root: Any = copy.deepcopy(PARAM_ROOT)
    for op, i, tree in draw_ops:
        key = P.KEYS[i % len(P.KEYS)]
        if op == 'root':
            root = tree
            continue
        if not isinstance(root, dict):
            continue
        if op == 'section':
            root[key.section] = tree
            continue
        sec = root.setdefault(key.section, {})
        if not isinstance(sec, dict):
            continue
        if op == 'set':
            sec[key.name] = tree
        elif op == 'del':
            sec.pop(key.name, None)
        else:
            sec[f'{key.name}_'] = tree
    return root


ops = st.lists(st.tuples(st.sampled_from(['set', 'set', 'set', 'del', 'section', 'add',
                                          'root']),
                         st.integers(0, 10 ** 6), trees), min_size=1, max_size=4)


def _yaml_text(root: Any, top: Any, spice: list[tuple[int, str]]) -> bytes:
    text = yaml.safe_dump({top: {'ros__parameters': root}}, allow_unicode=True)
    for pos, s in spice:
        p = pos % (len(text) + 1)
        text = text[:p] + s + text[p:]
    return text.encode('utf-8', 'surrogateescape')


def _accepted_or_one_line(path: Path) -> str:
    """Load ``path``: accepted values lie inside their bounds, or one line of refusal."""
    import tracemalloc

    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        params = P.load_params(path)
    except P.ParamError as exc:
        text = str(exc)
        assert '\n' not in text and 0 < len(text) < 400, text
        outcome = 'refused'
    else:
        for key in P.KEYS:
            value = getattr(getattr(params, key.section), key.name)
            assert P.check_value(key, list(value) if isinstance(value, tuple) else value) \
                == value, key.path
        outcome = 'accepted'
    finally:
        spent = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    assert spent < 1.0, spent
    assert peak < 64e6, peak
    return outcome


@pytest.fixture(scope='module')
def param_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp('params')


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(draw_ops=ops, top=st.sampled_from(['/**', 'kew_estimator', '/kew_estimator', 'kew2']),
       spice=st.lists(st.tuples(st.integers(0, 10 ** 6), st.sampled_from(SPICE)),
                      max_size=2))
def test_fuzzed_parameter_files_accepted_in_bounds_or_refused_in_one_line(
        param_dir, draw_ops, top, spice):
    path = param_dir / 'fuzz.yaml'
    path.write_bytes(_yaml_text(_mutated_root(draw_ops), top, spice))
    _accepted_or_one_line(path)


@settings(max_examples=300, deadline=None)
@given(text=st.text(alphabet=st.sampled_from(list('[]{}:,&*!|>-?#\'"\n 0123456789e.+_'
                                                  'abx\t')), max_size=300))
def test_fuzzed_yaml_text_never_escapes_as_anything_but_a_refusal(param_dir, text):
    path = param_dir / 'text.yaml'
    path.write_text(text)
    assert _accepted_or_one_line(path) == 'refused'


def _run(cmd: list[str], tmp_path: Path) -> tuple[int, str, float, float]:
    """Run ``cmd``: exit status, stderr, CPU seconds and peak memory (MB) of the child."""
    import subprocess

    err = tmp_path / 'stderr.txt'
    with open(err, 'wb') as fh:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=fh, cwd=str(REPO),
                                env=ros_env(int(os.environ.get('ROS_DOMAIN_ID', '162'))))
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
    return (proc.returncode, err.read_text(errors='replace'), usage.ru_utime + usage.ru_stime,
            usage.ru_maxrss / 1024)


ISSUE_22 = {  # key: value as written in the file (issue 22's "absurd but finite" values)
    'rate_process_noise: 0.01': 'rate_process_noise: 1e308',
    'divert_thrust: [1557.0, 1557.0, 1557.0, 1557.0]': 'divert_thrust: [1e308, 0, 0, 0]',
    'sample_period: 0.01': 'sample_period: 1e308',
    'jacobian_step: 1.0e-4': 'jacobian_step: 1e308',
    'mass_initial: 100.0': 'mass_initail: 100.0',
}


def _program_bombs() -> dict[str, bytes]:
    out = {n: b for n, b in bombs().items()
           if n in ('billion_laughs', 'deep_flow', 'digits_5000', 'list_10_million')}
    text = REFERENCE.read_text()
    for old, new in ISSUE_22.items():
        assert old in text
        out[new.split(':')[0]] = text.replace(old, new).encode()
    return out


def test_reduce_refuses_every_bomb_with_exit_2_and_one_line(tmp_path):
    """``kew-estimator reduce`` in a subprocess: exit 2, one line, bounded CPU and memory."""
    files = {}
    for name, data in _program_bombs().items():
        files[name] = tmp_path / f'{name}.yaml'
        files[name].write_bytes(data)
    # start-up alone (a small refused file) is the baseline of CPU and memory
    cmd = kew_cmd() + ['reduce', str(tmp_path / 'no_bag'), '--out', str(tmp_path / 'out'),
                       '--params']
    _, _, cpu0, mem0 = _run(cmd + [str(files['mass_initail'])], tmp_path)
    for name, path in files.items():
        code, err, cpu, mem = _run(cmd + [str(path)], tmp_path)
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1, (name, code, err[-2000:])
        assert lines[0].startswith('kew-estimator reduce: refused parameter file: ')
        assert cpu < cpu0 + 1.0, (name, cpu, cpu0)
        assert mem < mem0 + 100, (name, mem, mem0)
    assert not (tmp_path / 'out').exists()


@pytest.mark.parametrize('program', ['monitor', 'simulate'])
def test_monitor_and_simulate_refuse_every_bomb_in_one_line(tmp_path, capsys, program):
    from kew_estimator.apps import monitor
    from kew_estimator.sim import cli as sim_cli

    for name, data in _program_bombs().items():
        if program == 'monitor' and name in {v.split(':')[0] for v in ISSUE_22.values()}:
            continue   # the monitor reads only its own section and iru.sample_period
        path = tmp_path / f'{name}.yaml'
        path.write_bytes(data)
        t0 = time.perf_counter()
        if program == 'monitor':
            code = monitor.main(['--params', str(path), '--port', '0'])
        else:
            code = sim_cli.main(['--params', str(path), '--out', str(tmp_path / 'bag'),
                                 '--duration', '0.1'])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1, (name, err)
        assert err[0].startswith(f'kew-estimator {program}: '), err
        assert time.perf_counter() - t0 < 1.0, name


def test_node_refuses_bombs_before_ros_starts(tmp_path):
    """The live node: exit 2, one line, no traceback, before rcl parses the file."""
    for name in ('billion_laughs', 'list_10_million'):
        path = tmp_path / f'{name}.yaml'
        path.write_bytes(_program_bombs()[name])
        code, err, cpu, _ = _run(kew_cmd() + ['node', '--ros-args', '--params-file',
                                              str(path)], tmp_path)
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1, (name, err)
        assert 'refusing to start' in lines[0] and 'Traceback' not in err


# --- the node over DDS ---------------------------------------------------------------------

N_NODE_MESSAGES = 10_000


def node_messages(n: int, seed: int = 3) -> list[tuple[str, Any]]:
    """``n`` rclpy messages: a flight at T0 with bad ones mixed in (about a third)."""
    from sensor_msgs.msg import Imu, JointState

    rng = np.random.default_rng(seed)
    out: list[tuple[str, Any]] = []
    k = 0
    while len(out) < n:
        k += 1
        t = T0 + 0.01 * k
        bad = rng.random() < 0.35
        kind = FAULTS[int(rng.integers(len(FAULTS)))] if bad else None
        if kind == 'future':
            t += float(rng.choice([0.5, 1e4, 3e8]))
        elif kind == 'past':
            t -= float(rng.choice([0.03, 0.5, 1e4]))
        ns = int(round(t * NS_PER_S))
        sec, nsec = ns // NS_PER_S, ns % NS_PER_S
        if kind == 'clock_back':
            sec = int(rng.integers(0, 2 ** 31 - 1))
        m = Imu()
        m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
        m.header.frame_id = 'kew_iru'
        m.orientation_covariance[0] = -1.0
        w = rng.normal(0.0, 5e-4, 3)
        f = rng.normal(0.0, 5e-3, 3)
        if (k // 20) % 5 == 1:
            f[2] -= 15.57
        if kind in ('nan', 'inf', 'huge', 'spike'):
            w[int(rng.integers(3))] = {'nan': math.nan, 'inf': math.inf, 'huge': 1e308,
                                       'spike': 1e6}[kind]
        m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z = map(float, w)
        m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = \
            map(float, f)
        if kind == 'cov_garbage':
            m.angular_velocity_covariance = [1e308] * 9
            m.linear_acceleration_covariance = [math.nan] * 9
        out.append(('/kew/iru', m))
        if kind == 'duplicate':
            out.append(('/kew/iru', m))
        j = JointState()
        j.header.stamp.sec, j.header.stamp.nanosec = sec, nsec
        j.name = ['acs1', 'acs2', 'acs3', 'acs4', 'dvt1']
        j.position = [0.0, 0.0, 0.0, 0.0, float((k // 20) % 5 == 1)]
        if kind == 'valve_unknown':
            j.name = ['warp_drive', 'dvt9', '']
            j.position = [1.0, 1.0, 1.0]
        elif kind == 'valve_mismatch':
            j.position = [1.0]
        elif kind == 'valve_range':
            j.position = [float(v) for v in rng.choice(NASTY, 5)]
        elif kind == 'valve_empty':
            j.name, j.position = [], []
        out.append(('/kew/valve_cmd', j))
    return out[:n]


@pytest.mark.slow
@pytest.mark.dds
def test_node_survives_ten_thousand_fuzzed_messages(tmp_path: Path,
                                                    domain: int) -> None:  # noqa: F811
    """
    The node, with ``use_sim_time`` and no ``/clock``, takes 10,000 messages of which a
    third are bad, then still estimates a clean flight and exits 0.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import Imu, JointState

    def edit(ros: dict) -> None:
        ros['use_sim_time'] = True   # and nobody publishes /clock

    params = write_params(tmp_path / 'p.yaml', edit=edit)
    node = NodeProcess(params, ros_env(domain), tmp_path / 'node.log')
    probe: Optional[Probe] = None
    try:
        probe = Probe(domain)
        diags = probe.subscribe('/diagnostics', DiagnosticArray)
        cg = probe.subscribe('/kew/estimate/cg', PointStamped)
        iru = probe.publisher('/kew/iru', Imu)
        valve = probe.publisher('/kew/valve_cmd', JointState)
        assert probe.spin_until(lambda: iru.get_subscription_count() > 0
                                and valve.get_subscription_count() > 0
                                and probe.node.count_publishers('/kew/estimate/cg') > 0
                                and len(diags) > 0), node.output()
        msgs = node_messages(N_NODE_MESSAGES)
        start = time.monotonic()
        for i, (topic, msg) in enumerate(msgs):
            (iru if topic == '/kew/iru' else valve).publish(msg)
            if i % 50 == 49:
                # about 1,000 messages/s: the node's design rate, not a flood test
                while time.monotonic() - start < (i + 1) / 1000.0:
                    probe.executor.spin_once(timeout_sec=0.005)
        fuzz_time = time.monotonic() - start
        assert node.proc.poll() is None, node.output()

        # afterwards, a clean flight a little later on the same clock is still estimated
        from test_node import flight_messages

        n_cg = len(cg)
        for _, topic, msg in flight_messages(duration=2.0, t0=T0 + 0.01 * len(msgs) + 5.0):
            (iru if topic == '/kew/iru' else valve).publish(msg)
            probe.executor.spin_once(timeout_sec=0.004)
        assert probe.spin_until(lambda: len(cg) >= n_cg + 100), (len(cg), n_cg, node.output())
        n_diag = len(diags)
        assert probe.spin_until(lambda: len(diags) >= n_diag + 2), node.output()
        lvl, vals = latest_status(diags, 'kew_estimator: filter')
        assert node.proc.poll() is None, node.output()
        rejected = sum(int(v) for k, v in vals.items()
                       if k.startswith(('rejected_', 'valve_rejected_', 'late_')))
        print(f'fuzz: {len(msgs)} messages in {fuzz_time:.1f} s; node processed '
              f'{vals["samples_processed"]}, rejected or late {rejected}; '
              f'{vals.get("resets")} resets')
        assert int(vals['samples_processed']) > 1000, vals
        assert rejected > 500, vals
        assert vals['rejected_adapter_iru_implausible'] != '0', vals
        assert vals['rejected_adapter_valve_valve_length_mismatch'] != '0', vals
        assert vals['valve_rejected_unknown_name'] != '0', vals
    finally:
        if probe is not None:
            probe.close()
        rc = node.stop(signal.SIGINT)
    assert rc == 0, node.output()
    assert 'Traceback' not in node.output()
