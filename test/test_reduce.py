# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""``kew-estimator reduce`` end to end on bags written in tmp_path."""
from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

from kew_estimator.apps import reduce
from kew_estimator.core.events import IruSample, Record

from test_adapters import REFERENCE
from test_bagio import make_bag

CHECKER = Path(__file__).resolve().parents[1].parent / 'shared' / 'tools' / 'check_outputs.py'


def params_file(tmp_path: Path, **changes) -> Path:
    doc = json.loads(json.dumps(REFERENCE))
    for key, value in changes.items():
        sec, name = key.split('__')
        if value is None:
            del doc[sec][name]
        else:
            doc[sec][name] = value
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump({'kew_estimator': {'ros__parameters': doc}}))
    return path


class FakeEstimator:
    """Just enough of the core's API: one record per new IRU stamp."""

    def __init__(self, params, isp_scale: float = 1.0) -> None:
        self.state_names = params.state_names
        self.stats = SimpleNamespace(processed=0, rejected=Counter(), valve_rejected=Counter(),
                                     switches=[], mode_time={'active': 0.0, 'off': 0.0,
                                                             'frozen': 0.0})
        self.last_t = -np.inf
        self.last_record = None

    def process(self, ev):
        if not isinstance(ev, IruSample):
            return None
        if ev.t <= self.last_t:
            self.stats.rejected['duplicate' if ev.t == self.last_t else 'out_of_order'] += 1
            return None
        self.last_t = ev.t
        self.stats.processed += 1
        n = len(self.state_names)
        S = np.eye(6) * 1e-6
        rec = Record(t=ev.t - 0.002, stamp=ev.t, x=np.full(n, 1e-3), P=np.eye(n) * 1e-8,
                     mode='active', active=np.ones(n, bool), innovation=np.zeros(6), S=S,
                     nis=6.0, nis_dof=6, divert_predicted=np.zeros(3),
                     divert_implied=np.zeros(3), mismatch=0.0, switch_bound=20.0,
                     mass=100.0, inertia=np.array([2.5, 20.0, 20.5]), attitude=np.zeros(3),
                     velocity=np.zeros(3), position=np.zeros(3), thrust=np.zeros(8))
        self.last_record = rec
        return rec


@pytest.fixture
def fake_core(monkeypatch):
    core = SimpleNamespace(Estimator=FakeEstimator)
    monkeypatch.setattr(reduce, '_load_core', lambda: core)
    return core


def run(tmp_path, bag, *extra, params=None) -> tuple[int, Path]:
    out = tmp_path / 'out'
    code = reduce.main([str(bag), '--params', str(params or params_file(tmp_path)),
                        '--out', str(out), '--no-progress', *extra])
    return code, out


def check_outputs(out: Path) -> str:
    if not CHECKER.is_file():
        pytest.skip(f'shared/tools/check_outputs.py not found at {CHECKER}')
    proc = subprocess.run([sys.executable, str(CHECKER), str(out)], capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stdout
    return proc.stdout


def test_reduction_with_fake_core(tmp_path, fake_core, capsys):
    bag = make_bag(tmp_path, seconds=3.0)
    truth = {'x_cg': 0.0, 'y_cg': 0.002, 'dtheta1': 0.001, 'dphi1': -0.001}
    Path(f'{bag}.truth.json').write_text(json.dumps(truth))
    code, out = run(tmp_path, bag)
    assert code == 0
    summ = json.loads((out / 'summary.json').read_text())
    assert summ['complete'] is True and summ['samples'] == {'processed': 300, 'rejected': 0}
    assert summ['truth'] == truth and summ['errors']['y_cg'] == pytest.approx(-0.001)
    assert summ['errors_sigma']['y_cg'] == pytest.approx(-10.0)
    assert summ['params']['sha256'] and summ['diagnostics']['level'] == 0
    assert 'x_cg' in capsys.readouterr().out
    assert 'outputs conform' in check_outputs(out)


def test_reduction_with_the_real_estimator(tmp_path):
    pytest.importorskip('kew_estimator.core.estimator')
    bag = make_bag(tmp_path, 'mcap_file', seconds=3.0)
    code, out = run(tmp_path, bag, '--quiet')
    assert code == 0
    summ = json.loads((out / 'summary.json').read_text())
    assert summ['samples']['processed'] > 250
    assert set(summ['final']) >= {'x_cg', 'y_cg', 'dtheta1', 'dphi1'}
    check_outputs(out)


def test_refused_params_name_the_key_and_run_nothing(tmp_path, fake_core, capsys):
    bag = make_bag(tmp_path)
    bad = params_file(tmp_path, vehicle__inertia_initial=[2.5, 20.0])
    code, out = run(tmp_path, bag, params=bad)
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    assert err.startswith('kew-estimator reduce: ') and 'vehicle.inertia_initial' in err
    assert not out.exists()
    code, _ = run(tmp_path, bag, params=params_file(tmp_path, thrusters__divert_damping=None))
    assert code == 2 and 'thrusters.divert_damping' in capsys.readouterr().err


def test_bag_errors_exit_non_zero_and_keep_previous_outputs(tmp_path, fake_core, capsys):
    code, out = run(tmp_path, make_bag(tmp_path, seconds=1.0))
    assert code == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()
    (tmp_path / 'm').mkdir()
    missing = make_bag(tmp_path / 'm', skip=('/kew/valve_cmd',))
    code, _ = run(tmp_path, missing)
    err = capsys.readouterr().err
    assert code == 3 and 'missing input topic /kew/valve_cmd' in err
    junk = tmp_path / 'junk.bag'
    junk.write_bytes(b'\0' * 100)
    code, _ = run(tmp_path, junk)
    assert code == 3 and 'unreadable bag' in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_truncated_bag_writes_incomplete_outputs(tmp_path, fake_core, capsys):
    bag = make_bag(tmp_path, 'mcap_file', seconds=60.0)
    data = bag.read_bytes()
    bag.write_bytes(data[:len(data) // 2])
    code, out = run(tmp_path, bag)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 4 and len(err) == 1 and 'truncated' in err[0]
    summ = json.loads((out / 'summary.json').read_text())
    assert summ['complete'] is False and 'truncated' in summ['failure']
    assert 0 < summ['samples']['processed'] < 6000
    check_outputs(out)


def test_out_of_order_bag(tmp_path, fake_core):
    bag = make_bag(tmp_path, seconds=3.0, jitter=0.2)
    code, out = run(tmp_path, bag)
    assert code == 0
    check_outputs(out)


def test_cli_entry_point(tmp_path):
    bag = make_bag(tmp_path, seconds=0.5)
    proc = subprocess.run([sys.executable, '-m', 'kew_estimator.apps.cli', 'reduce', str(bag),
                           '--params', str(tmp_path / 'nope.yaml'), '--out',
                           str(tmp_path / 'o')], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.startswith('kew-estimator reduce: ') and 'nope.yaml' in proc.stderr


def test_cli_exits_with_its_outputs_written_and_its_summary_printed(tmp_path):
    # the program ends without the interpreter's teardown (cli._exit_now): what it
    # printed and wrote must all be there
    bag = make_bag(tmp_path, seconds=0.5)
    out = tmp_path / 'o'
    proc = subprocess.run([sys.executable, '-m', 'kew_estimator.apps.cli', 'reduce', str(bag),
                           '--params', str(params_file(tmp_path)), '--out', str(out),
                           '--no-progress'], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert ' samples processed, ' in proc.stdout and proc.stdout.endswith('\n')
    check_outputs(out)
    assert sorted(p.name for p in out.iterdir()) == ['estimates.csv', 'estimates.mcap',
                                                     'summary.json']


def test_no_sample_processed_exits_1_and_writes_nothing(tmp_path, fake_core,
                                                        monkeypatch, capsys):
    monkeypatch.setattr(FakeEstimator, 'process', lambda self, ev: None)
    bag = make_bag(tmp_path, seconds=0.5)
    code, out = run(tmp_path, bag)
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and 'no IRU sample could be processed' in err[0]
    assert list(out.iterdir()) == []          # the folder may be made, nothing left in it
    with pytest.raises(reduce.NoSamplesError):
        reduce.reduce_bag(bag, params_file(tmp_path), tmp_path / 'out2')
    assert list((tmp_path / 'out2').iterdir()) == []


def test_report_failure_exits_1_with_the_outputs_written(tmp_path, fake_core, monkeypatch,
                                                         capsys):
    from kew_estimator.apps import report

    def refuse(*args, **kwargs):
        raise report.ReportError('no room for the plots')

    monkeypatch.setattr(report, 'write_report', refuse)
    bag = make_bag(tmp_path, seconds=0.5)
    code, out = run(tmp_path, bag, '--report')
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1
    assert err[0] == 'kew-estimator reduce: outputs written, but no report: no room for the plots'
    assert (out / 'summary.json').is_file()
    with pytest.raises(reduce.ReportFailed) as info:
        reduce.reduce_bag(bag, params_file(tmp_path), tmp_path / 'out2', report=True)
    assert info.value.summary.samples['processed'] == 50
    assert info.value.summary.paths['summary.json'].is_file()
