# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
``kew-estimator campaign`` and ``monte-carlo`` on dask.distributed (ICD section 8).

- a 20-flight campaign on a local cluster writes, per flight, the files of 20 separate
  ``reduce_bag`` runs to the bit, and a ``campaign.csv`` with their numbers;
- a second run reduces nothing new; a bad manifest exits 2 with one line;
- a corrupt bag and a refused parameter file are recorded with their reasons while
  the other flights are reduced (exit 1);
- against real ``dask scheduler`` / ``dask worker`` processes on 127.0.0.1, through
  ``--scheduler``, and with one worker killed mid-flight: nothing lost, nothing
  half-written.
"""
from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import kew_estimator as kew
from helpers import python_env
from kew_estimator.apps import campaign

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config' / 'reference.yaml'
N_FLIGHTS = 20
FILES = ('estimates.csv', 'summary.json', 'estimates.mcap')
DASK = Path(sys.executable).with_name('dask')


@pytest.fixture(scope='session')
def fleet(tmp_path_factory):
    """Twenty short simulated flights, their manifest, and each reduced alone."""
    base = tmp_path_factory.mktemp('fleet')
    params = kew.load_params(CONFIG)
    entries = []
    for i in range(N_FLIGHTS):
        kew.simulate_flight(params, '3', duration=2.0, seed=100 + i, out=base / f'bag{i:02d}',
                            history=False)
        entries.append({'id': f'f{i:02d}', 'bag': f'bag{i:02d}', 'params': str(CONFIG)})
    manifest = base / 'manifest.json'
    manifest.write_text(json.dumps({'flights': entries}))
    alone = base / 'alone'
    for e in entries:
        kew.reduce_bag(str(base / e['bag']), params, alone / e['id'])
    return manifest, alone


def _same_as_alone(out: Path, alone: Path, ids) -> None:
    for fid in ids:
        for name in FILES:
            assert (out / 'flights' / fid / name).read_bytes() == \
                (alone / fid / name).read_bytes(), (fid, name)


def _rows(out: Path) -> dict[str, dict[str, str]]:
    with open(out / 'campaign.csv', newline='') as fh:
        return {r['id']: r for r in csv.DictReader(fh)}


def _no_leftovers(out: Path) -> None:
    assert not (out / 'flights' / '.partial').exists()
    assert sorted(p.name for p in out.iterdir() if p.name.startswith('.')) == []


@pytest.mark.slow
def test_twenty_flights_on_a_local_cluster_equal_twenty_reductions(fleet, tmp_path, capsys):
    manifest, alone = fleet
    out = tmp_path / 'c'
    code = campaign.main([str(manifest), '--out', str(out), '--workers', '2'])
    assert code == 0
    ids = [f'f{i:02d}' for i in range(N_FLIGHTS)]
    _same_as_alone(out, alone, ids)
    rows = _rows(out)
    assert list(rows) == ids
    for fid in ids:
        summary = json.loads((alone / fid / 'summary.json').read_text())
        row = rows[fid]
        assert row['status'] == 'ok'
        for state, value in summary['final'].items():
            assert float(row[f'final_{state}']) == value
            assert float(row[f'sigma_{state}']) == summary['sigma'][state]
        for state, value in summary['truth'].items():
            assert float(row[f'truth_{state}']) == value
        assert int(row['processed']) == summary['samples']['processed']
    data = json.loads((out / 'campaign.json').read_text())
    assert data['flights'] == N_FLIGHTS and data['ok'] == N_FLIGHTS and data['failed'] == []
    assert data['reduced'] == N_FLIGHTS and data['reused'] == 0
    assert data['run']['workers'] == 2
    assert set(data['statistics']['states']) >= {'x_cg', 'y_cg', 'dtheta1', 'dphi1'}
    assert (out / 'report.html').is_file()
    _no_leftovers(out)
    # the same command again reduces nothing, and leaves every flight's files as they were
    stamps = {p: p.stat().st_mtime_ns for p in (out / 'flights').rglob('*') if p.is_file()}
    before = (out / 'campaign.csv').read_bytes()
    capsys.readouterr()
    assert campaign.main([str(manifest), '--out', str(out), '--workers', '2']) == 0
    assert '0 run now, 20 already done' in capsys.readouterr().out
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    assert (out / 'campaign.csv').read_bytes() == before
    again = json.loads((out / 'campaign.json').read_text())
    assert again['reduced'] == 0 and again['reused'] == N_FLIGHTS and again['ok'] == N_FLIGHTS


@pytest.mark.slow
def test_a_flight_with_outputs_is_kept_the_others_are_reduced(fleet, tmp_path, capsys):
    manifest, alone = fleet
    out = tmp_path / 'c'
    (out / 'flights').mkdir(parents=True)
    shutil.copytree(alone / 'f00', out / 'flights' / 'f00')
    doc = json.loads(manifest.read_text())
    doc['flights'] = doc['flights'][:3]
    for e in doc['flights']:
        e['bag'] = str(manifest.parent / e['bag'])
    short = tmp_path / 'm.yaml'
    import yaml

    short.write_text(yaml.safe_dump(doc))
    assert campaign.main([str(short), '--out', str(out), '--workers', '1', '--no-report']) == 0
    data = json.loads((out / 'campaign.json').read_text())
    assert data['reduced'] == 2 and data['reused'] == 1
    _same_as_alone(out, alone, ['f00', 'f01', 'f02'])


@pytest.mark.slow
def test_a_corrupt_bag_and_a_refused_parameter_file_fail_alone(fleet, tmp_path, capsys):
    manifest, alone = fleet
    base = manifest.parent
    corrupt = tmp_path / 'corrupt'
    corrupt.mkdir()
    shutil.copy(base / 'bag00' / 'metadata.yaml', corrupt / 'metadata.yaml')
    (corrupt / 'bag00.mcap').write_bytes(b'\x89MCAP0\r\n' + os.urandom(4096))
    refused = tmp_path / 'refused.yaml'
    refused.write_text(CONFIG.read_text().replace('mass_initial: 100.0', 'mass_initial: -1.0'))
    assert 'mass_initial: -1.0' in refused.read_text()
    entries = [{'id': 'good1', 'bag': str(base / 'bag01'), 'params': str(CONFIG)},
               {'id': 'corrupt', 'bag': str(corrupt), 'params': str(CONFIG)},
               {'id': 'refused', 'bag': str(base / 'bag02'), 'params': str(refused)},
               {'id': 'missing', 'bag': str(tmp_path / 'no_such_bag'), 'params': str(CONFIG)},
               {'id': 'good3', 'bag': str(base / 'bag03'), 'params': str(CONFIG)}]
    m = tmp_path / 'm.json'
    m.write_text(json.dumps({'flights': entries}))
    out = tmp_path / 'c'
    assert campaign.main([str(m), '--out', str(out), '--workers', '1']) == 1
    rows = _rows(out)
    assert rows['good1']['status'] == 'ok' and rows['good3']['status'] == 'ok'
    for fid in ('corrupt', 'refused', 'missing'):
        reason = rows[fid]['status']
        assert reason != 'ok' and '\n' not in reason and reason.strip() == reason
        assert not (out / 'flights' / fid).exists()
        assert rows[fid]['final_x_cg'] == ''
    assert 'refused parameter file' in rows['refused']['status']
    assert 'mass_initial' in rows['refused']['status']
    assert 'corrupt' in rows['corrupt']['status']
    assert 'no_such_bag' in rows['missing']['status']
    data = json.loads((out / 'campaign.json').read_text())
    assert data['failed'] == ['corrupt', 'refused', 'missing'] and data['ok'] == 2
    for fid, src in (('good1', 'f01'), ('good3', 'f03')):
        for name in FILES:
            assert (out / 'flights' / fid / name).read_bytes() == \
                (alone / src / name).read_bytes()
    _no_leftovers(out)


@pytest.mark.parametrize('text, words', [
    (None, 'cannot read'),
    ('{"flights": [', 'not valid JSON'),
    ('{"runs": []}', '"flights"'),
    ('{"flights": []}', 'non-empty'),
    ('{"flights": [{"id": "a", "bag": "b"}]}', "missing 'params'"),
    ('{"flights": [{"id": "../a", "bag": "b", "params": "p"}]}', 'not a folder name'),
    ('{"flights": [{"id": "a", "bag": "b", "params": "p"}, '
     '{"id": "a", "bag": "c", "params": "p"}]}', 'appears twice'),
    ('{"flights": [{"id": "a", "bag": 3, "params": "p"}]}', "'bag' must be"),
])
def test_a_bad_manifest_exits_2_with_one_line(tmp_path, capsys, text, words):
    m = tmp_path / 'm.json'
    if text is not None:
        m.write_text(text)
    assert campaign.main([str(m), '--out', str(tmp_path / 'c')]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and err.startswith('kew-estimator campaign: ')
    assert words in err and str(m) in err
    assert not (tmp_path / 'c').exists()


def test_a_bad_yaml_manifest_exits_2_with_one_line(tmp_path, capsys):
    m = tmp_path / 'm.yaml'
    m.write_text('flights: [\n  {id: a, bag: b\n')
    assert campaign.main([str(m), '--out', str(tmp_path / 'c')]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'not valid YAML' in err


# ------------------------------------------------------------- a real dask cluster
def _start(args, log: Path) -> subprocess.Popen:
    return subprocess.Popen([str(DASK), *args], stdout=log.open('w'), stderr=subprocess.STDOUT,
                            env=python_env(ROS_DOMAIN_ID='172'), cwd=ROOT,
                            start_new_session=True)


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


@pytest.fixture
def dask_cluster(tmp_path):
    """A ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1."""
    sfile = tmp_path / 'scheduler.json'
    procs = [_start(['scheduler', '--host', '127.0.0.1', '--port', '0', '--dashboard-address',
                     '127.0.0.1:0', '--scheduler-file', str(sfile)], tmp_path / 'sched.log')]
    try:
        deadline = time.monotonic() + 60
        while not sfile.is_file() or not sfile.read_text().strip():
            assert time.monotonic() < deadline, (tmp_path / 'sched.log').read_text()
            assert procs[0].poll() is None, (tmp_path / 'sched.log').read_text()
            time.sleep(0.2)
        address = json.loads(sfile.read_text())['address']
        assert address.startswith('tcp://127.0.0.1:')
        for i in range(2):
            procs.append(_start(['worker', address, '--host', '127.0.0.1', '--nthreads', '1',
                                 '--no-nanny', '--dashboard-address', '127.0.0.1:0',
                                 '--death-timeout', '60', '--name', f'w{i}'],
                                tmp_path / f'worker{i}.log'))
        logs = [tmp_path / f'worker{i}.log' for i in range(2)]
        while not all('Registered to' in log.read_text() for log in logs):
            assert time.monotonic() < deadline, [log.read_text()[-2000:] for log in logs]
            assert all(p.poll() is None for p in procs), [log.read_text() for log in logs]
            time.sleep(0.2)
        yield address, procs[1:]
    finally:
        for p in reversed(procs):
            _stop(p)


def _campaign_process(manifest: Path, out: Path, address: str, *extra: str):
    cmd = [sys.executable, '-m', 'kew_estimator.apps.cli', 'campaign', str(manifest), '--out',
           str(out), '--scheduler', address, '--no-report', *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=python_env(ROS_DOMAIN_ID='172'), cwd=ROOT)


@pytest.mark.slow
def test_a_campaign_on_a_running_scheduler_and_two_workers(fleet, dask_cluster, tmp_path):
    manifest, alone = fleet
    address, _ = dask_cluster
    out = tmp_path / 'c'
    proc = _campaign_process(manifest, out, address)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    data = json.loads((out / 'campaign.json').read_text())
    assert data['ok'] == N_FLIGHTS and data['run']['scheduler'] == address
    assert data['run']['workers'] == 2
    _same_as_alone(out, alone, [f'f{i:02d}' for i in range(N_FLIGHTS)])
    _no_leftovers(out)


@pytest.mark.slow
def test_a_worker_killed_mid_flight_loses_nothing(fleet, dask_cluster, tmp_path):
    manifest, alone = fleet
    address, workers = dask_cluster
    out = tmp_path / 'c'
    proc = _campaign_process(manifest, out, address, '--batch', '1')
    pids = {w.pid: w for w in workers}
    killed = None
    deadline = time.monotonic() + 240
    try:
        # a flight in progress is a folder flights/.partial/<id>.<worker pid>.<token>
        while killed is None and time.monotonic() < deadline and proc.poll() is None:
            partial = out / 'flights' / '.partial'
            for entry in (partial.iterdir() if partial.is_dir() else ()):
                if entry.name.startswith('.'):
                    continue        # the reduction's own staging folder beside it
                pid = int(entry.name.split('.')[1])
                if pid in pids:
                    os.kill(pid, signal.SIGKILL)
                    killed = entry.name.split('.')[0]
                    break
            time.sleep(0.01)
        stdout, stderr = proc.communicate(timeout=max(10.0, deadline - time.monotonic()))
    finally:
        if proc.poll() is None:
            proc.kill()
    assert killed is not None, 'no flight was caught in progress'
    assert proc.returncode == 0, stderr
    data = json.loads((out / 'campaign.json').read_text())
    assert data['ok'] == N_FLIGHTS and data['failed'] == []
    assert _rows(out)[killed]['status'] == 'ok'
    _same_as_alone(out, alone, [f'f{i:02d}' for i in range(N_FLIGHTS)])
    _no_leftovers(out)


# ------------------------------------------------------------------- Monte Carlo
SPEC = f'''
params: {CONFIG}
flights: 3
seed: 11
duration: 1.0
case: '3'
truth:
  x_cg: {{normal: [0.0, 0.005]}}
  dtheta1: {{uniform: [-0.02, 0.02]}}
thrust_error: 0.02
divert_jitter: {{uniform: [0.0, 0.002]}}
vibration: {{choice: [0.5, 1.0, 1.5]}}
iru_lag: {{uniform: [0.0015, 0.0025]}}
'''


def test_the_draw_depends_on_the_seed_and_the_index_only(tmp_path):
    from kew_estimator.apps.campaign.montecarlo import draw_flights, load_spec

    spec = tmp_path / 'spec.yaml'
    spec.write_text(SPEC)
    a = draw_flights(load_spec(spec), tmp_path)
    b = draw_flights(load_spec(spec), tmp_path)
    assert [f.extra for f in a] == [f.extra for f in b]
    spec.write_text(SPEC.replace('flights: 3', 'flights: 5'))
    c = draw_flights(load_spec(spec), tmp_path)
    assert [f.extra for f in c[:3]] == [f.extra for f in a] and len(c) == 5
    spec.write_text(SPEC.replace('seed: 11', 'seed: 12'))
    d = draw_flights(load_spec(spec), tmp_path)
    assert d[0].extra['draw']['truth'] != a[0].extra['draw']['truth']
    assert a[0].extra['draw']['options']['vibration'] in (0.5, 1.0, 1.5)
    assert len({f.extra['draw']['sim_seed'] for f in a}) == 3


@pytest.mark.parametrize('change, words', [
    (('flights: 3', 'flights: 0'), 'flights'),
    (('seed: 11', 'seed: -1'), 'seed'),
    (('x_cg:', 'w_cg:'), "unknown state 'w_cg'"),
    (('normal: [0.0, 0.005]', 'normal: [0.0, -1.0]'), 'truth.x_cg'),
    (('thrust_error: 0.02', 'thrust_errors: 0.02'), "unknown key 'thrust_errors'"),
    (("case: '3'", "case: '9'"), 'case'),
])
def test_a_bad_spec_exits_2_with_one_line(tmp_path, capsys, change, words):
    from kew_estimator.apps.campaign import montecarlo

    spec = tmp_path / 'spec.yaml'
    spec.write_text(SPEC.replace(*change))
    assert montecarlo.main([str(spec), '--out', str(tmp_path / 'mc')]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and err.startswith('kew-estimator monte-carlo: ')
    assert words in err


@pytest.mark.slow
def test_monte_carlo_is_the_same_on_one_or_two_workers_and_campaign_re_reduces_it(tmp_path):
    from kew_estimator.apps.campaign import montecarlo

    spec = tmp_path / 'spec.yaml'
    spec.write_text(SPEC)
    one, two = tmp_path / 'one', tmp_path / 'two'
    assert montecarlo.main([str(spec), '--out', str(one), '--workers', '1', '--no-report']) == 0
    assert montecarlo.main([str(spec), '--out', str(two), '--workers', '2', '--no-report']) == 0
    assert (one / 'campaign.csv').read_bytes() == (two / 'campaign.csv').read_bytes()
    doc = json.loads((one / 'manifest.json').read_text())
    assert [e['id'] for e in doc['flights']] == ['mc00000', 'mc00001', 'mc00002']
    assert doc['flights'][0]['bag'] == 'bags/mc00000'
    rows = _rows(one)
    drawn = doc['flights'][1]['draw']['truth']
    assert float(rows['mc00001']['truth_x_cg']) == drawn['x_cg']
    assert float(rows['mc00001']['truth_dtheta1']) == drawn['dtheta1']
    _no_leftovers(one)
    # the tuning loop: the drawn manifest reduced again, as reduce would reduce each bag
    again = tmp_path / 'again'
    assert campaign.main([str(one / 'manifest.json'), '--out', str(again), '--workers', '1',
                          '--no-report']) == 0
    _same_as_alone(again, one / 'flights', ['mc00000', 'mc00001', 'mc00002'])
    # another spec into the same folder is refused
    spec.write_text(SPEC.replace('seed: 11', 'seed: 13'))
    assert montecarlo.main([str(spec), '--out', str(one), '--no-report']) == 2


def test_the_report_of_a_campaign_that_reduced_nothing_lists_the_reasons(tmp_path):
    from kew_estimator.apps.campaign.report import write_campaign_report

    (tmp_path / 'campaign.csv').write_text('id,status\na,bag: unreadable\nb,bag: unreadable\n'
                                           'c,"refused parameter file: vehicle.mass_initial"\n')
    (tmp_path / 'campaign.json').write_text(json.dumps({
        'flights': 3, 'ok': 0, 'failed': ['a', 'b', 'c'], 'reduced': 0, 'reused': 0,
        'run': {'workers': 1, 'scheduler': 'local', 'wall_s': 1.0, 'run_flights': 0,
                'flights_per_minute': None, 'task_s_per_flight': float('nan')},
        'statistics': {'states': {}, 'nees': None}}))
    html = write_campaign_report(tmp_path).read_text()
    assert 'Failed flights (3)' in html and 'refused parameter file' in html
    assert '<img' not in html and 'http' not in html.split('</style>')[0]


@pytest.mark.slow
def test_params_replaces_every_flights_parameter_file(fleet, tmp_path):
    manifest, _ = fleet
    refused = tmp_path / 'refused.yaml'
    refused.write_text(CONFIG.read_text().replace('mass_initial: 100.0', 'mass_initial: -1.0'))
    doc = json.loads(manifest.read_text())
    doc['flights'] = [dict(e, bag=str(manifest.parent / e['bag'])) for e in doc['flights'][:2]]
    m = tmp_path / 'm.json'
    m.write_text(json.dumps(doc))
    out = tmp_path / 'c'
    assert campaign.main([str(m), '--out', str(out), '--params', str(refused), '--workers', '1',
                          '--no-report', '--quiet']) == 1
    assert all('mass_initial' in r['status'] for r in _rows(out).values())
