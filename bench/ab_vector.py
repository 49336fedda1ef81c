#!/usr/bin/env python3
"""Two server builds against each other through the vector env, in interleaved rounds.

    cargo build --release -p artisynth-server && cp target/release/artisynth-server /tmp/server-a
    # ... change, build again ...
    .venv/bin/python bench/ab_vector.py /tmp/server-a target/release/artisynth-server \
        [--envs 64] [--rounds 8] [--seconds 3]

Both servers run at once (each on its own free port, both on every core), each with an
``ArtiSynthVectorEnv`` of ``--envs`` default spine environments (binary batches, same-step
autoreset, random excitations). Each round steps A's vector env for ``--seconds``, then B's, the
order alternating from round to round, so that the machine's drift falls on both alike; the idle
server waits in ``epoll``. Prints env-steps per second per round and the ratios B / A, with
their median: on these shared machines only ratios measured so count (docs/benchmarks.md).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from contextlib import ExitStack
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "client-py"))

from artisynth_rl.server import launch_server  # noqa: E402
from artisynth_rl.vector import ArtiSynthVectorEnv  # noqa: E402


def rate(env: ArtiSynthVectorEnv, actions: np.ndarray, seconds: float) -> float:
    """Env-steps per second of ``env`` stepped with ``actions`` in turn for ``seconds``."""
    steps = 0
    start = time.perf_counter()
    end = start + seconds
    while time.perf_counter() < end:
        env.step(actions[steps % len(actions)])
        steps += 1
    return steps * env.num_envs / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("a", type=Path, help="server binary A (the baseline)")
    parser.add_argument("b", type=Path, help="server binary B")
    parser.add_argument("--envs", type=int, default=64, help="environments per vector env")
    parser.add_argument("--rounds", type=int, default=8, help="interleaved rounds")
    parser.add_argument("--seconds", type=float, default=3.0, help="stepping time per build and round")
    args = parser.parse_args()
    if args.envs < 1 or args.rounds < 1 or not args.seconds > 0:
        parser.error("--envs and --rounds must be positive, --seconds above zero")
    rng = np.random.default_rng(0)
    actions = rng.random((64, args.envs, 210), dtype=np.float32)
    with ExitStack() as stack:
        envs = []
        for binary in (args.a, args.b):
            server = stack.enter_context(launch_server(binary))
            env = ArtiSynthVectorEnv(args.envs, base_url=server.url, model="lumbar-spine", seed=0)
            stack.callback(env.close)
            env.reset(seed=0)
            rate(env, actions, 1.0)  # warm-up
            envs.append(env)
        ratios = []
        for r in range(args.rounds):
            order = (0, 1) if r % 2 == 0 else (1, 0)
            got = [0.0, 0.0]
            for k in order:
                got[k] = rate(envs[k], actions, args.seconds)
            ratios.append(got[1] / got[0])
            print(f"round {r + 1}: A {got[0]:,.0f}  B {got[1]:,.0f} env-steps/s  B/A {ratios[-1]:.3f}", flush=True)
    low, high = min(ratios), max(ratios)
    print(f"B/A median {statistics.median(ratios):.3f} (range {low:.3f}-{high:.3f}, {len(ratios)} rounds)")


if __name__ == "__main__":
    main()
