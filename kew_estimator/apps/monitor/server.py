# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The monitor's HTTP server: the page's three files and ``/api/state``, nothing else.

The page, its style and script are package files (``static/``), read once when this
module is imported into :data:`ASSETS`; a request never opens a file, and no path from
a request is ever looked up anywhere but in that allow-list. Only GET and HEAD. While
bound to a loopback address the ``Host`` header must name a loopback host (DNS
rebinding).
"""
from __future__ import annotations

import ipaddress
import json
import sys
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any, Mapping, Optional, Sequence
from urllib.parse import parse_qs, urlsplit

from kew_estimator.apps.monitor.state import MonitorState

#: served name -> (package file under ``static/``, content type)
_STATIC = {
    '/': ('index.html', 'text/html; charset=utf-8'),
    '/index.html': ('index.html', 'text/html; charset=utf-8'),
    '/monitor.css': ('monitor.css', 'text/css; charset=utf-8'),
    '/monitor.js': ('monitor.js', 'text/javascript; charset=utf-8'),
}


def _load_assets() -> dict[str, tuple[str, bytes]]:
    static = resources.files(__package__).joinpath('static')
    files = {name: static.joinpath(name).read_bytes() for name, _ in _STATIC.values()}
    return {path: (ctype, files[name]) for path, (name, ctype) in _STATIC.items()}


#: The only paths served besides ``/api/state``: path -> (content type, body).
ASSETS: dict[str, tuple[str, bytes]] = _load_assets()


_CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
        "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'")
_LOOPBACK_NAMES = ('localhost', 'localhost.localdomain', 'ip6-localhost')


def _is_loopback(host: str) -> bool:
    host = host.strip('[]')
    if host.lower() in _LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _host_of(header: str) -> str:
    """Host name of a ``Host`` header (``[::1]:8787`` -> ``::1``, ``a:80`` -> ``a``)."""
    header = header.strip()
    if header.startswith('['):
        return header[1:header.find(']')] if ']' in header else header
    return header.rsplit(':', 1)[0] if header.count(':') == 1 else header


class MonitorServer(ThreadingHTTPServer):
    """
    The page's HTTP server.

    Parameters
    ----------
    host : str
        Address to bind (``127.0.0.1`` by default; ``0.0.0.0`` or ``::`` for all).
    port : int
        TCP port (0 picks a free one; see :attr:`url`).
    state : MonitorState
        What ``/api/state`` reports.
    """

    daemon_threads = True
    allow_reuse_address = True
    #: connections waiting to be accepted (the page keeps one alive, a few tabs more)
    request_queue_size = 32

    def __init__(self, host: str, port: int, state: MonitorState) -> None:
        import socket

        self.address_family = socket.AF_INET6 if ':' in host else socket.AF_INET
        self.state = state
        self.loopback_only = _is_loopback(host)
        super().__init__((host, port), MonitorHandler)

    @property
    def url(self) -> str:
        """The page's address."""
        host, port = self.server_address[:2]
        name = host.decode() if isinstance(host, bytes) else str(host)
        shown = f'[{name}]' if ':' in name else name
        return f'http://{shown}:{int(port)}/'


class MonitorHandler(BaseHTTPRequestHandler):
    """GET/HEAD of :data:`ASSETS` and ``/api/state``; everything else is refused."""

    server: MonitorServer
    server_version = 'kew-estimator-monitor'
    sys_version = ''
    protocol_version = 'HTTP/1.1'
    #: s a silent keep-alive connection is held
    timeout = 30

    def do_GET(self) -> None:  # noqa: N802 (http.server's naming)
        """Serve an allow-listed asset or the state."""
        self._serve(head=False)

    def do_HEAD(self) -> None:  # noqa: N802
        """As GET, without the body."""
        self._serve(head=True)

    def _refuse_method(self) -> None:
        self._send(HTTPStatus.METHOD_NOT_ALLOWED, b'method not allowed\n',
                   'text/plain; charset=utf-8', extra={'Allow': 'GET, HEAD'})

    do_POST = do_PUT = do_DELETE = do_PATCH = do_OPTIONS = _refuse_method  # noqa: N815

    def _serve(self, head: bool) -> None:
        if self.server.loopback_only and not _is_loopback(_host_of(self.headers.get('Host',
                                                                                    ''))):
            self._send(HTTPStatus.FORBIDDEN, b'unexpected Host header\n',
                       'text/plain; charset=utf-8', head=head)
            return
        parts = urlsplit(self.path)
        asset = ASSETS.get(parts.path)
        if asset is not None:
            ctype, body = asset
            self._send(HTTPStatus.OK, body, ctype, head=head,
                       extra={'Cache-Control': 'no-cache'})
            return
        if parts.path == '/api/state':
            try:
                since, flight = _query_ints(parts.query, ('since', 'flight'))
            except ValueError:
                self._send(HTTPStatus.BAD_REQUEST, b'since and flight must be integers\n',
                           'text/plain; charset=utf-8', head=head)
                return
            snap = self.server.state.snapshot(since=since, flight=flight)
            body = json.dumps(snap, separators=(',', ':'), allow_nan=False).encode()
            self._send(HTTPStatus.OK, body, 'application/json', head=head,
                       extra={'Cache-Control': 'no-store'})
            return
        self._send(HTTPStatus.NOT_FOUND, b'not found\n', 'text/plain; charset=utf-8', head=head)

    def _send(self, status: HTTPStatus, body: bytes, ctype: str, head: bool = False,
              extra: Optional[Mapping[str, str]] = None) -> None:
        self.send_response(status)
        self.send_header('Content-Type', ctype)
        self.send_header('Content-Length', str(len(body)))
        self.send_header('Content-Security-Policy', _CSP)
        self.send_header('X-Content-Type-Options', 'nosniff')
        self.send_header('X-Frame-Options', 'DENY')
        self.send_header('Referrer-Policy', 'no-referrer')
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if not head:
            self.wfile.write(body)

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002
        """Log refused requests only (the page polls ten times a second)."""
        if len(args) >= 2 and str(args[1]).startswith(('2', '3')):
            return
        sys.stderr.write(f'kew-estimator monitor: {self.address_string()} '
                         f'{format % args}\n')


def _query_ints(query: str, keys: Sequence[str]) -> list[int]:
    """Return the integer query parameters ``keys`` (0 when absent); ValueError if bad."""
    q = parse_qs(query, keep_blank_values=True, max_num_fields=8) if query else {}
    out = []
    for key in keys:
        vals = q.get(key)
        if not vals:
            out.append(0)
            continue
        text = vals[-1]
        if not text.isdigit() or len(text) > 15:
            raise ValueError(key)
        out.append(int(text))
    return out
