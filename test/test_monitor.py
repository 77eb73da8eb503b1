# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The live monitor: its state, its HTTP server, and the page in a real browser.

The state and server tests need neither ROS nor a browser. The DDS tests run the node,
the bag player and the monitor as subprocesses on a private random ``ROS_DOMAIN_ID``;
the end-to-end test opens the page in headless Debian ``chromium`` driven over the
DevTools protocol on a pipe (``--remote-debugging-pipe``: NUL-separated JSON on file
descriptors 3 and 4, so no websocket client is needed), reads what the page displays
and compares it with what the node published.
"""
from __future__ import annotations

import base64
import builtins
import http.client
import io
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Callable, Optional

import pytest
import yaml

from kew_estimator import icd
from kew_estimator.apps import monitor as mon

REPO = Path(__file__).resolve().parents[1]
REFERENCE = REPO / 'config' / 'reference.yaml'
#: s, patience for DDS discovery, process start-up and a loaded 2-core machine
TIMEOUT = 120.0
NAMES = ('p', 'q', 'r', 'x_cg', 'y_cg', 'dtheta1', 'dphi1')
TOLERANCE = {'x_cg': 0.01, 'y_cg': 0.01, 'dtheta1': 0.02, 'dphi1': 0.02}


class FakeClock:
    """A monotonic clock the test moves by hand."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def make_state(clock: Optional[FakeClock] = None, **kw: Any) -> mon.MonitorState:
    """Return a MonitorState with the issue's tolerances."""
    cfg = mon.MonitorConfig(tolerance=dict(TOLERANCE), source='test.yaml', iru_rate_hz=100.0)
    return mon.MonitorState(cfg, clock=clock or FakeClock(), **kw)


def feed(state: mon.MonitorState, t: float, x_cg: float = 0.005, sigma: float = 1e-4) -> None:
    """Give the state one estimate stamped ``t``."""
    x = [0.0, 0.0, 0.0, x_cg, 0.003, 0.01, 0.01]
    s = [1e-3, 1e-3, 1e-3, sigma, sigma, 2e-4, 2e-4]
    state.on_state(t, NAMES, x, s)


def filter_status(processed: int = 10, mode: str = 'active') -> tuple:
    """A ``kew_estimator: filter`` status as the bridge hands it over."""
    return (mon.FILTER_STATUS, 0, 'estimating c.g. and misalignments',
            [('mode', mode), ('samples_processed', str(processed)), ('samples_rejected', '2'),
             ('rejected_duplicate', '2'), ('iru_rate_hz', '99.5'), ('valve_rate_hz', '120.0'),
             ('late_iru', '0'), ('late_valve', '3'), ('latency_p50_ms', '1.5'),
             ('latency_p99_ms', 'nan'), ('switches', '1'), ('time_active', '2.000')])


# --- go/no-go and configuration ------------------------------------------------------------

@pytest.mark.parametrize('value,sigma,expected', [
    (0.005, 1e-4, 'go'),          # 5 mm + 0.3 mm inside 10 mm
    (0.0099, 1e-4, 'marginal'),   # inside, but not by 3 sigma
    (0.0101, 1e-4, 'marginal'),   # outside, but not by 3 sigma
    (0.012, 1e-4, 'nogo'),
    (-0.012, 1e-4, 'nogo'),       # the band is symmetric about nominal
    (0.0, 0.004, 'marginal'),     # not known well enough yet
    (math.nan, 1e-4, 'nogo'),
    (0.005, math.inf, 'nogo'),
])
def test_assess(value: float, sigma: float, expected: str) -> None:
    """GO needs the whole k-sigma interval inside the band, NO-GO all of it outside."""
    assert mon.assess(value, sigma, 0.01, 0.0, 3.0) == expected


def test_assess_nominal_and_factor() -> None:
    """The band is centred on ``nominal``; k = 0 judges the estimate alone."""
    assert mon.assess(0.105, 1e-3, 0.01, nominal=0.1, k=3.0) == 'go'
    assert mon.assess(0.0099, 1e-3, 0.01, k=0.0) == 'go'
    assert mon.assess(0.0101, 1e-3, 0.01, k=0.0) == 'nogo'


def _params_file(path: Path, monitor: Any = None, node_key: str = 'kew_estimator') -> Path:
    doc = yaml.safe_load(REFERENCE.read_text())
    ros = doc.pop('/**')['ros__parameters']
    if monitor is not None:
        ros['monitor'] = monitor
    path.write_text(yaml.safe_dump({node_key: {'ros__parameters': ros}}))
    return path


def test_load_monitor_config(tmp_path: Path) -> None:
    """The monitor section is read from the ICD parameter file, with the IRU rate."""
    path = _params_file(tmp_path / 'p.yaml', {'tolerance': TOLERANCE, 'nominal': {'x_cg': 0.001},
                                              'sigma_factor': 2})
    cfg = mon.load_monitor_config(str(path))
    assert cfg.tolerance == TOLERANCE
    assert cfg.nominal == {'x_cg': 0.001}
    assert cfg.sigma_factor == 2.0
    assert cfg.iru_rate_hz == pytest.approx(100.0)
    assert cfg.source == str(path)
    # ROS 2's wildcard node key, and no monitor section at all
    bare = mon.load_monitor_config(str(_params_file(tmp_path / 'q.yaml', node_key='/**')))
    assert bare.tolerance == {} and bare.sigma_factor == mon.DEFAULT_SIGMA_FACTOR


@pytest.mark.parametrize('section,named', [
    ({'tolerance': {'x_cg': -0.01}}, 'monitor.tolerance.x_cg'),
    ({'tolerance': {'x_cg': 0.0}}, 'monitor.tolerance.x_cg'),
    ({'tolerance': {'xcg': 0.01}}, 'monitor.tolerance.xcg'),
    ({'tolerance': {'x_cg': 'wide'}}, 'monitor.tolerance.x_cg'),
    ({'tolerance': {'x_cg': True}}, 'monitor.tolerance.x_cg'),
    ({'tolerance': [0.01]}, 'monitor.tolerance'),
    ({'nominal': {'y_cg': float('nan')}}, 'monitor.nominal.y_cg'),
    ({'sigma_factor': -1}, 'monitor.sigma_factor'),
    ({'tolerances': {}}, 'monitor.tolerances'),
    ([1, 2], 'monitor'),
])
def test_monitor_config_refused(tmp_path: Path, section: Any, named: str) -> None:
    """A typo or an impossible value is refused with one line naming the key."""
    path = _params_file(tmp_path / 'p.yaml', section)
    with pytest.raises(mon.MonitorConfigError) as err:
        mon.load_monitor_config(str(path))
    assert named in str(err.value) and '\n' not in str(err.value)


def test_monitor_config_unreadable(tmp_path: Path) -> None:
    """Missing files, bad YAML and a file without the node key are refused too."""
    bad = tmp_path / 'bad.yaml'
    bad.write_text('kew_estimator: [unclosed\n')
    other = tmp_path / 'other.yaml'
    other.write_text(yaml.safe_dump({'some_node': {'ros__parameters': {}}}))
    for path, text in ((tmp_path / 'none.yaml', 'cannot read'), (bad, 'not valid YAML'),
                       (other, 'ros__parameters: missing')):
        with pytest.raises(mon.MonitorConfigError, match=text):
            mon.load_monitor_config(str(path))


def test_cli_refuses_bad_params(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """``kew-estimator monitor`` exits 2 with one line before it binds or joins DDS."""
    path = _params_file(tmp_path / 'p.yaml', {'tolerance': {'x_cg': -1.0}})
    assert mon.main(['--params', str(path), '--port', '0']) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith('kew-estimator monitor: monitor.tolerance.x_cg') and '\n' not in err
    assert mon.main(['--port', '70000']) == 2


# --- state: history, flights, staleness ----------------------------------------------------

def test_history_is_incremental() -> None:
    """The page gets only the points newer than the ones it holds."""
    state = make_state(history_period=0.0)
    for k in range(10):
        feed(state, 100.0 + 0.01 * k)
    full = state.snapshot()
    assert full['flight'] == 1 and full['history']['reset']   # the page had flight 0
    points = full['history']['points']
    assert [p[0] for p in points] == list(range(1, 11))
    assert points[0][1] == 100.0 and points[0][2][3] == 0.005
    assert full['history']['t0'] == 100.0
    feed(state, 100.2)
    part = state.snapshot(since=10, flight=1)
    assert not part['history']['reset']
    assert [p[0] for p in part['history']['points']] == [11]
    assert state.snapshot(since=11, flight=1)['history']['points'] == []
    # a page ahead of the server (the monitor restarted) gets everything again
    again = state.snapshot(since=500, flight=1)
    assert again['history']['reset'] and len(again['history']['points']) == 11


def test_history_decimation_keeps_the_whole_flight() -> None:
    """Stored points are at least history_period apart; a full history halves itself."""
    state = make_state(history_period=0.02, max_points=100)
    for k in range(1000):   # 10 s at 100 Hz
        feed(state, 100.0 + 0.01 * k)
    snap = state.snapshot()
    pts = snap['history']['points']
    assert len(pts) <= 100
    assert pts[0][1] == 100.0 and pts[-1][1] >= 109.9
    seqs = [p[0] for p in pts]
    assert seqs == sorted(seqs)
    # the latest estimate is never decimated away
    assert snap['estimate']['t'] == pytest.approx(109.99)


def test_new_flight_when_time_goes_back_or_jumps() -> None:
    """A replay (time backwards) or a much later flight restarts the history."""
    state = make_state(history_period=0.0)
    feed(state, 100.0)
    feed(state, 100.01)
    assert state.snapshot()['flight'] == 1
    feed(state, 50.0)
    snap = state.snapshot(since=2, flight=1)
    assert snap['flight'] == 2 and snap['history']['reset']
    assert [p[1] for p in snap['history']['points']] == [50.0]
    feed(state, 50.0 + mon.NEW_FLIGHT_GAP_S + 1.0)
    assert state.snapshot()['flight'] == 3


def test_staleness_and_banner() -> None:
    """Ages come from the monitor's clock at receipt; the banner says what is missing."""
    clock = FakeClock()
    state = make_state(clock, stale_after=1.0, diag_stale_after=3.0)
    snap = state.snapshot()
    assert snap['banner']['mode'] == 'waiting'
    assert snap['staleness']['estimate']['text'] == 'no estimate yet'

    state.on_diagnostics([filter_status()])
    feed(state, 100.0)
    clock.now += 0.2
    snap = state.snapshot()
    assert snap['banner'] == {'mode': 'active', 'level': 'ok', 'title': 'ACTIVE',
                              'detail': 'estimating c.g. and misalignments'}
    assert not snap['staleness']['estimate']['stale']
    assert snap['estimate']['age_s'] == pytest.approx(0.2)

    clock.now += 3.0   # estimates stopped 3.2 s ago, diagnostics 3.2 s ago too
    snap = state.snapshot()
    assert snap['staleness']['estimate']['text'] == 'no estimate for 3.2 s'
    assert snap['banner']['mode'] == 'silent'
    assert snap['banner']['detail'] == 'no diagnostics from the node for 3.2 s'

    state.on_diagnostics([filter_status()])   # the node is up, its input is quiet
    snap = state.snapshot()
    assert snap['banner']['mode'] == 'quiet'
    assert snap['banner']['detail'].startswith('no estimate for 3.2 s; last filter mode')
    assert snap['estimate']['stale'] and snap['estimate']['x']['x_cg'] == 0.005


def test_flight_complete_when_the_iru_input_ended() -> None:
    """
    Estimates stopped and the node says its IRU input stopped: the flight is complete.

    The final values and the verdict stay; no red staleness bar; input rows that
    went quiet with the flight are information, not warnings. Estimates stopping while
    the IRU still arrives stays a fault (``quiet``).
    """
    clock = FakeClock()
    state = make_state(clock, stale_after=1.0)
    state.on_diagnostics([filter_status()])
    for k in range(200):
        feed(state, 1765000000.0 + 0.01 * k)
    clock.now += 5.0
    state.on_diagnostics([filter_status(), (mon.INPUTS_STATUS, 2,
                                            'no IRU sample on /kew/iru for 5.0 s',
                                            [('iru_age_s', '5.000')])])
    snap = state.snapshot()
    assert snap['banner']['mode'] == 'complete' and snap['banner']['level'] == 'complete'
    assert snap['banner']['title'] == 'FLIGHT COMPLETE \u2014 FINAL VALUES'
    assert snap['banner']['detail'].startswith('last estimate at T+1.990 s (5.0 s ago)')
    assert snap['verdict']['overall'] == 'go'
    assert snap['staleness']['estimate']['stale']
    assert snap['staleness']['estimate']['text'] == ''
    rows = {r['key']: r for r in snap['health']}
    assert rows['inputs']['level'] == 'info'
    assert snap['clock'] == {'t0': 1765000000.0, 'start_utc': '2025-12-06 05:46:40.000 UTC',
                             'elapsed_s': pytest.approx(1.99), 'elapsed': 'T+1.990 s'}
    # the fall-back without an inputs status: the node's IRU rate went to zero
    assert mon.input_ended(None, {'iru_rate_hz': '0.0'}, 1.0)
    assert not mon.input_ended(None, {'iru_rate_hz': '99.0'}, 1.0)
    assert not mon.input_ended(None, {}, 1.0)
    # the IRU comes back but estimates do not: a fault again
    state.on_diagnostics([filter_status(), (mon.INPUTS_STATUS, 0, 'arriving',
                                            [('iru_age_s', '0.010')])])
    snap = state.snapshot()
    assert snap['banner']['mode'] == 'quiet'
    assert snap['staleness']['estimate']['text'] == 'no estimate for 5.0 s'


def test_times_from_the_start_of_the_flight() -> None:
    assert mon.flight_time_text(1765000012.5, 1765000010.0) == 'T+2.500 s'
    assert mon.flight_time_text(None, 1.0) == '-'
    assert mon.utc_text(0.0) == '1970-01-01 00:00:00.000 UTC'
    assert mon.utc_text(math.nan) == ''
    rows = mon.filter_rows({'t': '1765000012.5'}, 1765000010.0)
    assert rows == [{'label': 'status time', 'value': 'T+2.500 s'}]


def test_several_parameter_files_later_wins(tmp_path: Path) -> None:
    """The vehicle's file for the IRU rate, then the example for the tolerances."""
    example = REPO / 'config' / 'monitor_example.yaml'
    cfg = mon.load_monitor_configs([str(REFERENCE), str(example)])
    assert cfg.tolerance == TOLERANCE and cfg.sigma_factor == 3.0
    assert cfg.iru_rate_hz == pytest.approx(100.0) and cfg.source == str(example)
    # the example is the section as it goes into a parameter file: under ros__parameters
    doc = yaml.safe_load(example.read_text())
    assert set(doc) == {'/**'} and set(doc['/**']) == {'ros__parameters'}
    assert mon.load_monitor_config(str(example)).tolerance == TOLERANCE
    other = _params_file(tmp_path / 'p.yaml', {'tolerance': {'x_cg': 0.005}})
    assert mon.load_monitor_configs([str(example), str(other)]).tolerance == {'x_cg': 0.005}
    # a later file without a section keeps the earlier section
    assert mon.load_monitor_configs([str(example), str(REFERENCE)]).tolerance == TOLERANCE
    bad = _params_file(tmp_path / 'bad.yaml', {'tolerance': {'x_cg': -1.0}})
    with pytest.raises(mon.MonitorConfigError, match='monitor.tolerance.x_cg'):
        mon.load_monitor_configs([str(bad), str(example)])


@pytest.mark.parametrize('mode,level,title', [
    ('active', 'ok', 'ACTIVE'), ('frozen', 'warn', 'FROZEN'), ('off', 'info', 'THRUSTER OFF'),
    ('none', 'error', 'NO IRU DATA'), ('warp', 'warn', 'WARP'),
])
def test_banner_modes(mode: str, level: str, title: str) -> None:
    """Every filter mode of the node has its own banner."""
    b = mon.banner(mode, 'msg', 0.1, 0.1, 1.0, 3.0)
    assert (b['mode'], b['level'], b['title']) == (mode, level, title)


def test_verdicts_and_health() -> None:
    """Verdicts per toleranced state and overall; health rows with levels."""
    clock = FakeClock()
    state = make_state(clock)
    state.on_diagnostics([filter_status(), (mon.INPUTS_STATUS, 1, 'no valve command', []),
                          ('some other node', 2, 'ignored', [])])
    feed(state, 100.0, x_cg=0.005)
    snap = state.snapshot()
    assert snap['verdict']['overall'] == 'go'
    assert snap['verdict']['states']['x_cg']['verdict'] == 'go'
    assert snap['verdict']['states']['x_cg']['bound'] == pytest.approx(3e-4)
    feed(state, 100.01, x_cg=0.02)
    assert state.snapshot()['verdict']['overall'] == 'nogo'
    feed(state, 100.02, x_cg=0.0099)
    assert state.snapshot()['verdict']['overall'] == 'marginal'
    rows = {r['key']: r for r in state.snapshot()['health']}
    assert rows['inputs'] == {'key': 'inputs', 'label': 'inputs',
                              'value': 'no valve command', 'level': 'warn'}
    assert rows['iru_rate_hz']['value'] == '99.5 Hz (expected 100)'
    assert rows['iru_rate_hz']['level'] == 'ok'
    assert rows['late_valve']['level'] == 'warn' and rows['late_iru']['level'] == 'ok'
    assert rows['samples_rejected']['value'] == '2 (duplicate 2)'
    assert rows['latency_ms']['value'] == 'p50 1.50 ms'   # the NaN p99 is left out
    # a tolerance for a state the node does not estimate is reported, not judged
    cfg = mon.MonitorConfig(tolerance={'z_cg': 0.01})
    v = mon.verdicts(NAMES, [0.0] * 7, [1e-4] * 7, cfg)
    assert v == {'overall': 'none', 'states': {}, 'missing': ['z_cg']}


def test_node_restart_counted() -> None:
    """A processed-sample counter going back means the node restarted."""
    state = make_state()
    state.on_diagnostics([filter_status(500)])
    state.on_diagnostics([filter_status(600)])
    state.on_diagnostics([filter_status(3)])
    assert state.snapshot()['node_restarts'] == 1


def test_snapshot_is_strict_json() -> None:
    """NaN and infinity become null, so the browser's JSON.parse accepts every answer."""
    state = make_state(history_period=0.0)
    state.on_state(100.0, NAMES, [math.nan] * 7, [math.inf] * 7)
    state.on_cg(100.0, math.nan, 0.0, 0.0)
    text = json.dumps(state.snapshot(), allow_nan=False)
    snap = json.loads(text)
    assert snap['estimate']['x']['x_cg'] is None
    assert snap['history']['points'][0][2][0] is None
    assert snap['verdict']['overall'] == 'nogo'


def test_snapshot_shape() -> None:
    """The keys the page reads are all there, before and after data."""
    keys = {'server', 'config', 'flight', 'names', 'params', 'history', 'estimate', 'cg',
            'filter', 'inputs', 'staleness', 'banner', 'verdict', 'health', 'filter_rows',
            'counts', 'node_restarts', 'kinds', 'clock'}
    state = make_state()
    empty = state.snapshot()
    assert set(empty) == keys
    assert empty['estimate'] is None and empty['cg'] is None and empty['filter'] is None
    feed(state, 100.0)
    state.on_cg(100.0, 0.005, 0.003, 0.0)
    state.on_diagnostics([filter_status()])
    snap = state.snapshot()
    assert set(snap) == keys
    assert snap['params'] == ['x_cg', 'y_cg', 'dtheta1', 'dphi1']
    assert set(snap['estimate']) == {'t', 'x', 'sigma', 'age_s', 'stale', 'rate_hz'}
    assert set(snap['cg']) == {'t', 'x', 'y', 'z', 'age_s'}
    assert snap['filter']['mode'] == 'active' and snap['filter']['level_name'] == 'ok'
    assert snap['config']['tolerance'] == TOLERANCE
    assert snap['counts'] == {'state': 1, 'cg': 1, 'diagnostics': 1}


def test_kinds_from_the_icd() -> None:
    """Each state's display unit comes from the ICD's state kinds, not from its name."""
    state = make_state()
    names = ('p', 'q', 'r', 'x_cg', 'dtheta1', 'k_dvt1', 'flexv_dvt1_x', 'torque_x_dvt1',
             'brand_new')
    state.on_state(10.0, names, [0.0] * len(names), [1e-3] * len(names))
    snap = state.snapshot()
    kinds = snap['kinds']
    # the c.g. panel's units are there even when z_cg is not estimated
    assert set(kinds) == set(names) | {'y_cg', 'z_cg'}
    for name in kinds:
        if name == 'brand_new':
            assert kinds[name] == {'kind': 'unknown', 'unit': '', 'display_unit': '',
                                   'display_scale': 1.0, 'parameter': False}
            continue
        k = icd.state_kind(name)
        assert kinds[name] == {'kind': k.name, 'unit': k.unit, 'display_unit': k.display_unit,
                               'display_scale': k.display_scale, 'parameter': k.parameter}
    # issue 21: a thrust factor is no angle, an elastic velocity no angle either
    assert kinds['k_dvt1']['display_unit'] != 'mrad'
    assert kinds['flexv_dvt1_x']['display_unit'] == 'mm/s'
    assert kinds['x_cg']['display_unit'] == 'mm' and kinds['p']['display_unit'] == 'mrad/s'
    assert snap['params'] == [n for n in names if n not in ('p', 'q', 'r')]
    json.dumps(snap, allow_nan=False)


# --- HTTP server ---------------------------------------------------------------------------

@pytest.fixture
def server():
    """A monitor server on a free loopback port, serving a state with one estimate."""
    state = make_state(clock=time.monotonic)
    feed(state, 100.0)
    state.on_cg(100.0, 0.005, 0.003, 0.0)
    srv = mon.MonitorServer('127.0.0.1', 0, state)
    thread = threading.Thread(target=srv.serve_forever, kwargs={'poll_interval': 0.05},
                              daemon=True)
    thread.start()
    try:
        yield srv
    finally:
        srv.shutdown()
        srv.server_close()
        thread.join(timeout=10)


def request(srv: mon.MonitorServer, path: str, method: str = 'GET',
            headers: Optional[dict] = None) -> tuple[int, dict, bytes]:
    """Send one request; return status, headers and body."""
    host, port = srv.server_address[:2]
    conn = http.client.HTTPConnection(host, port, timeout=30)
    try:
        conn.putrequest(method, path, skip_host=bool(headers and 'Host' in headers),
                        skip_accept_encoding=True)
        for k, v in (headers or {}).items():
            conn.putheader(k, v)
        conn.endheaders()
        resp = conn.getresponse()
        return resp.status, {k.lower(): v for k, v in resp.getheaders()}, resp.read()
    finally:
        conn.close()


def test_assets_served_from_memory(server: mon.MonitorServer) -> None:
    """The page, its script and style come from the allow-list, with a strict CSP."""
    for path, ctype in (('/', 'text/html'), ('/index.html', 'text/html'),
                        ('/monitor.js', 'text/javascript'), ('/monitor.css', 'text/css'),
                        ('/monitor.js?v=2', 'text/javascript')):
        status, headers, body = request(server, path)
        assert status == 200, path
        assert headers['content-type'].startswith(ctype)
        assert int(headers['content-length']) == len(body) > 100
        assert "default-src 'none'" in headers['content-security-policy']
        assert headers['x-content-type-options'] == 'nosniff'
    _, _, page = request(server, '/')
    # no inline script (the CSP forbids it) and nothing from elsewhere
    assert b'<script src="/monitor.js"></script>' in page
    for asset in mon.ASSETS.values():
        assert b'http://' not in asset[1] and b'https://' not in asset[1]
        assert b'//cdn' not in asset[1]


def test_assets_are_the_package_files() -> None:
    """What is served is the package's static files, read through importlib.resources."""
    from importlib import resources

    static = resources.files('kew_estimator.apps.monitor').joinpath('static')
    for path, name in (('/', 'index.html'), ('/index.html', 'index.html'),
                       ('/monitor.css', 'monitor.css'), ('/monitor.js', 'monitor.js')):
        assert mon.ASSETS[path][1] == static.joinpath(name).read_bytes(), path
    assert {p.name for p in static.iterdir()} == {'index.html', 'monitor.css', 'monitor.js'}


@pytest.mark.parametrize('path', [
    '/etc/passwd', '/../kew_estimator/apps/monitor.py', '/%2e%2e/%2e%2e/etc/passwd',
    '//etc/passwd', '/monitor.js/..', '/./monitor.js', '/MONITOR.JS', '/monitor.py',
    '/kew_estimator/apps/monitor.py', '/README.md', '/api', '/api/state/', '/api/state/../..',
    '/index.html%00', '/favicon.ico', '..', '../../etc/passwd', '/%00', '/?/../etc/passwd/',
    '/static/index.html', '/static/monitor.js', '/kew_estimator/apps/monitor/static/index.html',
    '/kew_estimator/apps/monitor/server.py', '/__init__.py',
])
def test_only_allow_listed_paths(server: mon.MonitorServer, monkeypatch: pytest.MonkeyPatch,
                                 path: str) -> None:
    """Anything but the allow-list is 404, and no request ever opens a file."""
    opened: list = []

    def no_open(*args: Any, **kwargs: Any) -> Any:
        opened.append(args[:1])
        raise AssertionError(f'the server opened {args[:1]}')

    monkeypatch.setattr(builtins, 'open', no_open)
    monkeypatch.setattr(io, 'open', no_open)
    status, headers, body = request(server, path)
    expected = 200 if path == '/?/../etc/passwd/' else 404   # that is '/' with a query
    assert status == expected, (path, status, body[:200])
    if expected == 404:
        assert body == b'not found\n'
    assert opened == []


def test_methods_and_host_header(server: mon.MonitorServer) -> None:
    """Only GET and HEAD; a foreign Host header is refused while bound to loopback."""
    for method in ('POST', 'PUT', 'DELETE', 'PATCH', 'OPTIONS'):
        status, headers, _ = request(server, '/api/state', method=method)
        assert status == 405 and headers['allow'] == 'GET, HEAD'
    status, headers, body = request(server, '/api/state', method='HEAD')
    assert status == 200 and body == b'' and int(headers['content-length']) > 100
    port = server.server_address[1]
    for host in (f'localhost:{port}', f'127.0.0.1:{port}', 'localhost', f'[::1]:{port}'):
        assert request(server, '/', headers={'Host': host})[0] == 200, host
    for host in (f'attacker.example:{port}', 'attacker.example', f'10.0.0.1:{port}', ''):
        assert request(server, '/', headers={'Host': host})[0] == 403, host


def test_host_header_not_checked_when_exposed() -> None:
    """Bound to all interfaces (range network), any Host is fine."""
    srv = mon.MonitorServer('0.0.0.0', 0, make_state())
    try:
        assert not srv.loopback_only
    finally:
        srv.server_close()
    for host, loop in (('127.0.0.1', True), ('::1', True), ('localhost', True),
                       ('0.0.0.0', False), ('192.168.1.5', False)):
        assert mon._is_loopback(host) is loop


def test_api_state(server: mon.MonitorServer) -> None:
    """``/api/state`` is strict JSON, never cached, incremental with ``since``."""
    status, headers, body = request(server, '/api/state')
    assert status == 200
    assert headers['content-type'] == 'application/json'
    assert headers['cache-control'] == 'no-store'
    snap = json.loads(body)
    assert snap['estimate']['x']['x_cg'] == 0.005 and snap['cg']['x'] == 0.005
    assert snap['verdict']['overall'] == 'go'
    assert snap['banner']['mode'] == 'silent'   # an estimate, but no diagnostics
    assert len(snap['history']['points']) == 1
    seq, flight = snap['history']['seq'], snap['flight']
    _, _, body = request(server, f'/api/state?since={seq}&flight={flight}')
    assert json.loads(body)['history']['points'] == []
    for bad in ('since=abc', 'since=-1', 'flight=1e3', 'since=99999999999999999999'):
        assert request(server, f'/api/state?{bad}')[0] == 400, bad


# --- over DDS ------------------------------------------------------------------------------

from test_node import kew_cmd, ros_env  # noqa: E402  (shared DDS helpers)


class Proc:
    """A subprocess whose combined output goes to a log file; stopped in ``finally``."""

    def __init__(self, cmd: list[str], env: dict[str, str], log: Path) -> None:
        self.log = log
        self._fh = open(log, 'wb')
        self.proc = subprocess.Popen(cmd, env=env, stdout=self._fh, stderr=subprocess.STDOUT,
                                     cwd=str(REPO))

    def output(self) -> str:
        """Everything printed so far."""
        if not self._fh.closed:
            self._fh.flush()
        return self.log.read_text(errors='replace')

    def wait_for(self, text: str, timeout: float = TIMEOUT) -> str:
        """Wait until a line containing ``text`` was printed; return that line."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in self.output().splitlines():
                if text in line:
                    return line
            if self.proc.poll() is not None:
                break
            time.sleep(0.1)
        raise AssertionError(f'{text!r} not printed:\n{self.output()}')

    def stop(self, timeout: float = 60.0) -> Optional[int]:
        """SIGINT, then SIGKILL after ``timeout``; return the exit status."""
        try:
            if self.proc.poll() is None:
                self.proc.send_signal(signal.SIGINT)
            try:
                return self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
                return None
        finally:
            self._fh.close()


def start_monitor(params: Path, env: dict[str, str], log: Path) -> tuple[Proc, str]:
    """Start ``kew-estimator monitor`` on a free port; return it and its URL."""
    proc = Proc(kew_cmd() + ['monitor', '--params', str(params), '--port', '0'], env, log)
    line = proc.wait_for('serving http://')
    return proc, line.split('serving ', 1)[1].split()[0]


def get_state(url: str) -> dict:
    """GET the monitor's /api/state."""
    import urllib.request

    with urllib.request.urlopen(url + 'api/state', timeout=30) as resp:
        return json.loads(resp.read())


def wait_until(cond: Callable[[], Any], timeout: float = TIMEOUT, period: float = 0.1) -> Any:
    """Poll ``cond()`` until it returns something true; return it (None on timeout)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = cond()
        if got:
            return got
        time.sleep(period)
    return None


class Probe:
    """A test-side DDS participant in its own rclpy context, spun in a thread."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f'monitor_probe_{os.getpid()}', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def subscribe(self, topic: str, msg_type: type) -> list:
        """Collect messages of ``topic`` (reliable) into the returned list."""
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        box: list = []

        def take(msg: Any) -> None:
            with self.lock:
                box.append(msg)

        self.node.create_subscription(
            msg_type, topic, take, QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        return box

    def close(self) -> None:
        """Leave the domain."""
        self._stop.set()
        self._thread.join(timeout=10)
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


@pytest.mark.slow
@pytest.mark.dds
def test_monitor_survives_publisher_restart_and_silence(tmp_path: Path, domain: int) -> None:
    """
    Over DDS: the monitor shows a fake node's outputs, their staleness, and a restart.

    A test-side publisher stands in for the node (its topics and statuses), stops (the
    page must call the estimate stale), and comes back as a new participant whose
    sample counter starts again (a restarted node): the monitor takes it up.
    """
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import PointStamped
    from rclpy.context import Context
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    params = _params_file(tmp_path / 'p.yaml', {'tolerance': TOLERANCE})
    monitor, url = start_monitor(params, ros_env(domain), tmp_path / 'monitor.log')

    def fake_node(t0: float, n: int, processed0: int) -> None:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        node = rclpy.create_node('kew_estimator', context=ctx)
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        try:
            state = node.create_publisher(JointState, '/kew/estimate/state', qos)
            cg = node.create_publisher(PointStamped, '/kew/estimate/cg', qos)
            diag = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
            assert wait_until(lambda: state.get_subscription_count() and
                              cg.get_subscription_count() and
                              diag.get_subscription_count()), monitor.output()
            time.sleep(0.5)
            for k in range(n):
                t = t0 + 0.01 * k
                sec, nsec = int(t), int(round((t - int(t)) * 1e9))
                x = [0.0, 0.0, 0.0, 0.004 + 1e-6 * k, 0.003, 0.01, 0.01]
                js = JointState(name=list(NAMES), position=x, velocity=[1e-3] * 7)
                js.header.stamp.sec, js.header.stamp.nanosec = sec, nsec
                state.publish(js)
                p = PointStamped()
                p.header = js.header
                p.header.frame_id = 'kew_body'
                p.point.x, p.point.y = js.position[3], 0.003
                cg.publish(p)
                if k % 20 == 0:
                    st = DiagnosticStatus(level=DiagnosticStatus.OK, name=mon.FILTER_STATUS,
                                          message='estimating c.g. and misalignments',
                                          values=[KeyValue(key='mode', value='active'),
                                                  KeyValue(key='samples_processed',
                                                           value=str(processed0 + k))])
                    diag.publish(DiagnosticArray(status=[st]))
                time.sleep(0.01)
            for pub in (state, cg):
                pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10.0))
        finally:
            node.destroy_node()
            rclpy.try_shutdown(context=ctx)

    try:
        fake_node(2000.0, 100, 400)
        snap = wait_until(lambda: (lambda s: s if s['counts']['state'] >= 100 else None)(
            get_state(url)), timeout=30)
        assert snap, get_state(url)['counts']
        assert snap['estimate']['x']['x_cg'] == pytest.approx(0.004 + 99e-6, abs=0)
        assert snap['cg']['x'] == snap['estimate']['x']['x_cg']
        assert snap['flight'] == 1 and snap['node_restarts'] == 0
        # silent: the estimate goes stale, the page says for how long
        snap = wait_until(lambda: (lambda s: s if s['staleness']['estimate']['stale']
                                   and s['banner']['mode'] == 'silent' else None)(
            get_state(url)), timeout=30)
        assert snap and snap['staleness']['estimate']['text'].startswith('no estimate for ')
        # restarted (and replaying, so estimate time goes back): a new flight
        fake_node(2000.0, 50, 0)
        snap = wait_until(lambda: (lambda s: s if s['counts']['state'] >= 150 else None)(
            get_state(url)), timeout=30)
        assert snap, get_state(url)['counts']
        assert snap['flight'] == 2 and snap['node_restarts'] == 1
        assert snap['estimate']['x']['x_cg'] == pytest.approx(0.004 + 49e-6, abs=0)
    finally:
        rc = monitor.stop()
    assert rc == 0, monitor.output()
    assert 'Traceback' not in monitor.output()


# --- the page in a browser -----------------------------------------------------------------

#: Put the pipe ends on fds 3 and 4, then exec chromium (dash cannot redirect fds > 9).
_FD_TRAMPOLINE = '''
import fcntl, os, sys
r, w = (fcntl.fcntl(int(fd), fcntl.F_DUPFD, 10) for fd in sys.argv[1:3])
os.dup2(r, 3)
os.dup2(w, 4)
os.execv(sys.argv[3], sys.argv[3:])
'''


class Chromium:
    """
    Headless chromium driven over the DevTools protocol on a pipe.

    ``--remote-debugging-pipe`` makes chromium read commands from fd 3 and write
    replies and events to fd 4, each a JSON text ended by NUL.

    Parameters
    ----------
    exe : str
        The chromium executable.
    profile : Path
        A fresh ``--user-data-dir``.
    log : Path
        Chromium's own output.
    size : (int, int)
        Window size, px.
    """

    def __init__(self, exe: str, profile: Path, log: Path, size: tuple[int, int] = (1400, 1000)
                 ) -> None:
        cmd_r, cmd_w = os.pipe()      # we write commands, chromium reads them on fd 3
        ev_r, ev_w = os.pipe()        # chromium writes on fd 4, we read
        flags = ['--headless', '--no-sandbox', '--disable-gpu',
                 '--disable-background-networking', '--disable-component-update',
                 '--disable-sync', '--no-first-run', '--no-default-browser-check',
                 '--disable-dev-shm-usage', '--remote-debugging-pipe',
                 f'--user-data-dir={profile}', f'--window-size={size[0]},{size[1]}',
                 'about:blank']
        self._log = open(log, 'wb')
        self.proc = subprocess.Popen([sys.executable, '-c', _FD_TRAMPOLINE, str(cmd_r),
                                      str(ev_w), exe] + flags,
                                     pass_fds=(cmd_r, ev_w), stdout=self._log,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        os.close(cmd_r)
        os.close(ev_w)
        self._w = cmd_w
        self._r = ev_r
        self._next = 0
        self._replies: dict[int, dict] = {}
        self._cond = threading.Condition()
        self.events: list[dict] = []
        self.size = size
        self.session: Optional[str] = None
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        buf = b''
        while True:
            try:
                chunk = os.read(self._r, 1 << 16)
            except OSError:
                chunk = b''
            if not chunk:
                with self._cond:
                    self._replies[-1] = {'error': 'chromium closed the pipe'}
                    self._cond.notify_all()
                return
            buf += chunk
            while b'\0' in buf:
                raw, buf = buf.split(b'\0', 1)
                msg = json.loads(raw)
                with self._cond:
                    if 'id' in msg:
                        self._replies[msg['id']] = msg
                    else:
                        self.events.append(msg)
                    self._cond.notify_all()

    def call(self, method: str, params: Optional[dict] = None, session: bool = True,
             timeout: float = TIMEOUT) -> dict:
        """Send one command and return its ``result`` (AssertionError on an error)."""
        with self._cond:
            self._next += 1
            mid = self._next
        msg: dict[str, Any] = {'id': mid, 'method': method, 'params': params or {}}
        if session and self.session:
            msg['sessionId'] = self.session
        os.write(self._w, json.dumps(msg).encode() + b'\0')
        deadline = time.monotonic() + timeout
        with self._cond:
            while mid not in self._replies and -1 not in self._replies:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f'chromium did not answer {method} in {timeout} s')
                self._cond.wait(left)
            reply = self._replies.pop(mid, None) or self._replies[-1]
        if 'error' in reply:
            raise AssertionError(f'{method}: {reply["error"]}')
        return reply['result']

    def open(self, url: str) -> None:
        """Open a page target, attach to it and navigate to ``url``."""
        target = self.call('Target.createTarget', {'url': 'about:blank'}, session=False)
        self.session = self.call('Target.attachToTarget',
                                 {'targetId': target['targetId'], 'flatten': True},
                                 session=False)['sessionId']
        self.call('Runtime.enable')
        self.call('Page.enable')
        self.call('Emulation.setDeviceMetricsOverride',
                  {'width': self.size[0], 'height': self.size[1], 'deviceScaleFactor': 1,
                   'mobile': False})
        self.call('Page.navigate', {'url': url})
        deadline = time.monotonic() + TIMEOUT
        while True:
            try:
                if self.js("document.readyState === 'complete' && location.href") == url:
                    return
            except AssertionError:   # the old document went away under the evaluation
                pass
            if time.monotonic() > deadline:
                raise AssertionError(f'chromium did not load {url}')
            time.sleep(0.1)

    def js(self, expression: str) -> Any:
        """Evaluate ``expression`` in the page and return its value."""
        res = self.call('Runtime.evaluate', {'expression': expression, 'returnByValue': True})
        if 'exceptionDetails' in res:
            raise AssertionError(f'{expression}: {res["exceptionDetails"]}')
        return res['result'].get('value')

    def screenshot(self, path: Path) -> None:
        """Save the viewport as PNG."""
        data = self.call('Page.captureScreenshot', {'format': 'png'})['data']
        path.write_bytes(base64.b64decode(data))

    def page_errors(self) -> list[dict]:
        """Uncaught exceptions and console errors of the page so far."""
        with self._cond:
            return [e for e in self.events
                    if e.get('method') == 'Runtime.exceptionThrown'
                    or (e.get('method') == 'Runtime.consoleAPICalled'
                        and e['params'].get('type') == 'error')]

    def close(self) -> None:
        """Kill chromium (its whole process group) and close the pipes."""
        try:
            os.killpg(self.proc.pid, signal.SIGTERM)
        except ProcessLookupError:
            pass
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        for fd in (self._w, self._r):
            try:
                os.close(fd)
            except OSError:
                pass
        self._log.close()


@pytest.fixture(scope='module')
def chromium_exe() -> str:
    """Debian's chromium, which ``scripts/setup.sh --test`` installs (tests install nothing)."""
    exe = shutil.which('chromium')
    if exe is None:
        pytest.skip('chromium is not installed: `bash scripts/setup.sh --test` installs it '
                    '(as root), or `apt-get install -y chromium`')
    return exe


#: What the page shows of an element: its data-value, or '' when the element is missing.
_DATA = "(document.getElementById('{}') || {{dataset: {{}}}}).dataset.value || ''"


@pytest.mark.slow
@pytest.mark.dds
@pytest.mark.browser
def test_page_shows_live_estimates(tmp_path: Path, domain: int, chromium_exe: str) -> None:
    """
    End to end: bag -> ``play`` -> node -> monitor -> page in headless chromium.

    The page's c.g. must update while the flight plays and, once it is over, show
    exactly the last ``/kew/estimate/cg`` the node published; then it must say the
    flight is complete, keeping those values and the verdict. A screenshot is saved
    beside the test's other outputs.
    """
    from geometry_msgs.msg import PointStamped

    bag = REPO / 'bags' / 'case3'
    if not bag.exists():
        pytest.skip('bags/case3 not shipped')
    env = ros_env(domain)
    params = _params_file(tmp_path / 'monitor.yaml', {'tolerance': TOLERANCE})
    procs: list[Proc] = []
    browser: Optional[Chromium] = None
    probe: Optional[Probe] = None
    try:
        probe = Probe(domain)
        cg = probe.subscribe('/kew/estimate/cg', PointStamped)
        node = Proc(kew_cmd() + ['node', '--ros-args', '--params-file', str(REFERENCE)], env,
                    tmp_path / 'node.log')
        procs.append(node)
        monitor, url = start_monitor(params, env, tmp_path / 'monitor.log')
        procs.append(monitor)
        browser = Chromium(chromium_exe, tmp_path / 'chromium-profile',
                           tmp_path / 'chromium.log')
        browser.open(url)
        assert wait_until(lambda: browser.js('document.body.dataset.updates | 0') > 0), \
            browser.page_errors()
        assert browser.js("document.getElementById('banner').dataset.mode") in (
            'waiting', 'none', 'silent')

        # half speed: the page has the whole flight (20 s) to show its updates
        play = Proc(kew_cmd() + ['play', str(bag), '--rate', '0.5', '--wait-subscribers', '1',
                                 '--wait-timeout', str(TIMEOUT), '--settle', '1.0'],
                    env, tmp_path / 'play.log')
        procs.append(play)
        # the node's first estimate can take a while (start-up, compilation, discovery)
        assert wait_until(lambda: browser.js(_DATA.format('cg-t')), timeout=300), (
            node.output(), monitor.output(), play.output())
        first = float(browser.js(_DATA.format('cg-t')))
        seen = set()
        live = tmp_path / 'monitor-live.png'
        while play.proc.poll() is None:
            shown = (browser.js(_DATA.format('cg-t')), browser.js(_DATA.format('cg-x')))
            seen.add(shown)
            if len(seen) >= 5 and float(shown[0]) - first >= 6.0:
                browser.screenshot(live)   # mid-flight, for the README
                break
            time.sleep(0.2)
        assert play.proc.wait(timeout=600) == 0, play.output()
        assert len(seen) >= 2, f'the page showed only {seen} while the flight played'

        # the node releases its tail after one quiet reorder window; wait for the last one
        def settled() -> bool:
            with probe.lock:
                n = len(cg)
            time.sleep(2.0)
            with probe.lock:
                return n > 0 and len(cg) == n
        assert wait_until(settled, timeout=TIMEOUT, period=0.0), node.output()
        with probe.lock:
            last = cg[-1]
            n_cg = len(cg)
        assert n_cg > 500, n_cg
        stamp = last.header.stamp.sec + 1e-9 * last.header.stamp.nanosec

        def shown_as(key: str, value: float) -> bool:
            text = browser.js(_DATA.format(key))
            return bool(text) and float(text) == value

        def shows_last() -> bool:
            return shown_as('cg-x', last.point.x) and shown_as('cg-y', last.point.y)
        ok = wait_until(shows_last, timeout=30)
        shown = {k: browser.js(_DATA.format(k))
                 for k in ('cg-x', 'cg-y', 'cg-t', 'val-x_cg', 'val-y_cg')}
        assert ok, (shown, last.point, stamp)
        # the JS number is the float the node published, also on the parameter cards
        assert float(shown['cg-t']) == pytest.approx(stamp, abs=1e-6)
        assert float(shown['val-x_cg']) == last.point.x
        assert float(shown['val-y_cg']) == last.point.y
        assert browser.js("document.getElementById('val-x_cg').textContent") == \
            f'{last.point.x * 1e3:.3f}'
        # banner, verdict colouring and input health are on the page
        assert browser.js("document.getElementById('banner').dataset.mode") in (
            'active', 'frozen', 'off', 'complete')
        assert browser.js("document.getElementById('verdict').dataset.verdict") in (
            'go', 'nogo', 'marginal')
        assert browser.js("document.getElementById('card-x_cg').dataset.verdict") in (
            'go', 'nogo', 'marginal')
        keys = browser.js("[...document.querySelectorAll('#health tr')]"
                          ".map((r) => r.dataset.key)")
        assert {'iru_rate_hz', 'valve_rate_hz', 'late_iru', 'samples_rejected'} <= set(keys)
        assert browser.js('document.body.dataset.seq | 0') > 100   # the plotted history
        browser.screenshot(tmp_path / 'monitor.png')
        assert (tmp_path / 'monitor.png').stat().st_size > 10_000

        # the flight is over (the node says its IRU input ended): complete, with the
        # final values and the verdict kept, and no staleness bar; the page keeps polling
        verdict = browser.js("document.getElementById('verdict').dataset.verdict")
        assert wait_until(lambda: browser.js(
            "document.getElementById('banner').dataset.mode") == 'complete', timeout=30)
        assert browser.js("document.getElementById('verdict').dataset.verdict") == verdict
        assert browser.js("document.getElementById('staleness').hidden") is True
        assert float(browser.js(_DATA.format('val-x_cg'))) == last.point.x
        assert browser.page_errors() == []
    finally:
        if browser is not None:
            browser.close()
        codes = [p.stop() for p in reversed(procs)]
        if probe is not None:
            probe.close()
    assert codes[0] == 0 or codes[0] is None, procs[-1].output()   # play ended by itself
    assert all(c == 0 for c in codes[1:]), [p.output() for p in procs]


# --- the page in a browser, fed a reduced flight (no DDS) -----------------------------------

def reduce_case3(out: Path) -> Path:
    """Reduce the shipped case 3 with the reference parameters into ``out``."""
    from kew_estimator.apps.reduce import main as reduce_main

    assert reduce_main([str(REPO / 'bags' / 'case3'), '--params', str(REFERENCE),
                        '--out', str(out), '--quiet']) == 0
    return out


def node_statuses(processed: int, t: float, iru_age: float) -> list:
    """The node's two statuses as the bridge hands them over (a good flight: all OK)."""
    filt = (mon.FILTER_STATUS, 0, 'estimating c.g. and misalignments; σ conservative '
            '(NIS/dof 0.21, below 0.25)',
            [('mode', 'active'), ('t', repr(t)), ('samples_processed', str(processed)),
             ('samples_rejected', '0'), ('iru_rate_hz', '100.0' if iru_age < 1 else '0.0'),
             ('valve_rate_hz', '140.0' if iru_age < 1 else '0.0'),
             ('iru_received', str(processed)), ('late_iru', '0'), ('late_valve', '0'),
             ('nis_mean_per_dof', '0.21'), ('switches', '0'), ('time_active', '8.0')])
    if iru_age < 1:
        inputs = (mon.INPUTS_STATUS, 0, 'IRU samples and valve commands arriving',
                  [('iru_age_s', f'{iru_age:.3f}'), ('valve_age_s', '0.005')])
    else:
        inputs = (mon.INPUTS_STATUS, 2, f'no IRU sample on /kew/iru for {iru_age:.1f} s',
                  [('iru_age_s', f'{iru_age:.3f}'), ('valve_age_s', f'{iru_age:.3f}')])
    return [filt, inputs]


def feed_flight(state: mon.MonitorState, csv_path: Path, clock: FakeClock) -> dict:
    """Give the state every record of a reduction as the node publishes it, at 100 Hz."""
    import numpy as np

    with csv_path.open() as fh:
        header = fh.readline().strip().split(',')
    names = json.loads((csv_path.parent / 'summary.json').read_text())['states']
    cols = [header.index(c) for c in ['t', *names, *(f'sigma_{n}' for n in names)]]
    data = np.loadtxt(csv_path, delimiter=',', skiprows=1, usecols=cols, ndmin=2)
    n = len(names)
    for i, row in enumerate(data):
        clock.now += 0.01
        t = float(row[0])
        state.on_state(t, names, row[1:1 + n].tolist(), row[1 + n:].tolist())
        cg = dict(zip(names, row[1:1 + n]))
        state.on_cg(t, cg['x_cg'], cg['y_cg'], 0.0)
        if i % 100 == 0:
            state.on_diagnostics(node_statuses(i + 1, t, 0.01))
    return {'names': names, 't0': float(data[0, 0]), 't_end': float(data[-1, 0]),
            'last': dict(zip(names, data[-1, 1:1 + n])), 'rows': len(data)}


@pytest.fixture(scope='module')
def flight_page(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """A monitor server (fake clock) holding case 3, and chromium at 1400 px on its page."""
    exe = shutil.which('chromium')
    if exe is None:
        pytest.skip('chromium is not installed (`bash scripts/setup.sh --test` installs it)')
    tmp = tmp_path_factory.mktemp('monitor_page')
    out = reduce_case3(tmp / 'case3')
    clock = FakeClock()
    cfg = mon.load_monitor_configs([str(REFERENCE), str(REPO / 'config' /
                                                        'monitor_example.yaml')])
    state = mon.MonitorState(cfg, clock=clock)
    flight = feed_flight(state, out / 'estimates.csv', clock)
    srv = mon.MonitorServer('127.0.0.1', 0, state)
    thread = threading.Thread(target=srv.serve_forever, kwargs={'poll_interval': 0.05},
                              daemon=True)
    thread.start()
    browser = Chromium(exe, tmp / 'profile', tmp / 'chromium.log', size=(1400, 1000))
    try:
        browser.open(srv.url)
        assert wait_until(lambda: browser.js('document.body.dataset.updates | 0') > 2,
                          timeout=60), browser.page_errors()
        yield SimpleNamespace(browser=browser, state=state, clock=clock, flight=flight,
                              out=tmp, config=cfg)
    finally:
        browser.close()
        srv.shutdown()
        srv.server_close()
        thread.join(timeout=10)


def _wait_drawn(browser: 'Chromium') -> None:
    """Wait for two more updates and a frame, so the page shows the state as it is now."""
    n = browser.js('document.body.dataset.updates | 0')
    assert wait_until(lambda: browser.js('document.body.dataset.updates | 0') >= n + 2,
                      timeout=30)
    browser.js('new Promise((ok) => requestAnimationFrame(() => ok(1)))')
    time.sleep(0.2)


@pytest.mark.browser
def test_page_units_per_state_kind(flight_page: Any) -> None:
    """Every state is shown in the display unit and scale of its kind (icd.state_kind)."""
    b, flight = flight_page.browser, flight_page.flight
    _wait_drawn(b)
    for name in flight['names']:
        if name in icd.RATE_NAMES:
            continue
        kind = icd.state_kind(name)
        unit = b.js(f"document.querySelector('#card-{name} .unit, #row-{name} .unit')"
                    '.textContent')
        assert unit == kind.display_unit, name
        x = flight['last'][name]
        assert b.js(f"document.getElementById('val-{name}').textContent") == \
            f'{x * kind.display_scale:.3f}', name
        assert float(b.js(_DATA.format(f'val-{name}'))) == x
    # issue 21: a thrust factor is no angle and an elastic velocity no angle either
    assert b.js("document.querySelector('#row-k_dvt1 .unit').textContent") == '%'
    assert b.js("document.querySelector('#row-flexv_dvt1_x .unit').textContent") == 'mm/s'
    assert b.js("document.getElementById('val-k_dvt1').textContent").startswith('100.')
    rates = b.js("document.getElementById('rates').textContent")
    assert rates.count('mrad/s') == 3


@pytest.mark.browser
def test_page_folds_considered_states_below_the_estimated(flight_page: Any) -> None:
    """Cards for the c.g. and misalignments; thrust factors and flex in a closed fold."""
    b, flight = flight_page.browser, flight_page.flight
    _wait_drawn(b)
    cards = b.js("[...document.querySelectorAll('#params .card')].map((c) => c.id)")
    params = [n for n in flight['names'] if icd.state_kind(n).parameter]
    assert cards == [f'card-{n}' for n in params] == [
        'card-x_cg', 'card-y_cg', 'card-dtheta1', 'card-dphi1']
    folded = b.js("[...document.querySelectorAll('#considered-table tr')].map((r) => r.id)")
    others = [n for n in flight['names'] if n not in params and n not in icd.RATE_NAMES]
    assert folded == [f'row-{n}' for n in others] and len(others) == 11
    assert b.js("document.getElementById('considered').open") is False
    assert not b.js("document.getElementById('considered').hidden")
    # folded: the rows take no room, and the fold sits below the last card
    assert b.js("document.getElementById('row-k_acs1').checkVisibility()") is False
    assert b.js("document.getElementById('considered').getBoundingClientRect().height") < 60
    fold_top = b.js("document.getElementById('considered').getBoundingClientRect().top")
    last_card = b.js("document.getElementById('card-dphi1').getBoundingClientRect().bottom")
    assert fold_top >= last_card
    assert '11 other states' in b.js("document.getElementById('considered-summary')"
                                     '.textContent')


@pytest.mark.browser
def test_page_axes_labels_fit_and_bands_inside(flight_page: Any) -> None:
    """Tick labels fit the left margin, the unit has its own strip, the band is inside."""
    b = flight_page.browser
    _wait_drawn(b)
    for name in ('x_cg', 'y_cg', 'dtheta1', 'dphi1'):
        ds = b.js(f"Object.assign({{}}, document.getElementById('plot-{name}').dataset)")
        assert float(ds['labelWidth']) + 4 <= float(ds['left']), (name, ds)
        labels = ds['ticks'].split()
        assert len(labels) >= 3, ds
        decimals = {len(t.split('.')[1]) if '.' in t else 0 for t in labels}
        assert len(decimals) == 1, labels        # one precision per axis, nothing cut
        assert ds['unit'] == icd.state_kind(name).display_unit
        lo, hi = float(ds['ylo']), float(ds['yhi'])
        assert lo <= float(ds['bandLo']) < float(ds['bandHi']) <= hi, (name, ds)
        tol = flight_page.config.tolerance[name] * icd.state_kind(name).display_scale
        assert lo <= -tol and hi >= tol        # the tolerance band's edges are in view


@pytest.mark.browser
def test_page_times_from_the_start_of_the_flight(flight_page: Any) -> None:
    """Times read T+ from the first estimate; the start is given once, in UTC."""
    b, flight = flight_page.browser, flight_page.flight
    _wait_drawn(b)
    elapsed = flight['t_end'] - flight['t0']
    assert b.js("document.getElementById('clock-elapsed').textContent") == f'T+{elapsed:.3f} s'
    start = b.js("document.getElementById('clock-start').textContent")
    assert start == 'flight start ' + mon.utc_text(flight['t0'])
    assert start.endswith(' UTC') and start.startswith('flight start 20')
    assert b.js("document.getElementById('cg-t').textContent") == f'T+{elapsed:.3f} s'
    assert float(b.js(_DATA.format('cg-t'))) == flight['t_end']   # the stamp itself kept
    page = b.js('document.body.innerText')
    assert '1765000' not in page                                 # no epoch seconds shown
    rows = b.js("[...document.querySelectorAll('#filter tr')].map((r) => r.textContent)")
    assert any(r.startswith('status timeT+') for r in rows), rows


@pytest.mark.browser
def test_page_no_horizontal_overflow(flight_page: Any) -> None:
    b = flight_page.browser
    _wait_drawn(b)
    assert b.js('document.documentElement.scrollWidth') <= 1400
    # with tolerances the hint on where they go stays out of the way
    assert b.js("document.getElementById('no-tolerances').hidden") is True


def test_page_says_where_tolerances_go() -> None:
    """Without tolerances the page names the section's place and the example file."""
    page = mon.ASSETS['/'][1].decode()
    hint = page[page.index('id="no-tolerances"'):]
    hint = hint[:hint.index('</div>')]
    assert '<code>monitor:</code>' in hint and '<code>ros__parameters:</code>' in hint
    assert 'config/monitor_example.yaml' in hint
    assert b"$('no-tolerances').hidden" in mon.ASSETS['/monitor.js'][1]


@pytest.mark.browser
def test_page_flight_complete_keeps_final_values_and_verdict(flight_page: Any) -> None:
    """After the flight: 'flight complete, final values', the verdict kept, no red bar."""
    b, state, clock, flight = (flight_page.browser, flight_page.state, flight_page.clock,
                               flight_page.flight)
    _wait_drawn(b)
    live_verdict = b.js("document.getElementById('verdict').dataset.verdict")
    assert live_verdict == 'go'
    assert b.js("document.getElementById('banner').dataset.mode") == 'active'
    b.screenshot(flight_page.out / 'monitor.png')
    # the flight ends: the node stays up, says its IRU input stopped, keeps its statuses
    for _ in range(11):
        clock.now += 1.0
        state.on_diagnostics(node_statuses(flight['rows'], flight['t_end'],
                                           clock.now - 1000.0 - 0.01 * flight['rows']))
    _wait_drawn(b)
    assert b.js("document.getElementById('banner').dataset.mode") == 'complete'
    title = b.js("document.getElementById('banner-title').textContent")
    assert title == 'FLIGHT COMPLETE \u2014 FINAL VALUES'
    detail = b.js("document.getElementById('banner-detail').textContent")
    elapsed = flight['t_end'] - flight['t0']
    assert f'last estimate at T+{elapsed:.3f} s' in detail
    assert b.js("document.getElementById('verdict').dataset.verdict") == live_verdict
    assert b.js("document.getElementById('verdict').textContent") == 'GO'
    assert b.js("document.getElementById('staleness').hidden") is True
    assert 'no estimate for' not in b.js('document.body.innerText')
    assert float(b.js(_DATA.format('val-x_cg'))) == flight['last']['x_cg']
    levels = b.js("Object.fromEntries([...document.querySelectorAll('#health tr')]"
                  ".map((r) => [r.dataset.key, r.className]))")
    assert levels['inputs'] == 'info' and levels['iru_rate_hz'] in ('', 'info'), levels
    b.screenshot(flight_page.out / 'monitor-complete.png')
    shots = os.environ.get('KEW_SCREENSHOTS')
    if shots:   # docs/monitor.png is the live page of this test
        for name in ('monitor.png', 'monitor-complete.png'):
            shutil.copy(flight_page.out / name, Path(shots) / name)
    # estimates stopping while the IRU still arrives is a fault, and shows as one
    state.on_diagnostics(node_statuses(flight['rows'], flight['t_end'], 0.01))
    _wait_drawn(b)
    assert b.js("document.getElementById('banner').dataset.mode") == 'quiet'
    assert 'no estimate for' in b.js("document.getElementById('staleness').textContent")
    assert b.page_errors() == []
