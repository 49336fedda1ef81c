"""Keep-alive: no route drops a connection after its answer without saying so.

Every operation of ``openapi.yaml`` (the contract test pins that these are all the routes the
server serves) is sent a request with a body, the body either in the same packet as the headers
or 50 ms after them, and then, on the same socket, ``GET /health``: it must be answered there,
unless the first answer said ``connection: close``. ``http.client`` is used on purpose: a pooled
client may reconnect silently and hide a dropped connection. Then a ``requests`` and an
``httpx`` client loop over every route with bodies, and no request may fail with a connection
error.
"""

from __future__ import annotations

import contextlib
import http.client
import json
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml
from artisynth_rl import launch_server

ROOT = Path(__file__).resolve().parents[1]
#: Body limit of the test's server: the large body is under it, the oversized one over it.
LIMIT = 256 * 1024
SMALL = b"{}"
LARGE = json.dumps({"padding": "x" * (LIMIT // 2)}).encode()
OVER = json.dumps({"padding": "x" * (LIMIT + 1000)}).encode()


def operations() -> list[tuple[str, str]]:
    """Every (method, path template) of the contract."""
    doc = yaml.safe_load((ROOT / "openapi.yaml").read_text())
    methods = {"get", "put", "post", "delete", "patch"}
    return [(m.upper(), p) for p, item in doc["paths"].items() for m in item if m in methods]


OPERATIONS = operations()


@dataclass
class Server:
    host: str
    port: int

    def connect(self) -> http.client.HTTPConnection:
        return http.client.HTTPConnection(self.host, self.port, timeout=30)

    def new_env(self) -> int:
        conn = self.connect()
        try:
            conn.request("POST", "/envs", b"{}", {"content-type": "application/json"})
            resp = conn.getresponse()
            data = json.loads(resp.read())
            assert resp.status == 201, data
            env_id: int = data["id"]
            return env_id
        finally:
            conn.close()

    def delete_env(self, env_id: int) -> None:
        conn = self.connect()
        try:
            conn.request("DELETE", f"/envs/{env_id}")
            conn.getresponse().read()
        finally:
            conn.close()

    def path(self, template: str) -> tuple[str, int | None]:
        """A concrete path (a fresh environment for ``{id}``) and that environment's id."""
        env_id = self.new_env() if "{id}" in template else None
        path = template.replace("{id}", str(env_id)).replace("{name}", "lumbar-spine")
        path = path.replace("{file}", "app.js")
        if path.endswith("/events"):
            path += "?fps=60"
        return path, env_id


@pytest.fixture(scope="module")
def server() -> Iterator[Server]:
    args = ["--body-limit", str(LIMIT), "--idle-timeout", "0", "--max-envs", "4096"]
    with launch_server(args=args) as s:
        yield Server("127.0.0.1", s.port)


def send(conn: http.client.HTTPConnection, method: str, path: str, body: bytes, late: bool) -> None:
    """The request, its body in the headers' packet or 50 ms after them."""
    headers = {"content-type": "application/json", "content-length": str(len(body))}
    if not late:
        conn.request(method, path, body, headers)
        return
    conn.putrequest(method, path, skip_accept_encoding=True)
    for k, v in headers.items():
        conn.putheader(k, v)
    conn.endheaders()
    time.sleep(0.05)
    conn.send(body)


def answer(server: Server, conn: http.client.HTTPConnection, path: str, env_id: int | None) -> http.client.HTTPResponse:
    """The response, read to its end (an event stream ends when its environment is deleted)."""
    resp = conn.getresponse()
    if path.split("?")[0].endswith("/events") and resp.status == 200:
        assert resp.getheader("content-type", "").startswith("text/event-stream")
        assert env_id is not None
        assert resp.read1(65536), "the stream sent nothing"
        server.delete_env(env_id)
        text = resp.read().decode()
        assert "event: end" in text, text[-500:]
    else:
        resp.read()
    return resp


@pytest.mark.parametrize("late", [False, True], ids=["early-body", "late-body"])
@pytest.mark.parametrize("body", [SMALL, LARGE], ids=["small", "large"])
@pytest.mark.parametrize(("method", "template"), OPERATIONS, ids=[f"{m} {p}" for m, p in OPERATIONS])
def test_the_connection_is_usable_after_every_route(
    server: Server, method: str, template: str, body: bytes, late: bool
) -> None:
    path, env_id = server.path(template)
    conn = server.connect()
    try:
        send(conn, method, path, body, late)
        resp = answer(server, conn, path, env_id)
        assert resp.status < 500, (resp.status, method, path)
        # A body within the limit is read, so the connection stays open (and is not announced
        # as closing): the next request goes over the same socket and is answered.
        assert not resp.will_close, f"{method} {path} answered {resp.status} with connection: close"
        sock = conn.sock
        assert sock is not None
        conn.request("GET", "/health")
        again = conn.getresponse()
        assert again.status == 200
        again.read()
        assert conn.sock is sock, "the client had to reconnect"
    finally:
        conn.close()
        if env_id is not None:
            server.delete_env(env_id)


@pytest.mark.parametrize("late", [False, True], ids=["early-body", "late-body"])
@pytest.mark.parametrize(("method", "template"), OPERATIONS, ids=[f"{m} {p}" for m, p in OPERATIONS])
def test_a_body_over_the_limit_is_413_and_announces_the_close(
    server: Server, method: str, template: str, late: bool
) -> None:
    path, env_id = server.path(template)
    conn = server.connect()
    try:
        # The server may answer and close before the whole body was sent.
        with contextlib.suppress(BrokenPipeError, ConnectionResetError):
            send(conn, method, path, OVER, late)
        resp = conn.getresponse()
        data = resp.read()
        assert resp.status == 413, (method, path, resp.status, data[:300])
        assert resp.getheader("content-type") == "application/problem+json"
        assert resp.will_close, f"{method} {path}: 413 without connection: close"
    finally:
        conn.close()
        if env_id is not None:
            server.delete_env(env_id)


def loop_targets(server: Server) -> list[tuple[str, str, int | None]]:
    """Every operation but the event stream (which does not end on its own), concrete."""
    out = []
    for method, template in OPERATIONS:
        if template.endswith("/events"):
            continue
        path, env_id = server.path(template)
        out.append((method, path, env_id))
    return out


ROUNDS = 15


def test_a_requests_session_loops_over_every_route_without_a_connection_error(server: Server) -> None:
    requests = pytest.importorskip("requests")
    base = f"http://{server.host}:{server.port}"
    errors: list[str] = []
    answered = 0
    with requests.Session() as session:
        for _ in range(ROUNDS):
            for method, path, env_id in loop_targets(server):
                for body in (SMALL, LARGE):
                    try:
                        r = session.request(
                            method, base + path, data=body, headers={"content-type": "application/json"}, timeout=30
                        )
                        answered += r.status_code < 500
                    except requests.ConnectionError as e:
                        errors.append(f"{method} {path}: {e}")
                if env_id is not None:
                    server.delete_env(env_id)
    assert not errors, "\n".join(errors[:10])
    assert answered == ROUNDS * 2 * len(loop_targets_count(server))


def test_an_httpx_client_loops_over_every_route_without_a_connection_error(server: Server) -> None:
    httpx = pytest.importorskip("httpx")
    base = f"http://{server.host}:{server.port}"
    errors: list[str] = []
    answered = 0
    with httpx.Client(base_url=base, timeout=30) as client:
        for _ in range(ROUNDS):
            for method, path, env_id in loop_targets(server):
                for body in (SMALL, LARGE):
                    try:
                        r = client.request(method, path, content=body, headers={"content-type": "application/json"})
                        answered += r.status_code < 500
                    except httpx.TransportError as e:
                        errors.append(f"{method} {path}: {e!r}")
                if env_id is not None:
                    server.delete_env(env_id)
    assert not errors, "\n".join(errors[:10])
    assert answered == ROUNDS * 2 * len(loop_targets_count(server))


def loop_targets_count(server: Server) -> list[tuple[str, str]]:
    """The operations :func:`loop_targets` covers (without creating environments)."""
    return [(m, p) for m, p in OPERATIONS if not p.endswith("/events")]
