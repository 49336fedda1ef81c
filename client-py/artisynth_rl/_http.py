"""A lean HTTP/1.1 client: one persistent keep-alive connection, JSON or raw bytes.

Speed decides this module's shape (docs/benchmarks.md, "Peers and what an HTTP client costs":
the Python client matters as much as the server). ``requests`` costs about three times
``http.client`` per round trip, and on this
project's loopback measurements ``http.client`` itself costs several times a direct socket: it
sends the headers and the body of a POST in two writes and parses every response's headers with
the ``email`` package (``GET /health``: 0.035 ms on a socket, 0.10-0.18 ms with http.client; a
point2point JSON step: 0.065 ms against 0.28-0.32 ms; see bench/client_throughput.py). So this
speaks the small subset of HTTP/1.1 the ArtiSynth-RL server needs directly on a socket:

- the request line, headers and body go out in one ``sendall``, or one ``sendmsg`` of pieces a
  caller framed once (:meth:`HttpClient.head`, :meth:`HttpClient.send_parts`); ``TCP_NODELAY`` is set;
- the response is read into one buffer: status line, headers, then a ``Content-Length`` body
  (``Transfer-Encoding: chunked`` and close-delimited bodies are understood too);
- the connection is kept alive; when the server has closed it while idle (the next request finds
  it reset or at end of file before any byte of an answer), it is reopened and the request sent
  once more; any other failure raises :class:`ServerUnavailableError`.

Requests can be split into :meth:`HttpClient.send` and :meth:`HttpClient.receive`, so a caller
with several clients (a vector env spread over several servers) has all of them in flight at
once without threads.
"""

from __future__ import annotations

import os
import socket
import ssl
from typing import Any, NamedTuple
from urllib.parse import urlsplit

from .errors import ProtocolError, ServerUnavailableError, server_error

try:  # orjson is a declared dependency; the fallback keeps the client usable without it.
    import orjson

    def json_dumps(obj: Any) -> bytes:
        """Serialize ``obj`` to JSON bytes (numpy arrays allowed)."""
        return orjson.dumps(obj, option=orjson.OPT_SERIALIZE_NUMPY)

    def json_loads(data: bytes | bytearray | memoryview) -> Any:
        """Parse JSON bytes."""
        return orjson.loads(data)

except ImportError:  # pragma: no cover - exercised only without orjson
    import json as _json

    def json_dumps(obj: Any) -> bytes:
        """Serialize ``obj`` to JSON bytes (numpy arrays allowed)."""
        return _json.dumps(obj, separators=(",", ":"), default=_default).encode()

    def json_loads(data: bytes | bytearray | memoryview) -> Any:
        """Parse JSON bytes."""
        return _json.loads(bytes(data))

    def _default(obj: Any) -> Any:
        tolist = getattr(obj, "tolist", None)
        if tolist is not None:
            return tolist()
        raise TypeError(f"{type(obj).__name__} is not JSON serializable")


__all__ = ["BATCH", "JSON", "HttpClient", "Response", "json_dumps", "json_loads"]

#: Media type of JSON requests and responses.
JSON = "application/json"
#: Media type of the binary batch encoding (docs/batch-encoding.md).
BATCH = "application/x-artisynth-batch"

#: Errors that mean "the peer closed or reset the connection".
_DROPPED = (ConnectionResetError, ConnectionAbortedError, BrokenPipeError)
#: Longest status line plus headers accepted.
_MAX_HEAD = 64 * 1024
_RECV = 256 * 1024


class Response(NamedTuple):
    """A complete HTTP response."""

    status: int
    content_type: str
    body: bytes


class _Dropped(Exception):
    """The connection was closed before any byte of the answer arrived."""


class _Pending(NamedTuple):
    method: str
    parts: tuple[bytes, ...]


class HttpClient:
    """One persistent HTTP/1.1 connection to a server.

    Args:
        base_url: ``http://host:port`` (a path prefix and ``https`` are allowed).
        token: Bearer token sent as ``Authorization: Bearer <token>``, if the server wants one;
            ``None`` takes ``$ARTISYNTH_TOKEN`` (the variable the server reads too), ``""`` none.
        timeout: Socket timeout in seconds for connecting and for each read.

    Not thread-safe: use one client per thread (an env or a vector env owns one per server).
    """

    def __init__(self, base_url: str, *, token: str | None = None, timeout: float = 300.0) -> None:
        parts = urlsplit(base_url if "://" in base_url else "http://" + base_url)
        if parts.scheme not in ("http", "https"):
            raise ValueError(f"unsupported URL scheme in {base_url!r} (use http:// or https://)")
        if not parts.hostname:
            raise ValueError(f"no host in server URL {base_url!r}")
        self.base_url = f"{parts.scheme}://{parts.netloc}{parts.path.rstrip('/')}"
        self._https = parts.scheme == "https"
        self._host = parts.hostname
        self._port = parts.port or (443 if self._https else 80)
        self._prefix = parts.path.rstrip("/")
        self._timeout = timeout
        host_header = parts.netloc.rsplit("@", 1)[-1]
        fixed = f"Host: {host_header}\r\n"
        if token is None:
            token = os.environ.get("ARTISYNTH_TOKEN")
        if token:
            fixed += f"Authorization: Bearer {token}\r\n"
        self._fixed_headers = fixed
        self._sock: socket.socket | None = None
        self._buf = bytearray()
        self._chunk = bytearray(_RECV)  # what one read takes, before it joins the buffer
        self._chunk_view = memoryview(self._chunk)
        self._used = False  # the open connection has carried a full exchange (so may be stale)
        self._pending: _Pending | None = None

    # -- connection ---------------------------------------------------------------------------

    def _connect(self) -> socket.socket:
        try:
            sock = socket.create_connection((self._host, self._port), timeout=self._timeout)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            if self._https:
                sock = ssl.create_default_context().wrap_socket(sock, server_hostname=self._host)
        except OSError as e:
            raise ServerUnavailableError(self.base_url, e) from e
        self._sock = sock
        self._buf.clear()
        self._used = False
        return sock

    def close(self) -> None:
        """Close the connection (a later request opens a new one)."""
        self._drop_connection()
        self._pending = None

    def _drop_connection(self) -> None:
        """Close the socket and forget what it had sent, but not the request in flight."""
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock = None
        self._buf.clear()

    @property
    def in_flight(self) -> bool:
        """True between :meth:`send` and the :meth:`receive` that reads its answer."""
        return self._pending is not None

    def __enter__(self) -> HttpClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- requests -----------------------------------------------------------------------------

    def head(
        self,
        method: str,
        path: str,
        length: int | None,
        content_type: str = JSON,
        accept: str = JSON,
    ) -> bytes:
        """The request line and headers of a request whose body has ``length`` bytes (``None``: no body).

        With :meth:`send_parts`, a caller that sends requests of one shape again and again
        frames them once.
        """
        head = f"{method} {self._prefix}{path} HTTP/1.1\r\n{self._fixed_headers}Accept: {accept}\r\n"
        if length is not None:
            head += f"Content-Type: {content_type}\r\nContent-Length: {length}\r\n\r\n"
        else:
            head += "Content-Length: 0\r\n\r\n" if method in ("POST", "PUT", "PATCH") else "\r\n"
        return head.encode("latin-1")

    def send(
        self,
        method: str,
        path: str,
        body: bytes | None = None,
        content_type: str = JSON,
        accept: str = JSON,
    ) -> None:
        """Send a request without waiting for the answer; :meth:`receive` reads it."""
        head = self.head(method, path, None if body is None else len(body), content_type, accept)
        self.send_parts(method, (head + body,) if body is not None else (head,))

    def send_parts(self, method: str, parts: tuple[bytes, ...]) -> None:
        """Send a framed request, a :meth:`head` and the body's pieces, in one ``sendmsg`` (not joined).

        The head's ``Content-Length`` must be the pieces' total length.
        """
        if self._pending is not None:
            raise RuntimeError("a request is already in flight on this connection; call receive() first")
        # In flight before the first byte goes. A signal handled as the send returns (SIGTERM
        # mid-step) then leaves the request marked, so the connection is dropped rather than
        # reused for a request that would read this one's answer.
        self._pending = _Pending(method, parts)
        try:
            self._transmit(self._pending, retry=True)
        except (ServerUnavailableError, OSError):
            self._pending = None  # nothing went out on a live connection
            raise

    def _transmit(self, p: _Pending, retry: bool) -> None:
        sock = self._sock or self._connect()
        try:
            if len(p.parts) == 1:
                sock.sendall(p.parts[0])
            elif self._https:  # an SSL socket has no sendmsg
                sock.sendall(b"".join(p.parts))
            else:
                sent = sock.sendmsg(p.parts)
                if sent < sum(len(x) for x in p.parts):
                    sock.sendall(b"".join(p.parts)[sent:])
        except _DROPPED as e:
            stale = self._used
            self._drop_connection()
            if retry and stale:
                self._transmit(p, retry=False)
                return
            raise ServerUnavailableError(self.base_url, e) from e
        except OSError as e:
            self._drop_connection()
            raise ServerUnavailableError(self.base_url, e) from e

    def receive(self) -> Response:
        """Read the answer to the request sent by :meth:`send`."""
        p = self._pending
        if p is None:
            raise RuntimeError("no request in flight; call send() first")
        try:
            try:
                resp, keep = self._read_response(p.method)
            except (_Dropped, *_DROPPED):
                # A reused keep-alive connection the server closed while idle: the request never
                # reached a live connection, so it goes out once more on a fresh one.
                stale = self._used
                self._drop_connection()
                if not stale:
                    raise
                self._transmit(p, retry=False)
                resp, keep = self._read_response(p.method)
        except (_Dropped, OSError) as e:
            self.close()
            reason: BaseException | str = e if not isinstance(e, _Dropped) else "connection closed by the server"
            raise ServerUnavailableError(self.base_url, reason) from e
        except (ProtocolError, ServerUnavailableError):
            self.close()
            raise
        self._pending = None
        self._used = True
        if not keep:
            self.close()
        return resp

    def _fill(self, sock: socket.socket) -> bool:
        """Read what the socket has into the buffer; False at end of file."""
        got = sock.recv_into(self._chunk)
        if not got:
            return False
        self._buf += self._chunk_view[:got]
        return True

    def _read_response(self, method: str) -> tuple[Response, bool]:
        sock = self._sock
        if sock is None:
            raise _Dropped()
        buf = self._buf
        while True:  # skip 1xx interim answers
            start = 0
            while True:
                end = buf.find(b"\r\n\r\n", start)
                if end >= 0:
                    break
                start = max(0, len(buf) - 3)
                if len(buf) > _MAX_HEAD:
                    raise ProtocolError("HTTP response head too long")
                if not self._fill(sock):
                    if not buf:
                        raise _Dropped()
                    raise OSError("connection closed in the middle of a response")
            head = bytes(buf[:end]).decode("latin-1")
            del buf[: end + 4]
            lines = head.split("\r\n")
            status_line = lines[0].split(" ", 2)
            if len(status_line) < 2 or not status_line[0].startswith("HTTP/"):
                raise ProtocolError(f"not an HTTP response: {lines[0][:100]!r}")
            try:
                status = int(status_line[1])
            except ValueError as e:
                raise ProtocolError(f"bad HTTP status line: {lines[0][:100]!r}") from e
            if 100 <= status < 200:
                continue
            break
        length = -1
        chunked = False
        close = status_line[0] == "HTTP/1.0"
        ctype = ""
        for line in lines[1:]:
            name, _, value = line.partition(":")
            name = name.strip().lower()
            if name == "content-length":
                try:
                    length = int(value)
                except ValueError as e:
                    raise ProtocolError(f"bad Content-Length {value.strip()!r}") from e
            elif name == "content-type":
                ctype = value.strip()
            elif name == "transfer-encoding":
                chunked = "chunked" in value.lower()
            elif name == "connection":
                v = value.strip().lower()
                close = v == "close" or (close and v != "keep-alive")
        if method == "HEAD" or status in (204, 304):
            body = b""
        elif chunked:
            body = self._read_chunked(sock)
        elif length >= 0:
            while len(buf) < length:
                if not self._fill(sock):
                    raise OSError("connection closed in the middle of a response body")
            if len(buf) == length:  # the usual case: nothing of a next answer behind it
                body = bytes(buf)
                buf.clear()
            else:
                body = bytes(buf[:length])
                del buf[:length]
        else:  # delimited by the end of the connection
            while self._fill(sock):
                pass
            body = bytes(buf)
            buf.clear()
            close = True
        return Response(status, ctype, body), not close

    def _read_chunked(self, sock: socket.socket) -> bytes:
        buf = self._buf
        out = bytearray()
        while True:
            while (nl := buf.find(b"\r\n")) < 0:
                if not self._fill(sock):
                    raise OSError("connection closed in a chunked body")
            size = int(bytes(buf[:nl]).split(b";", 1)[0], 16)
            del buf[: nl + 2]
            if size == 0:  # trailers end with an empty line
                while (end := buf.find(b"\r\n")) != 0:
                    if end > 0:
                        del buf[: end + 2]
                    elif not self._fill(sock):
                        raise OSError("connection closed in a chunked body")
                del buf[:2]
                return bytes(out)
            while len(buf) < size + 2:
                if not self._fill(sock):
                    raise OSError("connection closed in a chunked body")
            out += buf[:size]
            del buf[: size + 2]

    def request(
        self,
        method: str,
        path: str,
        body: bytes | None = None,
        content_type: str = JSON,
        accept: str = JSON,
    ) -> Response:
        """Send a request and read the answer (any status)."""
        self.send(method, path, body, content_type, accept)
        return self.receive()

    def call(self, method: str, path: str, payload: Any = None) -> Any:
        """A JSON request; returns the parsed JSON answer (``None`` for an empty one).

        Raises:
            ServerError: (a subclass per status) for an HTTP error, with the problem detail.
            ServerUnavailableError: when the server cannot be reached.
        """
        body = None if payload is None else json_dumps(payload)
        resp = self.request(method, path, body)
        return self.parse_json(method, path, resp)

    def parse_json(self, method: str, path: str, resp: Response) -> Any:
        """The JSON body of ``resp``, raising the server's error for a status >= 400."""
        if resp.status >= 400:
            raise self.error(method, path, resp)
        if not resp.body:
            return None
        try:
            return json_loads(resp.body)
        except ValueError as e:
            raise ProtocolError(f"{method} {path}: response is not JSON: {resp.body[:200]!r}") from e

    def error(self, method: str, path: str, resp: Response) -> Exception:
        """The exception for an error response (problem detail parsed when there is one)."""
        problem: dict[str, Any]
        try:
            parsed = json_loads(resp.body) if resp.body else {}
            problem = parsed if isinstance(parsed, dict) else {"detail": str(parsed)}
        except ValueError:
            problem = {"detail": resp.body.decode("utf-8", "replace")[:2000]}
        return server_error(resp.status, problem, method, self._prefix + path)
