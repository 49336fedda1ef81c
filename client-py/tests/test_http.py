"""The lean HTTP client: keep-alive, reconnect after a dropped idle connection, errors."""

from __future__ import annotations

import socket
import threading
from collections.abc import Iterator

import pytest

from artisynth_rl._http import HttpClient
from artisynth_rl.errors import InvalidRequestError, NotFoundError, ServerError, ServerUnavailableError
from artisynth_rl.server import free_port


class OneShotServer:
    """Answers each connection's first request with keep-alive headers, then closes it.

    That is what a server does when it drops an idle keep-alive connection: the client's next
    request on the old connection finds it closed and must go out again on a new one.
    """

    def __init__(
        self,
        status: int = 200,
        body: bytes = b'{"ok":true}',
        ctype: str = "application/json",
        raw: bytes | None = None,
    ) -> None:
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.port = self.sock.getsockname()[1]
        self.connections = 0
        self.reply = (
            f"HTTP/1.1 {status} X\r\nContent-Type: {ctype}\r\nContent-Length: {len(body)}\r\n"
            "Connection: keep-alive\r\n\r\n"
        ).encode() + body
        if raw is not None:
            self.reply = raw
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.connections += 1
            with conn:
                data = b""
                while b"\r\n\r\n" not in data:
                    chunk = conn.recv(65536)
                    if not chunk:
                        break
                    data += chunk
                if data:
                    conn.sendall(self.reply)

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def oneshot() -> Iterator[OneShotServer]:
    s = OneShotServer()
    yield s
    s.close()


def test_reconnects_once_after_the_server_dropped_the_connection(oneshot: OneShotServer) -> None:
    client = HttpClient(f"http://127.0.0.1:{oneshot.port}")
    for _ in range(3):
        assert client.call("GET", "/x") == {"ok": True}
    assert oneshot.connections == 3
    client.close()


def test_unreachable_server_is_a_connection_error() -> None:
    client = HttpClient(f"http://127.0.0.1:{free_port()}", timeout=2.0)
    with pytest.raises(ServerUnavailableError, match="unreachable") as e:
        client.call("GET", "/health")
    assert isinstance(e.value, ConnectionError)


@pytest.mark.parametrize(
    "status,cls",
    [(404, NotFoundError), (422, InvalidRequestError), (500, ServerError)],
)
def test_problem_details_become_exceptions(status: int, cls: type[ServerError]) -> None:
    body = b'{"type":"about:blank","title":"Something","status":%d,"detail":"it broke","field":"action"}' % status
    s = OneShotServer(status, body, "application/problem+json")
    try:
        client = HttpClient(f"http://127.0.0.1:{s.port}")
        with pytest.raises(cls) as e:
            client.call("POST", "/envs/1/step", {"action": [1]})
        err = e.value
        assert (err.status, err.title, err.detail, err.field) == (status, "Something", "it broke", "action")
        assert "it broke" in str(err) and "/envs/1/step" in str(err)
    finally:
        s.close()


def test_non_json_error_body_is_kept_as_detail() -> None:
    s = OneShotServer(502, b"bad gateway text", "text/plain")
    try:
        with pytest.raises(ServerError, match="bad gateway text") as e:
            HttpClient(f"http://127.0.0.1:{s.port}").call("GET", "/health")
        assert e.value.status == 502
    finally:
        s.close()


def test_url_forms() -> None:
    assert HttpClient("127.0.0.1:9").base_url == "http://127.0.0.1:9"
    assert HttpClient("http://h:1/prefix/").base_url == "http://h:1/prefix"
    with pytest.raises(ValueError):
        HttpClient("ftp://h:1")


@pytest.mark.parametrize(
    "raw",
    [
        b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nTransfer-Encoding: chunked\r\n\r\n"
        b'4\r\n{"ok\r\n6;ext=1\r\n":true\r\n1\r\n}\r\n0\r\nX-Trailer: 1\r\n\r\n',
        b'HTTP/1.1 100 Continue\r\n\r\nHTTP/1.1 200 OK\r\nContent-Length: 11\r\n\r\n{"ok":true}',
        b'HTTP/1.0 200 OK\r\nContent-Type: application/json\r\n\r\n{"ok":true}',
        b'HTTP/1.1 200 OK\r\nConnection: close\r\nContent-Length: 11\r\n\r\n{"ok":true}',
    ],
    ids=["chunked", "100-continue", "close-delimited", "connection-close"],
)
def test_response_framings(raw: bytes) -> None:
    s = OneShotServer(raw=raw)
    try:
        client = HttpClient(f"http://127.0.0.1:{s.port}")
        assert client.call("GET", "/x") == {"ok": True}
        assert client.call("GET", "/x") == {"ok": True}
    finally:
        s.close()


def test_garbage_is_a_protocol_error() -> None:
    from artisynth_rl.errors import ProtocolError

    s = OneShotServer(raw=b"SSH-2.0-OpenSSH\r\n\r\n")
    try:
        with pytest.raises(ProtocolError):
            HttpClient(f"http://127.0.0.1:{s.port}").call("GET", "/x")
    finally:
        s.close()


def test_send_parts_sends_the_pieces_as_one_request() -> None:
    """A framed head and body pieces arrive as one request, as ``send`` would have sent it."""
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    got: list[bytes] = []

    def serve() -> None:
        conn, _ = listener.accept()
        with conn:
            data = b""
            while b"\r\n\r\n" not in data or len(data) < data.index(b"\r\n\r\n") + 4 + 70_000:
                data += conn.recv(65536)
            got.append(data)
            conn.sendall(b"HTTP/1.1 200 OK\r\nContent-Type: application/json\r\nContent-Length: 2\r\n\r\n{}")

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    client = HttpClient(f"http://127.0.0.1:{listener.getsockname()[1]}")
    pieces = (b"a" * 30_000, bytes(range(256)) * 156 + b"z" * 64)
    head = client.head("POST", "/batch/step", sum(len(p) for p in pieces), content_type="x/y", accept="x/y")
    client.send_parts("POST", (head, *pieces))
    resp = client.receive()
    thread.join(5)
    listener.close()
    client.close()
    assert resp.status == 200 and resp.body == b"{}"
    request = got[0]
    assert request.startswith(b"POST /batch/step HTTP/1.1\r\n") and b"Content-Length: 70000\r\n" in request
    assert request.endswith(b"".join(pieces))


class _InterruptedAfterSend:
    """A socket whose sends go out whole and then raise, as a signal handled right after the
    system call does (SIGTERM to a training run in the middle of a step)."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock

    def sendall(self, data: bytes) -> None:
        self.sock.sendall(data)
        raise KeyboardInterrupt

    def sendmsg(self, parts: tuple[bytes, ...]) -> int:
        sent = self.sock.sendmsg(parts)
        raise KeyboardInterrupt(sent)

    def __getattr__(self, name: str) -> object:
        return getattr(self.sock, name)


@pytest.mark.parametrize("pieces", [1, 2])
def test_a_signal_as_the_send_returns_leaves_the_request_in_flight(pieces: int) -> None:
    """The request is in flight once its bytes may have gone, so teardown drops the connection
    instead of sending a request that would read this one's answer."""
    s = OneShotServer(body=b'{"answer":"of the interrupted request"}')
    try:
        client = HttpClient(f"http://127.0.0.1:{s.port}")
        client._sock = _InterruptedAfterSend(client._connect())  # type: ignore[assignment]
        with pytest.raises(KeyboardInterrupt):
            if pieces == 1:
                client.send("POST", "/batch/step", b"{}")
            else:
                head = client.head("POST", "/batch/step", 2)
                client.send_parts("POST", (head, b"{}"))
        assert client.in_flight
        client.close()  # what a vector env's teardown does with a request in flight
        s.reply = s.reply.replace(b"of the interrupted request", b"of the next one           ")
        assert client.call("DELETE", "/envs/1") == {"answer": "of the next one           "}
        client.close()
    finally:
        s.close()
