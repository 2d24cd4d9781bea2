"""A real HTTP server on 127.0.0.1 that plays scripted Overpass answers.

>>> with OverpassServer([Reply(429, b"busy"), Reply(200, b"<osm/>")]) as server:
...     server.url.startswith("http://127.0.0.1:")
True

Each request takes the next reply of the script; the last reply repeats
("504 forever"). Requests beyond ``max_requests`` get a 410 and are counted,
so a client that loops is visible in ``server.requests``. Slow replies wait on
an event that ``stop()`` sets, so teardown never waits for a sleeping handler.
"""

from __future__ import annotations

import threading
import urllib.parse
from collections.abc import Sequence
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from types import TracebackType


class _QuietServer(ThreadingHTTPServer):
    """Daemon handler threads; a client that hung up early (a timeout test) is not an error."""

    daemon_threads = True

    def handle_error(self, request: object, client_address: object) -> None:
        pass


@dataclass(frozen=True)
class Reply:
    """One scripted answer: status, body, extra headers, a delay before answering, and
    ``trickle_s``: send the body one byte at a time, this long apart (a stalling server)."""

    status: int = 200
    body: bytes = b""
    headers: dict[str, str] = field(default_factory=dict)
    delay_s: float = 0.0
    trickle_s: float = 0.0


@dataclass(frozen=True)
class Request:
    """What the client sent."""

    method: str
    path: str
    headers: dict[str, str]
    form: dict[str, list[str]]


class OverpassServer:
    """Context manager: start on entry (port 0), stop on exit; ``url`` is the endpoint."""

    def __init__(self, script: Sequence[Reply], max_requests: int = 10):
        if not script:
            raise ValueError("the script needs at least one reply")
        self.script = list(script)
        self.max_requests = max_requests
        self.requests: list[Request] = []
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self._httpd = _QuietServer(("127.0.0.1", 0), self._handler_class())
        self._thread = threading.Thread(target=self._httpd.serve_forever,
                                        kwargs={"poll_interval": 0.05}, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self._httpd.server_port}/api/interpreter"

    def __enter__(self) -> OverpassServer:
        self._thread.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    def stop(self) -> None:
        self._stopping.set()
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(timeout=5)

    def _next_reply(self, request: Request) -> Reply:
        with self._lock:
            self.requests.append(request)
            index = len(self.requests) - 1
        if index >= self.max_requests:
            return Reply(410, b"too many requests for this test script")
        return self.script[min(index, len(self.script) - 1)]

    def _handler_class(self) -> type[BaseHTTPRequestHandler]:
        server = self

        class Handler(BaseHTTPRequestHandler):
            protocol_version = "HTTP/1.1"

            def do_POST(self) -> None:
                length = int(self.headers.get("Content-Length") or 0)
                form = urllib.parse.parse_qs(self.rfile.read(length).decode())
                self._answer(Request("POST", self.path, dict(self.headers), form))

            def do_GET(self) -> None:
                query = urllib.parse.urlsplit(self.path).query
                self._answer(Request("GET", self.path, dict(self.headers),
                                     urllib.parse.parse_qs(query)))

            def _answer(self, request: Request) -> None:
                reply = server._next_reply(request)
                if reply.delay_s and server._stopping.wait(reply.delay_s):
                    return
                self.send_response(reply.status)
                self.send_header("Content-Type", "application/osm3s+xml")
                self.send_header("Content-Length", str(len(reply.body)))
                self.send_header("Connection", "close")
                for key, value in reply.headers.items():
                    self.send_header(key, value)
                self.end_headers()
                if not reply.trickle_s:
                    self.wfile.write(reply.body)
                    return
                for index in range(len(reply.body)):
                    self.wfile.write(reply.body[index:index + 1])
                    self.wfile.flush()
                    if server._stopping.wait(reply.trickle_s):
                        return

            def log_message(self, format: str, *args: object) -> None:
                pass

        return Handler
