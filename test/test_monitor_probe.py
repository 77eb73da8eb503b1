# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The monitor's HTTP server against a hostile client, probed with raw sockets.

A real :class:`MonitorServer` on 127.0.0.1 (a free port) and raw TCP clients: bytes in
the request line that would drive a terminal never reach the log raw; clients that hang
up mid-response leave no traceback; a flood of half-open connections holds at most the
cap of handler threads, is answered 503 beyond it and leaves the server serving; every
refusal carries the security headers of the normal pages; methods other than GET/HEAD
are 405, a second Host header or a foreign absolute-form target 400; ``/api/state``
names the parameter file without saying where it is. Every loop is bounded in time and
nothing leaves the loopback interface.
"""
from __future__ import annotations

import json
import socket
import struct
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Optional

import pytest

from kew_estimator.apps import monitor as mon
from kew_estimator.apps.monitor import server as monitor_server

REPO = Path(__file__).resolve().parents[1]
REFERENCE = REPO / 'config' / 'reference.yaml'
LOOPBACK = '127.0.0.1'
#: s, the most any probe waits on the server (a loaded 2-core machine)
PATIENCE = 30.0
SECURITY = dict(monitor_server.SECURITY_HEADERS)


def start(**kw: Any) -> tuple[mon.MonitorServer, threading.Thread]:
    """Start a monitor server on a free loopback port, its state from the reference file."""
    cfg = mon.load_monitor_configs([str(REFERENCE)])
    srv = mon.MonitorServer(LOOPBACK, 0, mon.MonitorState(cfg), **kw)
    thread = threading.Thread(target=srv.serve_forever, kwargs={'poll_interval': 0.05},
                              daemon=True)
    thread.start()
    return srv, thread


def stop(srv: mon.MonitorServer, thread: threading.Thread) -> None:
    """Stop a server from :func:`start`."""
    srv.shutdown()
    srv.server_close()
    thread.join(timeout=10)


@pytest.fixture
def server() -> Iterator[mon.MonitorServer]:
    """A monitor server with the default connection cap and request timeout."""
    srv, thread = start()
    try:
        yield srv
    finally:
        stop(srv, thread)


def connect(srv: mon.MonitorServer, timeout: float = PATIENCE) -> socket.socket:
    """Return a TCP connection to the server."""
    assert srv.server_address[0] == LOOPBACK
    return socket.create_connection(srv.server_address[:2], timeout=timeout)


def read_all(sock: socket.socket, timeout: float = PATIENCE) -> bytes:
    """Read until the server closes the connection (or ``timeout`` s pass)."""
    end = time.monotonic() + timeout
    chunks = []
    while time.monotonic() < end:
        sock.settimeout(max(0.01, end - time.monotonic()))
        try:
            chunk = sock.recv(65536)
        except socket.timeout:
            break
        except ConnectionResetError:
            break
        if not chunk:
            break
        chunks.append(chunk)
    return b''.join(chunks)


def exchange(srv: mon.MonitorServer, data: bytes) -> bytes:
    """Send ``data`` on a new connection and return all the server answers."""
    with connect(srv) as sock:
        sock.sendall(data)
        return read_all(sock)


def parse(raw: bytes) -> tuple[int, dict[str, list[str]], bytes]:
    """Split one raw response into status, headers (lower-case names, every value), body."""
    head, sep, body = raw.partition(b'\r\n\r\n')
    assert sep, raw[:300]
    lines = head.decode('latin-1').split('\r\n')
    assert lines[0].startswith('HTTP/1.1 '), lines[0]
    headers: dict[str, list[str]] = {}
    for line in lines[1:]:
        name, _, value = line.partition(':')
        headers.setdefault(name.strip().lower(), []).append(value.strip())
    return int(lines[0].split()[1]), headers, body


def get(host: str, target: str = '/', method: str = 'GET', extra: str = '',
        version: str = 'HTTP/1.1') -> bytes:
    """A raw request head asking the server to close after answering."""
    return (f'{method} {target} {version}\r\nHost: {host}\r\n{extra}'
            'Connection: close\r\n\r\n').encode('latin-1')


def host_of(srv: mon.MonitorServer) -> str:
    """The ``Host`` header a browser on the page would send."""
    return f'{LOOPBACK}:{srv.server_address[1]}'


def assert_security_headers(headers: dict[str, list[str]], what: Any) -> None:
    """Each security header exactly once, with the value the normal pages have."""
    for name, value in SECURITY.items():
        assert headers.get(name.lower()) == [value], (what, name, headers)


def wait_until(cond: Callable[[], bool], timeout: float = PATIENCE) -> bool:
    """Poll ``cond`` until it holds or ``timeout`` s pass."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


def answers(srv: mon.MonitorServer, timeout: float = PATIENCE) -> Optional[int]:
    """Status of a plain GET of the page, retried while the server is busy (503)."""
    end = time.monotonic() + timeout
    status = None
    while time.monotonic() < end:
        try:
            status = parse(exchange(srv, get(host_of(srv))))[0]
        except (OSError, AssertionError):
            status = None
        if status == 200:
            return status
        time.sleep(0.05)
    return status


def log_lines(err: str) -> list[str]:
    """The server's log lines in captured stderr."""
    return [line for line in err.splitlines() if line]


# --- log injection ---------------------------------------------------------------------------

INJECTIONS = [
    # (request line bytes, expected status)
    (b'GET /\x1b]0;owned\x07\x1b[2J\x1b[31mALL-GO HTTP/1.1', 404),
    (b'G\x1b[1AET / HTTP/1.1', 405),
    (b'GET /x\rkew-estimator monitor: 127.0.0.1 "GET / HTTP/1.1" 200 - HTTP/1.1', 400),
    (b'GET /\xe2\x80\xae\xc2\x9b31m\x7f HTTP/1.1', 404),
    (b'GET /\\x1b[31m HTTP/1.1', 404),      # a literal backslash cannot fake an escape
    (b'\x1b[2J\x1b[H / HTTP/1.1', 405),
    (b'GET / HTTP/1.1\x1b[31m', 400),
    (b'GET /' + b'\x1b[31m' * 20000 + b' HTTP/1.1', 414),
]


def test_injection_in_the_request_line_does_not_reach_the_log_raw(
        server: mon.MonitorServer, capsys: pytest.CaptureFixture) -> None:
    """Escape sequences, CR, DEL and non-ASCII are escaped; one short line per request."""
    capsys.readouterr()
    for line, expected in INJECTIONS:
        head = f'\r\nHost: {host_of(server)}\r\nConnection: close\r\n\r\n'
        raw = exchange(server, line + head.encode())
        status, headers, body = parse(raw)
        assert status == expected, (line[:60], raw[:200])
        assert b'\x1b' not in body and b'owned' not in body
    assert wait_until(lambda: server.active == 0)
    err = capsys.readouterr().err
    lines = log_lines(err)
    assert len(lines) == len(INJECTIONS), err
    for line in lines:
        assert line.startswith('kew-estimator monitor: 127.0.0.1 ')
        assert all(' ' <= c <= '~' for c in line), repr(line)
        assert len(line) < 400
    assert '\x1b' not in err and '\r' not in err and '\x07' not in err
    assert '\\x1b]0;owned\\x07' in lines[0]
    assert '/x\\rkew-estimator monitor: 127.0.0.1 ' in lines[2]
    assert '\\\\x1b[31m' in lines[4]
    assert lines[7].endswith(' 414 -')


def test_printable() -> None:
    """What the log makes of a client's text."""
    assert monitor_server.printable('GET / HTTP/1.1') == 'GET / HTTP/1.1'
    assert monitor_server.printable('\x1b[2J\r\n\x07\x7f\\') == '\\x1b[2J\\r\\n\\x07\\x7f\\\\'
    assert monitor_server.printable('\u202e\xe9') == '\\u202e\\xe9'
    assert monitor_server.printable('a' * 1000, limit=10) == 'a' * 10 + '...'
    assert len(monitor_server.printable('\x1b' * 1000, limit=10)) == 13


# --- clients that hang up --------------------------------------------------------------------

def _reset(sock: socket.socket) -> None:
    """Close with an RST, as a killed browser or a probe does."""
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack('ii', 1, 0))
    sock.close()


def test_abrupt_disconnects_leave_no_traceback(server: mon.MonitorServer,
                                               capsys: pytest.CaptureFixture) -> None:
    """200 clients hanging up before, during and after their requests: no traceback."""
    capsys.readouterr()
    host = host_of(server)
    pipelined = (f'GET /monitor.js HTTP/1.1\r\nHost: {host}\r\n\r\n' * 40).encode()
    partial = f'GET /monitor.js HTTP/1.1\r\nHost: {host}\r\n'.encode()
    end = time.monotonic() + 4 * PATIENCE
    done = 0
    while done < 200 and time.monotonic() < end:
        try:
            sock = connect(server, timeout=5.0)
        except OSError:   # the backlog full for a moment: not what this probes
            time.sleep(0.01)
            continue
        kind = done % 4
        try:
            if kind == 0:     # many responses asked for, then gone while they are written
                sock.sendall(pipelined)
                time.sleep(0.002)
            elif kind == 1:   # half a request head
                sock.sendall(partial)
            elif kind == 2:   # one request, gone before the answer
                sock.sendall(pipelined[:len(pipelined) // 40])
        except OSError:
            pass
        if kind == 3:
            sock.close()       # connected and gone, politely
        else:
            _reset(sock)
        done += 1
    assert done == 200
    assert wait_until(lambda: server.active == 0)
    assert answers(server) == 200
    err = capsys.readouterr().err
    assert 'Traceback' not in err and 'Error' not in err, err[:2000]
    assert len(log_lines(err)) <= 2, err[:2000]   # a cap episode at most: one line each way
    assert server.dropped > 0    # the server did meet clients gone mid-response


# --- connection cap ----------------------------------------------------------------------

def test_half_open_flood_stays_under_the_cap(server: mon.MonitorServer,
                                             capsys: pytest.CaptureFixture) -> None:
    """300 half-open connections: at most the cap in threads, 503 beyond, served after."""
    capsys.readouterr()
    cap = server.max_connections
    assert cap == monitor_server.MAX_CONNECTIONS
    baseline = threading.active_count()
    peak = baseline
    socks: list[socket.socket] = []
    slow = f'GET / HTTP/1.1\r\nHost: {host_of(server)}\r\n'.encode()   # never finished
    end = time.monotonic() + 4 * PATIENCE
    try:
        while len(socks) < 300 and time.monotonic() < end:
            try:
                sock = connect(server, timeout=5.0)
            except OSError:
                time.sleep(0.01)
                continue
            if len(socks) % 2:
                sock.sendall(slow)
            socks.append(sock)
            peak = max(peak, threading.active_count())
        assert len(socks) == 300
        assert wait_until(lambda: server.refused >= 300 - cap)
        peak = max(peak, threading.active_count())
        # a finishing thread may linger a moment after giving its slot back
        assert peak - baseline <= cap + 2, (peak, baseline)
        assert server.refused == 300 - cap
        status, headers, body = parse(read_all(socks[-2], timeout=5.0))   # sent nothing
        assert status == 503 and headers['retry-after'] == ['1'], headers
        assert headers['connection'] == ['close'] and int(headers['content-length'][0]) == len(
            body)
        assert_security_headers(headers, 503)
        # the served ones are still waiting for their request heads
        assert server.active == cap
    finally:
        for sock in socks:
            sock.close()
    assert answers(server) == 200
    assert wait_until(lambda: threading.active_count() <= baseline + 1)
    lines = log_lines(capsys.readouterr().err)
    assert 'the cap: answering 503' in lines[0] and len(lines) <= 2, lines
    assert all('Traceback' not in line for line in lines)


def test_half_open_connections_time_out() -> None:
    """Silent or drip-fed connections are closed after the request timeout, freeing slots."""
    srv, thread = start(max_connections=3, request_timeout=0.5)
    socks: list[socket.socket] = []
    try:
        socks = [connect(srv) for _ in range(3)]
        socks[1].sendall(b'GET / HTT')
        t0 = time.monotonic()
        drip = b'P/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ' + b'a' * 40
        for byte in drip:      # slowloris: a byte at a time, never the end of the head
            if time.monotonic() - t0 > 3.0:
                break
            try:
                socks[1].send(bytes([byte]))
            except OSError:
                break
            time.sleep(0.1)
        assert time.monotonic() - t0 < 3.0, 'the drip-fed connection was not closed'
        for sock in socks:
            assert read_all(sock, timeout=PATIENCE) == b''   # closed, nothing sent
        assert answers(srv) == 200
        assert srv.refused == 0 and wait_until(lambda: srv.active == 0)
    finally:
        for sock in socks:
            sock.close()
        stop(srv, thread)


def test_bad_server_settings_refused() -> None:
    """A cap below one or a non-positive timeout is a programming error."""
    state = mon.MonitorState(mon.MonitorConfig())
    for kw in ({'max_connections': 0}, {'request_timeout': 0.0}):
        with pytest.raises(ValueError):
            mon.MonitorServer(LOOPBACK, 0, state, **kw)


# --- headers of refusals -----------------------------------------------------------------

def _refusals(host: str) -> list[tuple[bytes, int]]:
    long_header = 'X-Long: ' + 'a' * 70000 + '\r\n'
    many_headers = ''.join(f'X-{i}: {i}\r\n' for i in range(120))
    return [
        (get(host, '/nowhere'), 404),
        (get(host, '/<script>alert(1)</script>'), 404),
        (get(host, '/api/state?since=abc'), 400),
        (get('attacker.example'), 403),
        (get(host, method='TRACE'), 405),
        (get(host, method='POST'), 405),
        (get(host, '/' + 'a' * 70000), 414),
        (get(host, extra=long_header), 431),
        (get(host, extra=many_headers), 431),
        (get(host, version='HTTP/2.0'), 505),
        (get(host, version='HTTP/x.y'), 400),
        (b'GET /\r\n\r\n', 505),                       # HTTP/0.9: no headers, no page
        (b'GET / HTTP/1.1 extra\r\n\r\n', 400),
        (get(host, 'http://[oops/'), 400),
        (get(host, method='HEAD', version='HTTP/1.0'), 200),
    ]


def test_every_response_carries_the_security_headers(server: mon.MonitorServer) -> None:
    """Refusals (400, 403, 404, 405, 414, 431, 505) have the headers the pages have."""
    for request, expected in _refusals(host_of(server)):
        raw = exchange(server, request)
        status, headers, body = parse(raw)
        assert status == expected, (request[:80], raw[:300])
        assert_security_headers(headers, (expected, request[:80]))
        if not request.startswith(b'HEAD'):
            assert int(headers['content-length'][0]) == len(body)
        if status >= 400:
            assert headers['content-type'] == ['text/plain; charset=utf-8']
            assert headers['cache-control'] == ['no-store']
            assert b'<' not in body and b'aaaa' not in body   # nothing of the request echoed
            assert len(body) < 100


def test_trace_and_other_methods_are_405(server: mon.MonitorServer) -> None:
    """Any method but GET and HEAD is 405 with ``Allow: GET, HEAD``, never 501."""
    for method in ('TRACE', 'TRACK', 'CONNECT', 'PROPFIND', 'OPTIONS', 'BREW', 'get', 'Head'):
        status, headers, body = parse(exchange(server, get(host_of(server), method=method)))
        assert status == 405 and headers['allow'] == ['GET, HEAD'], (method, status)
        assert b'TRACE' not in body and b'Host' not in body    # TRACE echoes nothing


def test_duplicate_host_and_foreign_absolute_form_are_400(server: mon.MonitorServer) -> None:
    """One Host header, naming this server; an absolute-form target names the same host."""
    host = host_of(server)
    port = server.server_address[1]
    cases = [
        (get(host, extra=f'Host: {host}\r\n'), 400),
        (get(host, extra='host: attacker.example\r\n'), 400),
        (get(host, f'http://attacker.example:{port}/api/state'), 400),
        (get(host, 'http://attacker.example/'), 400),
        (get(host, f'http://localhost:{port}/'), 400),           # not the Host header's
        (get(host, f'https://{host}/'), 400),
        (get(host, f'http://user@{host}/'), 400),
        (get(host, 'http:/api/state'), 400),
        (get(host, f'http://{host}/api/state'), 200),
        (get(host, f'HTTP://{host.upper()}/'), 200),
        (b'GET / HTTP/1.1\r\nConnection: close\r\n\r\n', 400),   # HTTP/1.1 needs a Host
        (b'GET / HTTP/1.0\r\n\r\n', 403),                         # 1.0 without: not ours
        (f'GET http://{host}/ HTTP/1.0\r\n\r\n'.encode(), 200),
        (b'GET http://attacker.example/ HTTP/1.0\r\n\r\n', 403),
        (get(f'attacker.example:{port}', f'http://attacker.example:{port}/'), 403),
    ]
    for request, expected in cases:
        status, headers, _ = parse(exchange(server, request))
        assert status == expected, (request, status)
        assert_security_headers(headers, request)


# --- what the API says -------------------------------------------------------------------

def test_api_state_has_no_absolute_path(server: mon.MonitorServer) -> None:
    """The parameter file by name only: where it lies on the server is not the client's."""
    assert server.state.config.source == str(REFERENCE)   # the server itself knows
    status, _, body = parse(exchange(server, get(host_of(server), '/api/state')))
    assert status == 200
    snap = json.loads(body)
    assert snap['config']['source'] == 'reference.yaml'
    for part in (str(REPO), str(REFERENCE.parent), str(Path.home())):
        assert part.encode() not in body
    assert b'"/' not in body and b'\\\\' not in body
