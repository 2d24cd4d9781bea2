"""A small Overpass API client: the aerodrome query and a POST with retries.

Standard library only (``urllib``). A request is retried, with exponential
backoff, on HTTP 429 (honouring ``Retry-After``), on 5xx, on connection errors
and on timeouts; any other HTTP status fails at once.

>>> print(aerodrome_query("LFPO", 60).splitlines()[0])
[out:xml][timeout:60];
"""

from __future__ import annotations

import email.utils
import logging
import math
import socket
import time
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass

from pipeline import __version__
from pipeline.errors import FetchError
from pipeline.progress import ProgressCallback, no_progress

log = logging.getLogger(__name__)

USER_AGENT = f"airground/{__version__}"
WAY_AEROWAYS = ("taxiway", "taxilane", "runway", "parking_position")
NODE_AEROWAYS = ("gate", "holding_position", "parking_position")
MAX_RETRY_AFTER_S = 300.0
_CHUNK = 1 << 16


def aerodrome_query(code: str, timeout_s: float) -> str:
    """Overpass QL for one aerodrome's movement-area features, with all their nodes.

    The aerodrome is the way or relation tagged ``aeroway=aerodrome`` whose
    ``icao`` tag (4-character codes) or ``iata`` tag (3-character codes) is
    ``code``. Its area holds the ways and nodes whose ``aeroway`` tag is one of
    :data:`WAY_AEROWAYS` / :data:`NODE_AEROWAYS`. The aerodrome outline itself
    is in the answer too, so an empty answer means "no such aerodrome".

    Parameters
    ----------
    code
        Upper-case ICAO (4 characters) or IATA (3 characters) code.
    timeout_s
        Server-side timeout, rounded up to whole seconds.
    """
    tag = "iata" if len(code) == 3 else "icao"
    ways = "|".join(WAY_AEROWAYS)
    nodes = "|".join(NODE_AEROWAYS)
    return "\n".join([
        f"[out:xml][timeout:{math.ceil(timeout_s)}];",
        f'(way["aeroway"="aerodrome"]["{tag}"="{code}"];'
        f'relation["aeroway"="aerodrome"]["{tag}"="{code}"];)->.aerodrome;',
        ".aerodrome map_to_area->.inside;",
        "(",
        "  .aerodrome;",
        f'  way["aeroway"~"^({ways})$"](area.inside);',
        f'  node["aeroway"~"^({nodes})$"](area.inside);',
        ");",
        "(._;>;);",
        "out body;",
    ])


@dataclass(frozen=True)
class RetryPolicy:
    """How often and how long to wait between attempts.

    ``delay(attempt)`` is ``backoff_s * 2**attempt`` (attempt 0 is the first
    retry), or the server's ``Retry-After`` when that is longer (capped at
    :data:`MAX_RETRY_AFTER_S`).

    >>> RetryPolicy(retries=3, backoff_s=0.5).delay(2)
    2.0
    >>> RetryPolicy(retries=3, backoff_s=0.5).delay(0, retry_after=7.0)
    7.0
    """

    retries: int
    backoff_s: float

    def delay(self, attempt: int, retry_after: float | None = None) -> float:
        wait = self.backoff_s * 2**attempt
        if retry_after is not None:
            wait = max(wait, min(retry_after, MAX_RETRY_AFTER_S))
        return wait


class _Retryable(Exception):
    """One attempt failed in a way worth retrying."""

    def __init__(self, reason: str, retry_after: float | None = None):
        super().__init__(reason)
        self.reason = reason
        self.retry_after = retry_after


def post_query(endpoint: str, query: str, *, timeout_s: float, policy: RetryPolicy,
               progress: ProgressCallback = no_progress,
               sleep: Callable[[float], None] = time.sleep) -> bytes:
    """POST ``data=<query>`` to an Overpass endpoint and return the answer body.

    Parameters
    ----------
    endpoint
        Overpass interpreter URL (``http`` or ``https``).
    query
        Overpass QL.
    timeout_s
        Limit for connecting, for each socket read, and for the whole answer.
    policy
        Retries and backoff for 429, 5xx, connection errors and timeouts.
    progress
        Called with the bytes received so far.
    sleep
        Waits between attempts (replaceable for tests that must not wait).

    Raises
    ------
    FetchError
        A non-retryable HTTP status, or the last retry failed; the message names
        the endpoint, the last failure and the number of attempts.
    """
    if urllib.parse.urlsplit(endpoint).scheme not in {"http", "https"}:
        raise FetchError(f"Overpass endpoint {endpoint!r} is not an http(s) URL; set "
                         f"fetch_osm.endpoint to e.g. https://overpass-api.de/api/interpreter.")
    attempts = policy.retries + 1
    for attempt in range(attempts):
        try:
            return _attempt(endpoint, query, timeout_s, progress)
        except _Retryable as failure:
            if attempt + 1 == attempts:
                raise FetchError(
                    f"Overpass request to {endpoint} failed after {attempts} attempt(s): "
                    f"{failure.reason}; try later, raise fetch_osm.timeout_s/retries, set "
                    f"another fetch_osm.endpoint, or use --mirror DIR.") from None
            wait = policy.delay(attempt, failure.retry_after)
            log.warning("Overpass %s: %s; retry %d/%d in %.2f s", endpoint, failure.reason,
                        attempt + 1, policy.retries, wait)
            sleep(wait)
    raise AssertionError("unreachable")  # pragma: no cover


def _attempt(endpoint: str, query: str, timeout_s: float, progress: ProgressCallback) -> bytes:
    data = urllib.parse.urlencode({"data": query}).encode()
    request = urllib.request.Request(endpoint, data=data, method="POST", headers={
        "User-Agent": USER_AGENT,
        "Content-Type": "application/x-www-form-urlencoded",
        "Accept": "application/osm3s+xml, application/xml, text/xml",
    })
    deadline = time.monotonic() + timeout_s
    try:
        with urllib.request.urlopen(request, timeout=timeout_s) as response:
            return _read_body(response, deadline, timeout_s, progress)
    except urllib.error.HTTPError as exc:
        raise _http_failure(endpoint, exc) from None
    except TimeoutError:
        raise _Retryable(f"timeout after {timeout_s:g} s") from None
    except urllib.error.URLError as exc:
        if isinstance(exc.reason, TimeoutError):
            raise _Retryable(f"timeout after {timeout_s:g} s") from None
        raise _Retryable(f"connection failed ({exc.reason})") from None
    except OSError as exc:  # reset or broken connection while reading
        raise _Retryable(f"connection failed ({exc})") from None


def _read_body(response: object, deadline: float, timeout_s: float,
               progress: ProgressCallback) -> bytes:
    """The whole body, by the deadline: a server that trickles bytes cannot stretch it.

    ``read1`` returns whatever one receive brings (``read(n)`` would wait for all
    ``n`` bytes, a byte at a time), and each receive may wait only until the deadline.
    """
    chunks: list[bytes] = []
    received = 0
    sock = _socket_of(response)
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            raise _Retryable(f"timeout after {timeout_s:g} s (answer still arriving)")
        if sock is not None:
            sock.settimeout(left)
        block = response.read1(_CHUNK)  # type: ignore[attr-defined]
        if not block:
            return b"".join(chunks)
        chunks.append(block)
        received += len(block)
        progress("download", received, None, bytes=received)


def _socket_of(response: object) -> socket.socket | None:
    """The socket under an ``http.client`` response (for a per-receive timeout), if any."""
    sock = getattr(getattr(getattr(response, "fp", None), "raw", None), "_sock", None)
    return sock if isinstance(sock, socket.socket) else None


def _http_failure(endpoint: str, exc: urllib.error.HTTPError) -> Exception:
    status = exc.code
    with exc:  # closes the connection
        if status == 429 or status >= 500:
            retry_after = _retry_after(exc.headers.get("Retry-After")) if exc.headers else None
            return _Retryable(f"HTTP {status} {exc.reason}", retry_after)
        detail = _first_line(exc.read())
    return FetchError(f"Overpass at {endpoint} refused the query: HTTP {status} {exc.reason}"
                      f"{f' ({detail})' if detail else ''}; check fetch_osm.endpoint.")


def _retry_after(value: str | None) -> float | None:
    """Seconds from a ``Retry-After`` header (delta seconds or an HTTP date).

    >>> _retry_after("3"), _retry_after(None), _retry_after("soon")
    (3.0, None, None)
    """
    if not value:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    return max(0.0, when.timestamp() - time.time())


def _first_line(body: bytes, limit: int = 120) -> str:
    text = body.decode("utf-8", errors="replace").strip()
    return text.splitlines()[0][:limit] if text else ""
