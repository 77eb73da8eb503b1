# Copyright 2026 kew_estimator developers. Apache License 2.0.
"""
The monitor's HTTP server: the page's three files and ``/api/state``, nothing else.

The page, its style and script are package files (``static/``), read once when this
module is imported into :data:`ASSETS`; a request never opens a file, and no path from
a request is ever looked up anywhere but in that allow-list. Only GET and HEAD (any
other method is 405). While bound to a loopback address the ``Host`` header must name
a loopback host (DNS rebinding); a second ``Host`` header, or an absolute-form target
naming a host other than the ``Host`` header's, is 400.

Against a hostile client: at most :data:`MAX_CONNECTIONS` connections are served at
once, each in its own thread; any more are answered 503 at once by the accepting
thread; a connection must deliver each complete request head within
:data:`REQUEST_TIMEOUT_S` of connecting or of the previous response, or it is closed.
Every response, errors included, carries the same security headers. The log (stderr)
has one line per refused request with the client's bytes escaped, nothing for a
client that hangs up, and one line when the connection cap is reached.
"""
from __future__ import annotations

import io
import ipaddress
import json
import socket
import sys
import threading
import time
import traceback
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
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

#: Connections served at once. A page keeps one alive and a browser opens at most six
#: per host, so this is a few tabs of a few browsers; beyond it a client gets 503.
MAX_CONNECTIONS = 32
#: s a connection has to deliver a complete request head, counted from the connection
#: or the previous response (the page asks ten times a second).
REQUEST_TIMEOUT_S = 10.0

_CSP = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
        "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'")
#: On every response, the refusals and the 503 of a full server included.
SECURITY_HEADERS: tuple[tuple[str, str], ...] = (
    ('Content-Security-Policy', _CSP),
    ('X-Content-Type-Options', 'nosniff'),
    ('X-Frame-Options', 'DENY'),
    ('Referrer-Policy', 'no-referrer'),
)
_ALLOW = 'GET, HEAD'
_TEXT = 'text/plain; charset=utf-8'
_LOOPBACK_NAMES = ('localhost', 'localhost.localdomain', 'ip6-localhost')
#: s and bytes a closing connection's remaining input is read and discarded
_LINGER_S = 1.0
_LINGER_BYTES = 1 << 20
#: characters of a log line after the prefix (a request line can be 64 KiB)
_LOG_CHARS = 300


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


def printable(text: str, limit: int = _LOG_CHARS) -> str:
    r"""
    Return ``text`` safe for a terminal: printable ASCII only, at most ``limit`` chars.

    Control characters (escape sequences, carriage returns, newlines), DEL, backslash
    and anything beyond ASCII are written as Python escapes (``\x1b``, ``\r``,
    ``\\``, ``\xe9``, ``\u202e``), so a client cannot forge or rewrite a log line.
    """
    out = text[:limit + 1].encode('unicode_escape').decode('ascii')
    return out[:limit] + '...' if len(out) > limit else out


def _log(text: str) -> None:
    sys.stderr.write(f'kew-estimator monitor: {printable(text)}\n')


def _busy_response() -> bytes:
    body = b'server busy, try again\n'
    lines = ['HTTP/1.1 503 Service Unavailable', f'Content-Type: {_TEXT}',
             f'Content-Length: {len(body)}', 'Retry-After: 1', 'Cache-Control: no-store',
             'Connection: close', *(f'{k}: {v}' for k, v in SECURITY_HEADERS)]
    return ('\r\n'.join(lines) + '\r\n\r\n').encode('ascii') + body


#: What a connection beyond the cap gets, before it is closed.
_BUSY = _busy_response()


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
    max_connections : int
        Connections served at once (one thread each); more are answered 503.
    request_timeout : float
        s a connection has for each complete request head (see :data:`REQUEST_TIMEOUT_S`).

    Attributes
    ----------
    refused : int
        Connections answered 503 because :attr:`max_connections` were being served.
    dropped : int
        Connections the client broke off (reset, closed mid-response, timed out).
    """

    daemon_threads = True
    #: closing does not wait for open connections (a browser keeps one alive)
    block_on_close = False
    allow_reuse_address = True
    #: connections waiting to be accepted; the accepting thread only hands them on or
    #: answers 503, so this need only cover a burst
    request_queue_size = 64

    def __init__(self, host: str, port: int, state: MonitorState,
                 max_connections: int = MAX_CONNECTIONS,
                 request_timeout: float = REQUEST_TIMEOUT_S) -> None:
        if max_connections < 1 or not request_timeout > 0.0:
            raise ValueError('max_connections must be >= 1 and request_timeout > 0')
        self.address_family = socket.AF_INET6 if ':' in host else socket.AF_INET
        self.state = state
        self.loopback_only = _is_loopback(host)
        self.max_connections = max_connections
        self.request_timeout = float(request_timeout)
        self.refused = 0
        self.dropped = 0
        self._active = 0
        self._lock = threading.Lock()
        self._at_cap = False
        super().__init__((host, port), MonitorHandler)

    @property
    def url(self) -> str:
        """The page's address."""
        host, port = self.server_address[:2]
        name = host.decode() if isinstance(host, bytes) else str(host)
        shown = f'[{name}]' if ':' in name else name
        return f'http://{shown}:{int(port)}/'

    @property
    def active(self) -> int:
        """Connections being served now (each in a thread of its own)."""
        with self._lock:
            return self._active

    def process_request(self, request: Any, client_address: Any) -> None:
        """Serve the connection in a thread of its own, or answer 503 at the cap."""
        with self._lock:
            full = self._active >= self.max_connections
            if not full:
                self._active += 1
        if full:
            self._refuse(request)
            return
        if self._at_cap:
            self._at_cap = False
            _log(f'below the connection cap again ({self.refused} refused so far)')
        try:
            super().process_request(request, client_address)
        except BaseException:
            self._release()
            raise

    def process_request_thread(self, request: Any, client_address: Any) -> None:
        """Serve one connection, then give its slot back."""
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._release()

    def _release(self) -> None:
        with self._lock:
            self._active -= 1

    def _refuse(self, request: socket.socket) -> None:
        # Runs in the accepting thread: never wait on the client. What it sent is read
        # (if already there) so that closing does not reset the 503 away.
        self.refused += 1
        if not self._at_cap:
            self._at_cap = True
            _log(f'{self.max_connections} connections open, the cap: answering 503')
        try:
            request.setblocking(False)
            request.sendall(_BUSY)
            request.recv(65536)
        except OSError:
            pass
        super().shutdown_request(request)

    def shutdown_request(self, request: Any) -> None:
        """
        Close a served connection, first reading what the client still sends (a while).

        Closing a socket with unread input resets the connection, and the client may
        then lose the response (a 414 or 431 sent before the rest of its request was
        read). So the server sends FIN, then reads and discards for at most
        :data:`_LINGER_S` or :data:`_LINGER_BYTES`, until the client closes too.
        """
        try:
            request.shutdown(socket.SHUT_WR)
            end = time.monotonic() + _LINGER_S
            left = _LINGER_BYTES
            while left > 0:
                wait = end - time.monotonic()
                if wait <= 0.0:
                    break
                request.settimeout(wait)
                got = len(request.recv(min(left, 65536)))
                if not got:
                    break
                left -= got
        except OSError:   # reset, or the linger timed out
            pass
        self.close_request(request)

    def handle_error(self, request: Any, client_address: Any) -> None:
        """Count a client's hang-up silently; log any other error in one line."""
        exc = sys.exc_info()[1]
        if isinstance(exc, (ConnectionError, TimeoutError)):
            with self._lock:
                self.dropped += 1
            return
        where = ''
        if exc is not None and exc.__traceback__ is not None:
            frame = traceback.extract_tb(exc.__traceback__)[-1]
            where = f' at {Path(frame.filename).name}:{frame.lineno}'
        host = client_address[0] if client_address else '?'
        _log(f'error serving {host}: {type(exc).__name__}: {exc}{where}')


class _DeadlineReader(io.RawIOBase):
    """A socket's input that times out at its handler's ``deadline`` (monotonic s)."""

    def __init__(self, sock: socket.socket, handler: 'MonitorHandler') -> None:
        super().__init__()
        self._sock = sock
        self._handler = handler

    def readable(self) -> bool:
        """Return True: this is an input."""
        return True

    def readinto(self, buffer: Any) -> int:
        """Receive into ``buffer`` what arrives before the deadline; TimeoutError after."""
        left = self._handler.deadline - time.monotonic()
        if left <= 0.0:
            raise TimeoutError('request head not complete in time')
        self._sock.settimeout(left)
        return self._sock.recv_into(buffer)


class MonitorHandler(BaseHTTPRequestHandler):
    """GET/HEAD of :data:`ASSETS` and ``/api/state``; everything else is refused."""

    server: MonitorServer
    server_version = 'kew-estimator-monitor'
    sys_version = ''
    protocol_version = 'HTTP/1.1'
    #: s a write to a client that does not read may block
    timeout = 10
    #: monotonic time by which the request head being read must be complete
    deadline = 0.0

    def setup(self) -> None:
        """Read the connection through a reader that keeps the request deadline."""
        super().setup()
        self.rfile.close()
        self.rfile = io.BufferedReader(_DeadlineReader(self.connection, self))

    def handle_one_request(self) -> None:
        """Handle one request; its head must be complete within the server's timeout."""
        self.deadline = time.monotonic() + self.server.request_timeout
        super().handle_one_request()

    def parse_request(self) -> bool:
        """Parse the request head, then refuse what is not a plain GET/HEAD of this host."""
        if not super().parse_request():
            return False
        self.connection.settimeout(self.timeout)
        refusal = self._refusal()
        if refusal is None:
            return True
        status, text, extra = refusal
        self.close_connection = True
        self._send(status, text.encode() + b'\n', _TEXT, head=self.command == 'HEAD',
                   extra={**extra, 'Connection': 'close'})
        return False

    def _refusal(self) -> Optional[tuple[HTTPStatus, str, dict[str, str]]]:
        """Return why this request head is refused (status, body, headers), or None."""
        if self.request_version == 'HTTP/0.9':
            self.request_version = 'HTTP/1.0'   # so that the refusal has headers
            return HTTPStatus.HTTP_VERSION_NOT_SUPPORTED, 'HTTP/1.0 or 1.1 only', {}
        if self.command not in ('GET', 'HEAD'):
            return HTTPStatus.METHOD_NOT_ALLOWED, 'method not allowed', {'Allow': _ALLOW}
        hosts = self.headers.get_all('Host') or []
        if len(hosts) > 1:
            return HTTPStatus.BAD_REQUEST, 'more than one Host header', {}
        if not hosts and self.request_version != 'HTTP/1.0':
            return HTTPStatus.BAD_REQUEST, 'no Host header', {}
        host = hosts[0].strip() if hosts else ''
        try:
            parts = urlsplit(self.path)
        except ValueError:
            return HTTPStatus.BAD_REQUEST, 'malformed request target', {}
        if parts.scheme:   # absolute form: it must name this very host
            if (parts.scheme.lower() != 'http' or not parts.netloc
                    or (host and parts.netloc.lower() != host.lower())):
                return HTTPStatus.BAD_REQUEST, 'request target names another host', {}
            host = host or parts.netloc
        if self.server.loopback_only and not _is_loopback(_host_of(host)):
            return HTTPStatus.FORBIDDEN, 'unexpected Host header', {}
        return None

    def do_GET(self) -> None:  # noqa: N802 (http.server's naming)
        """Serve an allow-listed asset or the state."""
        self._serve(head=False)

    def do_HEAD(self) -> None:  # noqa: N802
        """As GET, without the body."""
        self._serve(head=True)

    def _serve(self, head: bool) -> None:
        parts = urlsplit(self.path)   # checked in _refusal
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
                           _TEXT, head=head)
                return
            snap = self.server.state.snapshot(since=since, flight=flight)
            body = json.dumps(snap, separators=(',', ':'), allow_nan=False).encode()
            self._send(HTTPStatus.OK, body, 'application/json', head=head,
                       extra={'Cache-Control': 'no-store'})
            return
        self._send(HTTPStatus.NOT_FOUND, b'not found\n', _TEXT, head=head)

    def send_error(self, code: int, message: Optional[str] = None,
                   explain: Optional[str] = None) -> None:
        """
        Refuse a request http.server could not parse (400, 414, 431, 505, ...).

        The body is the status phrase only, never the client's bytes echoed, and the
        headers are those of every other response.
        """
        if not self.request_version.startswith('HTTP/1.'):
            self.request_version = 'HTTP/1.0'   # an unparsed line: answer with headers
        status = HTTPStatus(code)
        self.close_connection = True
        self._send(status, f'{status.phrase.lower()}\n'.encode(), _TEXT,
                   head=self.command == 'HEAD', extra={'Connection': 'close'})

    def _send(self, status: HTTPStatus, body: bytes, ctype: str, head: bool = False,
              extra: Optional[Mapping[str, str]] = None) -> None:
        self.send_response(status)
        self.send_header('Content-Type', ctype)
        self.send_header('Content-Length', str(len(body)))
        for k, v in SECURITY_HEADERS:
            self.send_header(k, v)
        if status >= 400 and not (extra and 'Cache-Control' in extra):
            self.send_header('Cache-Control', 'no-store')
        for k, v in (extra or {}).items():
            self.send_header(k, v)
        self.end_headers()
        if not head:
            self.wfile.write(body)

    def log_error(self, format: str, *args: Any) -> None:  # noqa: A002
        """Say nothing: the refusal's own line (:meth:`log_message`) says it."""

    def log_message(self, format: str, *args: Any) -> None:  # noqa: A002
        """Log refused requests only (the page polls ten times a second), escaped."""
        if len(args) >= 2 and str(args[1]).startswith(('1', '2', '3')):
            return
        _log(f'{self.address_string()} {format % args}')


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
