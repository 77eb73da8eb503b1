# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The Python interface of ``kew_estimator`` (what notebooks and a campaign runner call).

- ``import kew_estimator`` is cheap: no numpy, numba, rosbags or rclpy until a name is used;
- the README's five lines run and give what ``kew-estimator reduce`` writes;
- ``run_estimator`` over a bag's events ends where the reduction does, to the bit;
- ``reduce_bag`` raises small, picklable exceptions with one-line messages, which the
  command line maps to its exit codes;
- ``simulate_flight`` is ``simulate`` with the case's options, and writes bags the
  reducer finds the truth of.
"""
from __future__ import annotations

import json
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import kew_estimator as kew
from kew_estimator.apps import reduce
from kew_estimator.io.bagio import BagTruncated, InputBag

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config' / 'reference.yaml'


def test_import_is_cheap_and_lazy():
    code = ('import sys, kew_estimator as kew; '
            'heavy = [m for m in ("numpy", "numba", "rosbags", "rclpy", "yaml") '
            'if m in sys.modules]; '
            'print(heavy, sorted(kew.__all__) == sorted(set(dir(kew)) & set(kew.__all__)))')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         cwd=ROOT, check=True).stdout.strip()
    assert out == '[] True'


def test_every_public_name_resolves():
    for name in kew.__all__:
        assert getattr(kew, name) is not None, name
    assert kew.Params.__name__ == 'Params' and kew.Record.__name__ == 'Record'
    with pytest.raises(AttributeError, match='no attribute'):
        kew.no_such_name  # noqa: B018


@pytest.fixture(scope='module')
def case3(tmp_path_factory):
    """The README's example on the shipped case-3 bag, and the command line beside it."""
    base = tmp_path_factory.mktemp('case3')
    params = kew.load_params(CONFIG)
    summary = kew.reduce_bag(ROOT / 'bags' / 'case3', params, base / 'api')
    code = reduce.main([str(ROOT / 'bags' / 'case3'), '--params', str(CONFIG), '--out',
                        str(base / 'cli'), '--quiet', '--no-progress'])
    assert code == 0
    return params, summary, base


def test_readme_example_gives_the_reduction(case3):
    params, summary, base = case3
    on_disk = json.loads((base / 'api' / 'summary.json').read_text())
    assert summary.data == on_disk
    assert summary.final == on_disk['final'] and summary.sigma == on_disk['sigma']
    assert summary.samples == on_disk['samples'] and summary.samples['processed'] > 900
    assert isinstance(summary.final['x_cg'], float) and summary.sigma['x_cg'] > 0.0
    assert summary.complete is True and summary.failure is None
    assert summary.out == base / 'api'
    assert sorted(summary.paths) == ['estimates.csv', 'estimates.mcap', 'summary.json']
    assert all(p.is_file() and p.parent == summary.out for p in summary.paths.values())
    # the command line writes the same files
    for name in summary.paths:
        assert (base / 'cli' / name).read_bytes() == summary.paths[name].read_bytes(), name
    again = kew.Summary.read(summary.out)
    assert again.data == summary.data and again.paths == summary.paths


def test_run_estimator_ends_where_the_reduction_does(case3):
    params, summary, _ = case3
    # the reduction's times are seconds from the flight epoch the bag chooses
    with InputBag(ROOT / 'bags' / 'case3', epoch_ns=None) as bag:
        events = list(bag.events())
        e = bag.epoch_ns / 1e9
    records = kew.run_estimator(events, params)
    assert len(records) == summary.samples['processed']
    last = records[-1]
    assert isinstance(last, kew.Record)
    names = params.state_names
    assert dict(zip(names, last.x.tolist())) == summary.final
    assert dict(zip(names, np.sqrt(np.diagonal(last.P)).tolist())) == summary.sigma
    assert last.t + e == summary.data['t_end'] and records[0].t + e == summary.data['t_start']


def test_run_estimator_is_the_event_by_event_filter():
    from kew_estimator.core.estimator import Estimator
    from kew_estimator.sim import to_events

    params = kew.load_params(CONFIG)
    res = kew.simulate_flight(params, '2', duration=1.0, seed=5)
    events = to_events(res, order='stamp')
    assert all(isinstance(ev, (kew.IruSample, kew.ValveCommand)) for ev in events)
    est = Estimator(params)
    one_by_one = [r for r in map(est.process, events) if r is not None]
    records = kew.run_estimator(iter(events), params)
    assert len(records) == len(one_by_one) > 90
    for a, b in zip(records, one_by_one):
        assert a.t == b.t and a.mode == b.mode
        np.testing.assert_array_equal(a.x, b.x)
        np.testing.assert_array_equal(a.P, b.P)


def test_refused_params_raise_param_error(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('kew_estimator:\n  ros__parameters:\n    vehicle:\n      mass_initial: -1\n')
    with pytest.raises(kew.ParamError) as info:
        kew.reduce_bag(ROOT / 'bags' / 'case1', bad, tmp_path / 'out')
    assert len(str(info.value).splitlines()) == 1
    assert reduce.exit_status(info.value) == reduce.EXIT_PARAMS
    assert not (tmp_path / 'out').exists()


def test_bag_errors_and_exit_codes(tmp_path):
    params = kew.load_params(CONFIG)
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'\0' * 64)
    with pytest.raises(kew.BagError) as info:
        kew.reduce_bag(junk, params, tmp_path / 'out')
    msg = str(info.value)
    assert len(msg.splitlines()) == 1 and 'junk.mcap' in msg
    assert reduce.exit_status(info.value) == reduce.EXIT_BAG
    assert reduce.exit_status(BagTruncated('x')) == reduce.EXIT_TRUNCATED
    assert reduce.exit_status(reduce.NoSamplesError('x')) == reduce.EXIT_FAIL
    assert reduce.exit_status(kew.OutputError('x')) == reduce.EXIT_FAIL
    assert not (tmp_path / 'out').exists()


def test_exceptions_survive_pickling():
    # a campaign runs reductions in worker processes and reports the reason
    failed = reduce.ReportFailed('outputs written, but no report: boom')
    data = {'final': {'x_cg': 1.0}, 'sigma': {'x_cg': 0.1},
            'samples': {'processed': 1, 'rejected': 0}}
    failed.summary = kew.Summary.from_data(data, '/o')
    for exc in (kew.ParamError('a.yaml: vehicle.mass: refused'), kew.BagError('b: unreadable'),
                reduce.NoSamplesError('b: none'), failed):
        back = pickle.loads(pickle.dumps(exc))
        assert type(back) is type(exc) and str(back) == str(exc)
        assert isinstance(back, Exception)
    back = pickle.loads(pickle.dumps(failed))
    assert back.summary.final == {'x_cg': 1.0}
    assert issubclass(reduce.NoSamplesError, kew.ReduceError)
    assert issubclass(reduce.ReportFailed, kew.ReduceError)


def test_progress_and_explicit_truth(tmp_path):
    params = kew.load_params(CONFIG)
    res = kew.simulate_flight(params, '1', duration=1.5, seed=2, out=tmp_path / 'sim',
                              history=False, truth={'x_cg': 0.004})
    assert res.bag == tmp_path / 'sim' and res.truth_file.is_file()
    assert not (tmp_path / 'sim.truth.npz').exists()
    seen = []
    summary = kew.reduce_bag(res.bag, CONFIG, tmp_path / 'out',
                             progress=lambda frac, n: seen.append((frac, n)))
    assert seen and all(0.0 <= f <= 1.0 for f, _ in seen)
    assert [n for _, n in seen] == sorted(n for _, n in seen)
    assert seen[-1][1] == summary.samples['processed'] == 150
    assert summary.data['truth']['x_cg'] == 0.004                # found beside the bag
    other = tmp_path / 'other.json'
    other.write_text(json.dumps({'x_cg': 0.001}))
    again = kew.reduce_bag(res.bag, params, tmp_path / 'out2', truth=other)
    assert again.data['truth'] == {'x_cg': 0.001} and again.final == summary.final


def test_simulate_flight_is_simulate_with_the_case_options():
    from kew_estimator.sim import SimOptions, simulate, Truth

    params = kew.load_params(CONFIG)
    a = kew.simulate_flight(params, '3', duration=0.5, seed=7, divert_jitter=0.004)
    b = simulate(params, SimOptions.for_case('3', duration=0.5, seed=7, divert_jitter=0.004))
    assert a.iru == b.iru and a.commands == b.commands and a.truth == b.truth
    assert a.bag is None and a.truth_file is None
    c = kew.simulate_flight(CONFIG, 'exact', duration=0.3, truth=Truth(x_cg=0.001))
    assert c.truth.x_cg == 0.001 and c.options.iru_lag == 'delay'
    from kew_estimator.sim import SimError

    with pytest.raises(SimError, match='no_such_option'):
        kew.simulate_flight(params, '1', duration=0.3, no_such_option=1)
    with pytest.raises(SimError, match='dphi9'):
        kew.simulate_flight(params, '1', duration=0.3, truth={'dphi9': 0.0})


def test_isp_calibration_is_the_same_in_both(tmp_path):
    # the offline Isp calibration (ICD section 2): two passes over the bag in reduce_bag,
    # over the event list in run_estimator
    text = CONFIG.read_text()
    assert 'mass_final: 0.0 ' in text and 'calibrate_isp: false' in text
    path = tmp_path / 'isp.yaml'
    path.write_text(text.replace('mass_final: 0.0 ', 'mass_final: 96.15 ')
                    .replace('calibrate_isp: false', 'calibrate_isp: true'))
    params = kew.load_params(path)
    bag = ROOT / 'bags' / 'case2'
    summary = kew.reduce_bag(bag, params, tmp_path / 'out')
    assert summary.data['isp_scale'] == pytest.approx(0.98760, abs=1e-4)
    with InputBag(bag, epoch_ns=None) as source:
        events = list(source.events())
    last = kew.run_estimator(events, params)[-1]
    assert dict(zip(params.state_names, last.x.tolist())) == summary.final
    plain = kew.run_estimator(events, params, isp_scale=1.0)[-1]
    assert plain.mass != last.mass
