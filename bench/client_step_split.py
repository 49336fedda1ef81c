#!/usr/bin/env python3
"""Where the vector env's own time goes in one step: the client's parts of a ``/batch/step``.

Steps an ``ArtiSynthVectorEnv`` of N default ``lumbar-spine`` environments in a loop and times,
per step: ``step_async`` (and the ``sendmsg`` of the request inside it), the wait until the answer
is readable (the server's batch and the round trip), and ``step_wait`` after that, split into
reading the answer (``receive``), ``decode_arrays`` and ``_concat``. Prints medians over the
steps after the first 100. The client's own time is ``step_async`` plus ``step_wait``; what the
server's batch leaves of the rest is in ``bench/client_throughput.py`` (docs/benchmarks.md).

    cargo build --release -p artisynth-server
    .venv/bin/python bench/client_step_split.py [--n 64] [--steps 1500]
"""

from __future__ import annotations

import argparse
import select
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from artisynth_rl import vector
from artisynth_rl.server import launch_server

Times = dict[str, list[float]]


def timed(times: Times, name: str, f: Callable[..., Any]) -> Callable[..., Any]:
    """``f``, recording the seconds of each call under ``name``."""

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t = time.perf_counter()
        try:
            return f(*args, **kwargs)
        finally:
            times.setdefault(name, []).append(time.perf_counter() - t)

    return wrapper


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=64, help="environments in the vector env")
    parser.add_argument("--steps", type=int, default=1500, help="steps (the first 100 are not counted)")
    parser.add_argument("--binary", help="server binary (default: launch_server()'s)")
    args = parser.parse_args()
    if args.steps <= 100:
        parser.error("--steps must be more than the 100 that are not counted")
    times: Times = {}
    # The module-level functions step_wait_batch calls, wrapped (restored below).
    codec_decode, concat = vector.decode_arrays, vector._concat  # type: ignore[attr-defined]
    vector.decode_arrays = timed(times, "decode_arrays", codec_decode)  # type: ignore[attr-defined]
    vector._concat = timed(times, "_concat", concat)
    try:
        with launch_server(args.binary) as srv:
            venv = vector.ArtiSynthVectorEnv(args.n, srv.url, "lumbar-spine")
            venv.reset(seed=0)
            (shard,) = venv._shards
            client = shard.client
            client.receive = timed(times, "receive", client.receive)  # type: ignore[method-assign]
            client.send_parts = timed(times, "send_parts (sendmsg)", client.send_parts)  # type: ignore[method-assign]
            rng = np.random.default_rng(0)
            acts = [rng.uniform(0.0, 0.1, size=venv.action_space.shape).astype(np.float32) for _ in range(10)]
            for i in range(args.steps):
                if i == 100:
                    times.clear()
                t0 = time.perf_counter()
                venv.step_async(acts[i % len(acts)])
                t1 = time.perf_counter()
                sock = client._sock
                assert sock is not None, "the request is in flight on an open connection"
                select.select([sock], [], [])
                t2 = time.perf_counter()
                venv.step_wait()
                t3 = time.perf_counter()
                for name, dt in (("step_async", t1 - t0), ("wait for the answer", t2 - t1), ("step_wait", t3 - t2)):
                    times.setdefault(name, []).append(dt)
            venv.close()
    finally:
        vector.decode_arrays, vector._concat = codec_decode, concat  # type: ignore[attr-defined]
    print(f"vector env N = {args.n}, median over {args.steps - 100} steps (us)\n")
    print("| part | us per step |\n|---|---:|")
    parts = ("step_async", "send_parts (sendmsg)", "wait for the answer", "step_wait", "receive")
    for name in (*parts, "decode_arrays", "_concat"):
        if name in times:
            print(f"| {name} | {statistics.median(times[name]) * 1e6:.1f} |")


if __name__ == "__main__":
    main()
