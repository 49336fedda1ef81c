#!/usr/bin/env python3
"""One 10 ms lumbar-spine step of this project against MuJoCo and MyoSuite, in the same run.

MuJoCo runs MyoTorso (210 muscles) at its 2 ms physics step, five steps per 10 ms control step,
with random excitations; this project's step is timed by ``sim-tool bench-step`` (release build).
Rows, all in one run, interleaved per repeat (ours, MuJoCo, ...) so that a noisy neighbour hits
every row; the best of the repeats is reported for each:

- one core: ``sim-tool bench-step`` against MuJoCo's ``mj_step`` loop in this process;
- all cores (``len(os.sched_getaffinity(0))``): ``sim-tool bench-step --threads N``, one thread
  per core in one process, each stepping a simulation of its own of the one model (as a server's
  batch steps them), against MuJoCo's threaded rollout (``mujoco.rollout``, one thread per core,
  one independent MyoTorso trajectory per thread), as total 10 ms control steps per second.
  Both are timed around their stepping only, the model loaded and the simulations made before.
  One ``sim-tool bench-step`` process per core, timed from outside (their start-up included),
  is a row of its own: the measure of the runs before 2026-12-24 18:00 UTC (docs/benchmarks-history.md);
- MyoSuite ``myoTorsoPoseFixed-v0`` (PyPI ``myosuite``, which pins gymnasium < 1.3, so it runs
  in a venv of its own given by ``--myosuite-venv`` or ``$MYOSUITE_VENV``; the rows are skipped
  with a message when there is none): one env stepped in-process with random actions (its env
  step is 10 ms: 5 x 2 ms), and the same env in gymnasium's ``AsyncVectorEnv`` with one worker
  process per core (MyoSuite has no vectorization of its own).

    cargo build --release -p artisynth-sim --bin sim-tool
    python3 -m venv /path/venv-myosuite  # once && /path/venv-myosuite/bin/pip install myosuite
    .venv/bin/python bench/physics_vs_mujoco.py [--repeats 5] [--steps 2000]
                                                [--myosuite-venv /path/venv-myosuite]
                                                [--baseline-tool /path/to/older/sim-tool]
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "models" / "tools"))

# Runs inside the MyoSuite venv: prints {"single_us": ..., "vector_us": ...} (us per env step;
# for the vector env, wall time per batch step divided by the number of envs).
MYOSUITE_SCRIPT = r"""
import json, sys, time, warnings
warnings.filterwarnings("ignore")
import numpy as np
from myosuite.utils import gym

env_id, steps, workers, which = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
rng = np.random.default_rng(0)
out = {}
if which == "single":
    env = gym.make(env_id)
    env.reset(seed=0)
    acts = rng.uniform(0.0, 0.1, size=(10,) + env.action_space.shape)
    for n in range(20):
        env.step(acts[n % 10])
    ended = 0
    start = time.perf_counter()
    for n in range(steps):
        _, _, term, trunc, _ = env.step(acts[n % 10])
        if term or trunc:
            ended += 1
            env.reset()
    out["ended"] = ended
    out["us"] = (time.perf_counter() - start) * 1e6 / steps
else:
    import gymnasium
    # Same-step autoreset: every env step of the timed loop is a physics step.
    venv = gymnasium.vector.AsyncVectorEnv(
        [lambda: gym.make(env_id) for _ in range(workers)], shared_memory=True,
        autoreset_mode=gymnasium.vector.AutoresetMode.SAME_STEP,
    )
    venv.reset(seed=0)
    acts = rng.uniform(0.0, 0.1, size=(10,) + venv.action_space.shape)
    for n in range(10):
        venv.step(acts[n % 10])
    batches = max(1, steps // workers)
    ended = 0
    start = time.perf_counter()
    for n in range(batches):
        _, _, term, trunc, _ = venv.step(acts[n % 10])
        ended += int(np.sum(term | trunc))
    out["ended"] = ended
    out["us"] = (time.perf_counter() - start) * 1e6 / (batches * workers)
    venv.close()
out["env_dt"] = 0.01
print(json.dumps(out))
"""


def cores() -> int:
    return len(os.sched_getaffinity(0))


def myotorso_model():
    import myotorso

    model = myotorso.load_model()
    model.opt.timestep = 0.002
    return model


def mujoco_us_per_control_step(steps: int) -> float:
    import mujoco
    import numpy as np

    model = myotorso_model()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    controls = rng.uniform(0.0, 0.1, size=(10, model.nu))
    start = time.perf_counter()
    for n in range(steps):
        if n % 200 == 0:
            mujoco.mj_resetData(model, data)
        data.ctrl[:] = controls[n % 10]
        for _ in range(5):
            mujoco.mj_step(model, data)
    return (time.perf_counter() - start) * 1e6 / steps


def mujoco_rollout_us_per_control_step(steps: int, threads: int) -> float:
    """Total wall time per 10 ms control step with ``threads`` trajectories rolled out at once
    (``mujoco.rollout``, one thread each): ``threads`` x ``steps`` control steps in all, the
    excitation held over each control step's five physics steps, every trajectory restarting
    from the initial state every 200 control steps as the one-core loop does."""
    import mujoco
    import numpy as np
    from mujoco import rollout

    model = myotorso_model()
    datas = [mujoco.MjData(model) for _ in range(threads)]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, datas[0], state0, spec)
    initial = np.tile(state0, (threads, 1))
    rng = np.random.default_rng(0)
    controls = rng.uniform(0.0, 0.1, size=(10, model.nu))
    chunk = min(200, steps)
    ctrl = np.repeat(controls[np.arange(chunk) % 10], 5, axis=0)  # (5 chunk, nu)
    ctrl = np.tile(ctrl[None], (threads, 1, 1))
    runner = rollout.Rollout(nthread=threads)
    runner.rollout(model, datas, initial[:, :], ctrl[:, :5], skip_checks=False)  # warm-up
    start = time.perf_counter()
    done = 0
    while done < steps:
        runner.rollout(model, datas, initial, ctrl)
        done += chunk
    return (time.perf_counter() - start) * 1e6 / (done * threads)


def ours_us_per_step(tool: Path, steps: int, threads: int = 1) -> float:
    """Wall time per step of ``sim-tool bench-step`` (timed inside it): one simulation, or with
    ``threads`` > 1 as many stepped at once on as many threads of the one process."""
    out = subprocess.run(
        [str(tool), "bench-step", "--model", "lumbar-spine", "--steps", str(steps)]
        + (["--threads", str(threads)] if threads > 1 else []),
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    return float(json.loads(out.stdout)["us_per_step"])


def ours_parallel_us_per_step(tool: Path, steps: int, procs: int) -> float:
    """Total wall time per step with ``procs`` ``sim-tool bench-step`` processes at once."""
    cmd = [str(tool), "bench-step", "--model", "lumbar-spine", "--steps", str(steps)]
    start = time.perf_counter()
    running = [subprocess.Popen(cmd, stdout=subprocess.DEVNULL) for _ in range(procs)]
    for p in running:
        if p.wait() != 0:
            raise RuntimeError("sim-tool bench-step failed")
    return (time.perf_counter() - start) * 1e6 / (steps * procs)


def myosuite_python(venv: str | None) -> Path | None:
    if not venv:
        return None
    py = Path(venv) / "bin" / "python"
    return py if py.exists() else None


def myosuite_us(py: Path, env_id: str, steps: int, workers: int, which: str) -> float:
    out = subprocess.run(
        [str(py), "-c", MYOSUITE_SCRIPT, env_id, str(steps), str(workers), which],
        check=True, capture_output=True, text=True,
    )  # fmt: skip
    return float(json.loads(out.stdout.strip().splitlines()[-1])["us"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=2000, help="control steps per repeat")
    parser.add_argument("--tool", type=Path, default=REPO / "target" / "release" / "sim-tool")
    parser.add_argument("--baseline-tool", type=Path,
                        help="another sim-tool build (e.g. before a change) timed in the same run")  # fmt: skip
    parser.add_argument("--myosuite-venv", default=os.environ.get("MYOSUITE_VENV"),
                        help="venv with PyPI myosuite installed (default $MYOSUITE_VENV)")  # fmt: skip
    parser.add_argument("--myosuite-env", default="myoTorsoPoseFixed-v0")
    parser.add_argument("--myosuite-steps", type=int, default=400, help="env steps per repeat")
    args = parser.parse_args()
    import mujoco

    n = cores()
    py = myosuite_python(args.myosuite_venv)
    if py is None:
        print(
            "MyoSuite rows skipped: no venv with myosuite (give --myosuite-venv PATH or "
            "$MYOSUITE_VENV; create it with `python3 -m venv PATH && PATH/bin/pip install myosuite`)",
            file=sys.stderr,
        )
    rows: dict[str, list[float]] = {}

    def add(key: str, us: float) -> None:
        rows.setdefault(key, []).append(us)

    for _ in range(args.repeats):
        add("ours1", ours_us_per_step(args.tool, args.steps))
        if args.baseline_tool is not None:
            add("base1", ours_us_per_step(args.baseline_tool, args.steps))
        add("mj1", mujoco_us_per_control_step(args.steps))
        add("oursN", ours_us_per_step(args.tool, args.steps, n))
        add("oursP", ours_parallel_us_per_step(args.tool, args.steps, n))
        add("mjN", mujoco_rollout_us_per_control_step(args.steps, n))
        if py is not None:
            add("myo1", myosuite_us(py, args.myosuite_env, args.myosuite_steps, 1, "single"))
            add("myoN", myosuite_us(py, args.myosuite_env, args.myosuite_steps * n, n, "vector"))
    best = {k: min(v) for k, v in rows.items()}
    mjv = mujoco.__version__
    when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    print(f"{when}, {platform.node()}, {platform.processor() or platform.machine()}, {n} cores "
          f"(best of {args.repeats}, interleaved)\n")  # fmt: skip
    print("| simulator | cores | us per 10 ms control step | control steps/s | ours is x times faster |")
    print("|---|---:|---:|---:|---:|")

    def line(what: str, key: str, c: int, ours: str) -> None:
        if key not in best:
            return
        us = best[key]
        ratio = "" if key.startswith("ours") else f"{us / best[ours]:.2f}"
        print(f"| {what} | {c} | {us:.1f} | {1e6 / us:,.0f} | {ratio} |")

    line("this project, lumbar-spine (210 muscles, one 10 ms implicit step)", "ours1", 1, "ours1")
    line(f"this project, baseline build {args.baseline_tool}", "base1", 1, "ours1")
    line(f"MuJoCo {mjv}, MyoTorso (210 muscles, 5 x 2 ms), mj_step loop", "mj1", 1, "ours1")
    line(f"MyoSuite {args.myosuite_env}, one env in-process", "myo1", 1, "ours1")
    line(f"this project, {n} threads of one sim-tool process", "oursN", n, "oursN")
    line(f"this project, {n} sim-tool processes (timed from outside: their start-up included)", "oursP", n, "oursN")
    line(f"MuJoCo {mjv}, MyoTorso, mujoco.rollout with {n} threads", "mjN", n, "oursN")
    line(f"MyoSuite {args.myosuite_env}, gymnasium AsyncVectorEnv, {n} workers", "myoN", n, "oursN")
    print(f"\nratio against MuJoCo: {best['mj1'] / best['ours1']:.1f} on one core, "
          f"{best['mjN'] / best['oursN']:.1f} on {n} cores (goal: 20)")  # fmt: skip
    # What a second core gives each simulator: where the machine's "cores" are hardware threads
    # of one core (bench/shared_caches.sh tells), code that already keeps a core's units and
    # caches busy gains less from its second thread than code that waits on latency.
    print(f"{n} cores against one (control steps/s): this project {best['ours1'] / best['oursN']:.2f}x, "
          f"MuJoCo {best['mj1'] / best['mjN']:.2f}x")  # fmt: skip
    # The machine's speed can change between repeats (a neighbour starts or stops): the ratio of
    # the two rows measured back to back in each repeat is steadier than the ratio of the bests.
    for label, ours, peer in (("one core", "ours1", "mj1"), (f"{n} cores", "oursN", "mjN")):
        ratios = sorted(p / o for o, p in zip(rows[ours], rows[peer], strict=True))
        print(f"per-repeat ratio (MuJoCo / this project, measured back to back), {label}: "
              f"median {statistics.median(ratios):.1f}, range {ratios[0]:.1f} to {ratios[-1]:.1f}")  # fmt: skip


if __name__ == "__main__":
    main()
