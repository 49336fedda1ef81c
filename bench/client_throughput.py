#!/usr/bin/env python3
"""Env-steps per second from Python: single JSON steps, the vector env at several N, the server's
own time for the same batches, and MuJoCo stepping MyoTorso in-process, all in one run.

    cargo build --release -p artisynth-server
    .venv/bin/python bench/client_throughput.py [--url URL] [--sizes 1,16,64,256] [--connections 1,2]
                                                [--seconds 2] [--repeats 3] [--markdown results.md]

Without ``--url`` it starts the server with ``launch_server()`` (``$ARTISYNTH_SERVER_BIN`` or
``target/release/artisynth-server``). Rows:

- GET /health: a request that does no work, the floor of any round trip from this client.
- single env, JSON: ``SpineEnv.step`` round trips (one 210-float action each way as JSON), and the
  same for point2point, whose physics is negligible, so its time is the HTTP + JSON round trip.
- vector env, N: ``ArtiSynthVectorEnv.step`` (one binary batch request per step, same-step
  autoreset), env-steps per second = N x batches per second; with C connections per server
  (``connections_per_server``) each step sends C requests of N / C environments, so the server
  steps one while the client encodes or decodes another.
- server in-process: the server's own time for those ``/batch/step`` requests, read from its
  ``/metrics`` latency histogram (request body read to response written, stepping included;
  network and Python excluded). The server has no benchmark route, so this is its in-process
  batch rate as measured by the server while serving them (from the one-connection rows: with
  several connections the requests overlap and their times do not add up to a rate).
- raw socket client, N: the same batch steps from a client that only sends the request (framed
  as the vector env frames it) and reads the answer to its ``Content-Length``, decoding nothing:
  its share of the server's rate is the floor that the HTTP round trip itself leaves.
- physics only: ``sim-tool bench-step`` (release build), this project's step alone on one core,
  for reference (the ceiling the server's batch rate approaches per core).
- MuJoCo: MyoTorso (210 muscles, ``models/tools/myotorso.py`` ``load_model()``) in this
  process, 5 x 2 ms physics steps per 10 ms control step, as ``bench/physics_vs_mujoco.py`` does;
  on one core (an ``mj_step`` loop) and on every core the process may use (``mujoco.rollout``,
  one thread and one trajectory per core, ``physics_vs_mujoco.mujoco_rollout_us_per_control_step``),
  the second being the peer with the same cores as the server and its client.

The goals: the 64-env vector env at least 20 x MuJoCo on the same cores and 90 % of the server's in-process rate
(docs/benchmarks.md); a single JSON step round trip under 0.3 ms.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import re
import socket
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "client-py"))  # works without the editable install too
sys.path.insert(0, str(REPO / "models" / "tools"))
sys.path.insert(0, str(REPO / "bench"))

from artisynth_rl import ArtiSynthBase, ArtiSynthVectorEnv, launch_server  # noqa: E402
from artisynth_rl._http import BATCH, HttpClient  # noqa: E402
from artisynth_rl.codec import step_prefix  # noqa: E402

_CONTENT_LENGTH = re.compile(rb"\r\ncontent-length: *(\d+)", re.IGNORECASE)

SPINE = "lumbar-spine"
P2P = "point2point"


@dataclass
class Row:
    what: str
    steps_per_s: float
    us_per_call: float
    note: str = ""


def timed(fn: Callable[[int], None], seconds: float, min_calls: int = 20) -> tuple[int, float]:
    """Call ``fn(i)`` for at least ``seconds`` (and ``min_calls``); returns (calls, elapsed)."""
    for i in range(3):  # warm-up
        fn(i)
    calls = 0
    start = time.perf_counter()
    deadline = start + seconds
    while True:
        fn(calls)
        calls += 1
        if calls >= min_calls and (calls % 8 == 0) and time.perf_counter() >= deadline:
            break
    return calls, time.perf_counter() - start


def actions_for(rng: np.random.Generator, shape: tuple[int, ...], k: int = 10) -> list[np.ndarray]:
    """``k`` excitation arrays uniform in [0, 0.1] (as bench/physics_vs_mujoco.py drives MuJoCo)."""
    return [rng.uniform(0.0, 0.1, size=shape).astype(np.float32) for _ in range(k)]


# -- server-side time from /metrics ------------------------------------------------------------

_SUM = re.compile(r"^artisynth_http_request_duration_seconds_sum\{(?P<labels>.*)\}\s+(?P<v>\S+)$")
_COUNT = re.compile(r"^artisynth_http_request_duration_seconds_count\{(?P<labels>.*)\}\s+(?P<v>\S+)$")


def server_time(client: HttpClient, route: str) -> tuple[float, int] | None:
    """(seconds, requests) the server has spent on POST ``route`` so far, or None without /metrics."""
    try:
        resp = client.request("GET", "/metrics", accept="text/plain")
    except Exception:
        return None
    if resp.status != 200:
        return None
    total, count = 0.0, 0
    want = f'route="{route}"'
    for line in resp.body.decode().splitlines():
        for pat in (_SUM, _COUNT):
            m = pat.match(line)
            if m and want in m.group("labels") and 'method="POST"' in m.group("labels"):
                if pat is _SUM:
                    total += float(m.group("v"))
                else:
                    count += int(float(m.group("v")))
    return total, count


@contextlib.contextmanager
def measure_server(client: HttpClient, route: str) -> Iterator[list[float]]:
    """Yields a list that holds [server seconds, requests] for the block once it ends."""
    out: list[float] = []
    before = server_time(client, route)
    yield out
    after = server_time(client, route)
    if before is not None and after is not None and after[1] > before[1]:
        out.extend([after[0] - before[0], after[1] - before[1]])


# -- the rows ----------------------------------------------------------------------------------


def bench_health(url: str, seconds: float) -> tuple[Row, float | None]:
    """``GET /health`` round trips: no work in the server, so the HTTP and Python floor."""
    client = HttpClient(url)
    calls, elapsed = timed(lambda _i: client.call("GET", "/health"), seconds)
    client.close()
    return Row("single request, GET /health (no work: the HTTP floor)", calls / elapsed, elapsed / calls * 1e6,
               "requests/s, not steps"), None  # fmt: skip


def bench_single(url: str, model: str, seconds: float, metrics: HttpClient) -> tuple[Row, float | None]:
    env = ArtiSynthBase(url, model)
    env.reset(seed=0)
    acts = actions_for(np.random.default_rng(0), env.action_space.shape)

    def step(i: int) -> None:
        _, _, term, trunc, _ = env.step(acts[i % len(acts)])
        if term or trunc:
            env.reset()

    with measure_server(metrics, "/envs/{id}/step") as srv:
        calls, elapsed = timed(step, seconds)
    env.close()
    us = elapsed / calls * 1e6
    server_us = srv[0] / srv[1] * 1e6 if srv else None
    note = f"server-side {server_us:.0f} us/step" if server_us is not None else ""
    d = env.action_space.shape[0]
    return Row(f"single env, JSON step ({model}, {d} actions)", calls / elapsed, us, note), server_us


def bench_vector(
    url: str,
    model: str,
    n: int,
    seconds: float,
    metrics: HttpClient,
    connections: int = 1,
    config: dict[str, Any] | None = None,
) -> tuple[Row, float | None]:
    venv = ArtiSynthVectorEnv(n, url, model, config=config, connections_per_server=connections)
    venv.reset(seed=0)
    acts = actions_for(np.random.default_rng(n), venv.action_space.shape)

    def step(i: int) -> None:
        venv.step(acts[i % len(acts)])

    with measure_server(metrics, "/batch/step") as srv:
        calls, elapsed = timed(step, seconds)
    venv.close()
    rate = calls * n / elapsed
    if connections > 1:
        label = f"vector env, binary batch, N = {n} ({model}), {connections} connections"
        return Row(label, rate, elapsed / calls * 1e6, ""), None
    server_rate = srv[1] * n / srv[0] if srv else None
    note = ""
    if server_rate is not None:
        note = f"server in-process {server_rate:,.0f} steps/s; Python gets {rate / server_rate:.0%}"
    return Row(f"vector env, binary batch, N = {n} ({model})", rate, elapsed / calls * 1e6, note), server_rate


def bench_raw_socket(
    url: str, model: str, n: int, seconds: float, metrics: HttpClient, config: dict[str, Any] | None = None
) -> tuple[Row, float | None]:
    """The same batch steps from a client that does nothing but send and read them: the floor.

    The request is framed as the vector env frames it (its HTTP head, the batch header and ids,
    then the actions); the answer is read until its ``Content-Length`` and not decoded. What
    this client leaves of the server's rate is what the HTTP round trip itself costs.
    """
    venv = ArtiSynthVectorEnv(n, url, model, config=config)
    venv.reset(seed=0)
    d = venv.single_action_space.shape[0]
    prefix = step_prefix(np.asarray(venv.env_ids, dtype=np.uint64), d, autoreset=True)
    framing = HttpClient(url)
    head = framing.head("POST", "/batch/step", len(prefix) + 4 * n * d, content_type=BATCH, accept=BATCH) + prefix
    framing.close()
    bodies = [a.astype(np.float32).tobytes() for a in actions_for(np.random.default_rng(n), venv.action_space.shape)]
    host, port = url.split("//", 1)[1].rsplit(":", 1)
    sock = socket.create_connection((host, int(port)))
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    buf = bytearray(1 << 22)
    view = memoryview(buf)

    def step(i: int) -> None:
        sock.sendmsg([head, bodies[i % len(bodies)]])
        got, need = 0, -1
        while need < 0 or got < need:
            r = sock.recv_into(view[got:])
            if not r:
                raise ConnectionError("the server closed the connection")
            got += r
            if need < 0 and (end := buf.find(b"\r\n\r\n", 0, got)) >= 0:
                m = _CONTENT_LENGTH.search(bytes(buf[:end]))
                if m is None:
                    raise ConnectionError("an answer without Content-Length")
                need = end + 4 + int(m.group(1))

    with measure_server(metrics, "/batch/step") as srv:
        calls, elapsed = timed(step, seconds)
    sock.close()
    venv.close()
    rate = calls * n / elapsed
    server_rate = srv[1] * n / srv[0] if srv else None
    note = ""
    if server_rate is not None:
        note = f"server in-process {server_rate:,.0f} steps/s; this client gets {rate / server_rate:.0%}"
    return Row(f"raw socket client, binary batch, N = {n} (send and read only)", rate, elapsed / calls * 1e6, note), (
        rate / server_rate if server_rate else None
    )


def bench_mujoco(seconds: float) -> Row | None:
    try:
        import mujoco
        import myotorso
    except ImportError as e:  # pragma: no cover - the venv has them
        print(f"MuJoCo row skipped: {e}", file=sys.stderr)
        return None
    model = myotorso.load_model()
    model.opt.timestep = 0.002
    data = mujoco.MjData(model)
    controls = np.random.default_rng(0).uniform(0.0, 0.1, size=(10, model.nu))

    def control_step(i: int) -> None:
        if i % 200 == 0:
            mujoco.mj_resetData(model, data)
        data.ctrl[:] = controls[i % 10]
        for _ in range(5):
            mujoco.mj_step(model, data)

    calls, elapsed = timed(control_step, seconds, min_calls=200)
    return Row(
        f"MuJoCo {mujoco.__version__} MyoTorso in-process ({model.nu} muscles, 5 x 2 ms)",
        calls / elapsed,
        elapsed / calls * 1e6,
        "one core, this process",
    )


def bench_mujoco_all_cores(seconds: float) -> Row | None:
    """MuJoCo's threaded rollout on every core this process may use (the server's cores)."""
    try:
        import mujoco
        from physics_vs_mujoco import cores, mujoco_rollout_us_per_control_step
    except ImportError as e:  # pragma: no cover - the venv has them
        print(f"MuJoCo rollout row skipped: {e}", file=sys.stderr)
        return None
    n = cores()
    us = mujoco_rollout_us_per_control_step(max(200, int(seconds * 1000)), n)
    return Row(
        f"MuJoCo {mujoco.__version__} MyoTorso, mujoco.rollout with {n} threads",
        1e6 / us,
        us,
        f"{n} cores, the same as the server's",
    )


def bench_sim_tool(tool: Path | None, seconds: float) -> Row | None:
    """This project's physics alone, one core: ``sim-tool bench-step`` (a reference, not a goal)."""
    import json
    import subprocess

    if tool is None:
        env = os.environ.get("ARTISYNTH_SIM_TOOL")
        tool = Path(env) if env else REPO / "target" / "release" / "sim-tool"
    if not tool.is_file():
        return None
    steps = max(200, int(seconds * 10_000))
    out = subprocess.run(
        [str(tool), "bench-step", "--model", SPINE, "--steps", str(steps)], check=True, capture_output=True, text=True
    )
    us = float(json.loads(out.stdout)["us_per_step"])
    return Row("physics only: sim-tool bench-step (lumbar-spine, one core)", 1e6 / us, us, "no HTTP, no task")


def markdown(rows: list[Row], summary: list[str], header: str) -> str:
    lines = [header, "", "| what | env-steps/s | us per call | note |", "|---|---:|---:|---|"]
    for r in rows:
        lines.append(f"| {r.what} | {r.steps_per_s:,.0f} | {r.us_per_call:,.1f} | {r.note} |")
    lines.append("")
    lines.extend(f"- {s}" for s in summary)
    return "\n".join(lines) + "\n"


def run(url: str, args: argparse.Namespace) -> str:
    metrics = HttpClient(url)
    sec = args.seconds
    # Every measurement runs `repeats` times, the rows interleaved (a noisy neighbour on this
    # shared machine hits all of them alike); the best of each row is reported.
    jobs: dict[str, Callable[[], tuple[Row | None, float | None]]] = {
        "health": lambda: bench_health(url, sec),
        "spine": lambda: bench_single(url, SPINE, sec, metrics),
        "p2p": lambda: bench_single(url, P2P, sec, metrics),
    }
    for n in args.sizes:
        jobs[f"vec{n}"] = lambda n=n: bench_vector(url, args.model, n, sec, metrics, 1, args.config)
        for c in args.connections:
            if c > 1 and n >= 2 * c:
                jobs[f"vec{n}c{c}"] = lambda n=n, c=c: bench_vector(url, args.model, n, sec, metrics, c, args.config)
    ref = 64 if 64 in args.sizes else max(args.sizes)
    jobs["raw"] = lambda: bench_raw_socket(url, args.model, ref, sec, metrics, args.config)
    jobs["physics"] = lambda: (bench_sim_tool(args.sim_tool, sec), None)
    jobs["mujoco"] = lambda: (bench_mujoco(sec), None)
    jobs["mujoco_all"] = lambda: (bench_mujoco_all_cores(sec), None)
    results: dict[str, list[tuple[Row, float | None]]] = {k: [] for k in jobs}
    for _ in range(args.repeats):
        for key, job in jobs.items():
            row, extra = job()
            if row is not None:
                results[key].append((row, extra))
    metrics.close()
    best: dict[str, tuple[Row, float | None]] = {
        k: max(v, key=lambda rx: rx[0].steps_per_s) for k, v in results.items() if v
    }
    rows = [best[k][0] for k in ("health", "spine", "p2p")]
    vec = {n: best[f"vec{n}"][0].steps_per_s for n in args.sizes}
    rows += [best[k][0] for k in best if k.startswith("vec")]
    if "raw" in best:
        rows.append(best["raw"][0])
    ref_n = 64 if 64 in vec else max(vec)
    # The server's own rate: the best over the repeats of that row (each measured with its run).
    server_runs = [x for _, x in results[f"vec{ref_n}"] if x is not None]
    srv = max(server_runs) if server_runs else None
    if srv is not None:
        rows.append(
            Row(f"server in-process, /batch/step N = {ref_n} (its /metrics time)", srv, ref_n / srv * 1e6,
                "no benchmark route; server-measured request time")
        )  # fmt: skip
    physics = best["physics"][0] if "physics" in best else None
    if physics is not None:
        rows.append(physics)
    mj = best["mujoco"][0] if "mujoco" in best else None
    if mj is not None:
        rows.append(mj)
    mj_all = best["mujoco_all"][0] if "mujoco_all" in best else None
    if mj_all is not None:
        rows.append(mj_all)
    single_p2p, single_spine = best["p2p"][0], best["spine"][0]

    summary = []
    if mj is not None:
        ratio = vec[ref_n] / mj.steps_per_s
        summary.append(f"vector env N = {ref_n} / MuJoCo in-process on one core: {ratio:.1f} x")
    if mj_all is not None:
        ratio = vec[ref_n] / mj_all.steps_per_s
        summary.append(
            f"vector env N = {ref_n} / MuJoCo on the same cores (rollout): {ratio:.1f} x (goal >= 20 x): "
            + ("met" if ratio >= 20 else "NOT met")
        )
    if srv is not None:
        for key in [k for k in best if k == f"vec{ref_n}" or k.startswith(f"vec{ref_n}c")]:
            frac = best[key][0].steps_per_s / srv
            conns = key.removeprefix(f"vec{ref_n}").lstrip("c") or "1"
            summary.append(
                f"vector env N = {ref_n}, {conns} connection(s) / server in-process: {frac:.0%} (goal >= 90 %): "
                + ("met" if frac >= 0.9 else "NOT met")
            )
        raw_shares = [x for _, x in results.get("raw", []) if x is not None]
        if raw_shares:
            summary.append(
                f"raw socket client N = {ref_n} (send and read only, nothing decoded) / server in-process: "
                f"{max(raw_shares):.0%} (the HTTP round trip's own floor, best of the repeats)"
            )
    else:
        summary.append("server in-process rate: the server reported no /batch/step latency in /metrics; row skipped")
    rt = single_p2p.us_per_call / 1000
    summary.append(
        f"single JSON step round trip (point2point, negligible physics): {rt:.3f} ms (goal < 0.3 ms): "
        + ("met" if rt < 0.3 else "NOT met")
        + f"; lumbar-spine: {single_spine.us_per_call / 1000:.3f} ms including its physics step"
        + f"; GET /health: {best['health'][0].us_per_call / 1000:.3f} ms"
    )
    cpu = ""
    with contextlib.suppress(OSError):
        cpu = next(
            (ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
             if ln.startswith("model name")), ""
        )  # fmt: skip
    header = (
        f"Client throughput, {time.strftime('%Y-%m-%d %H:%M')}, Python {platform.python_version()}, "
        f"{os.cpu_count()} cores ({cpu}), server {url}; best of {args.repeats} x {args.seconds:g} s per row"
    )
    return markdown(rows, summary, header)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--url", help="a running server (default: start one with launch_server())")
    parser.add_argument("--binary", help="server binary for launch_server()")
    parser.add_argument("--model", default=SPINE, help="model of the vector-env rows")
    parser.add_argument("--sizes", default="1,16,64,256", help="vector env sizes")
    parser.add_argument("--connections", default="1", help="connections per server for the vector env rows, e.g. 1,2")
    parser.add_argument(
        "--config",
        type=json.loads,
        default=None,
        help='task configuration of the vector env rows, JSON ({"max_steps": 100000}: no resets)',
    )
    parser.add_argument("--seconds", type=float, default=2.0, help="time per row and repeat")
    parser.add_argument("--repeats", type=int, default=3, help="measure each row this often, keep the best")
    parser.add_argument("--sim-tool", type=Path, help="sim-tool binary for the physics-only row")
    parser.add_argument("--markdown", type=Path, help="also write the table here as Markdown")
    args = parser.parse_args()
    args.sizes = [int(s) for s in args.sizes.split(",") if s]
    args.connections = [int(c) for c in args.connections.split(",") if c]
    if args.url:
        text = run(args.url.rstrip("/"), args)
    else:
        # A quiet server: per-request log lines would cost it time.
        with launch_server(args.binary, env={"RUST_LOG": "warn"}) as server:
            text = run(server.url, args)
    print(text)
    if args.markdown:
        args.markdown.write_text(text)


if __name__ == "__main__":
    main()
