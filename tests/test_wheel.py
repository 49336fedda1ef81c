"""The wheel brings the server: build it, install it where no checkout and no cargo are, use it.

``pip wheel ./client-py`` (setuptools-rust; with ``$ARTISYNTH_SERVER_BIN`` set, that already-built
binary is packaged through ``ARTISYNTH_SERVER_PREBUILT`` instead of compiling the server a second
time), then a fresh virtual environment in a temporary directory outside the repository gets the
wheel and its dependencies (pinned by ``client-py/constraints.txt``). There, with a ``PATH`` that
holds no cargo, no ``ARTISYNTH_SERVER_BIN`` and the temporary directory as the working directory,
a script finds the packaged binary, runs the README's Gymnasium quickstart as written (it starts
its server with ``launch_server()``) and both environment checkers (Gymnasium's and
stable-baselines3's) against a server that ``launch_server()`` started; ``artisynth-rl train``
starts the packaged server itself, and ``artisynth-rl serve`` runs it.

stable-baselines3 and torch (a few GB) are not installed into the fresh environment: a ``.pth``
file puts this interpreter's site-packages *after* the environment's own, so SB3 and torch
(for ``train``) import from there while ``artisynth_rl``, gymnasium and numpy come from the
fresh environment (the script asserts that).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import subprocess
import sys
import sysconfig
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLIENT = ROOT / "client-py"


def readme_quickstart() -> str:
    """The first Python block of the README's "From Python" section."""
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## From Python") :]
    m = re.search(r"```python\n(.*?)```", section, re.S)
    assert m, "no Python block in the README's From Python section"
    return m.group(1)


CHECKS = r"""
import json, os, shutil, sys, warnings
from pathlib import Path

prefix = Path(sys.prefix).resolve()
assert shutil.which("cargo") is None, shutil.which("cargo")
assert "ARTISYNTH_SERVER_BIN" not in os.environ

import gymnasium as gym
import numpy as np
import artisynth_rl
from artisynth_rl import find_server_binary, launch_server

for mod in (artisynth_rl, gym, np):
    assert Path(mod.__file__).resolve().is_relative_to(prefix), (mod.__name__, mod.__file__)
exe = find_server_binary().resolve()
assert exe.is_relative_to(prefix), exe

exec(compile(Path(sys.argv[1]).read_text(), "README quickstart", "exec"))

from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

checked = []
with launch_server() as server:
    assert Path(server.command[0]).resolve() == exe
    for env_id in ("artisynth_rl/LumbarSpine-v0", "artisynth_rl/Point2Point-v0"):
        env = gym.make(env_id, base_url=server.url)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            gym_check_env(env.unwrapped, skip_render_check=True)
        env.close()
        env = gym.make(env_id, base_url=server.url, symmetric_actions=True)
        with warnings.catch_warnings():
            warnings.simplefilter("error", UserWarning)
            sb3_check_env(env.unwrapped, warn=True)
        env.close()
        checked.append(env_id)
print(json.dumps({"server": str(exe), "checked": checked}))
"""


def _run(
    cmd: list[str], timeout: float, env: dict[str, str] | None = None, cwd: Path | None = None
) -> subprocess.CompletedProcess[str]:
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, cwd=cwd)
    assert r.returncode == 0, f"{cmd} failed ({r.returncode}):\n{r.stdout[-4000:]}\n{r.stderr[-8000:]}"
    return r


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def test_the_wheel_brings_the_server(tmp_path: Path) -> None:
    assert not tmp_path.resolve().is_relative_to(ROOT), "the test needs a directory outside the repository"
    dist = tmp_path / "dist"
    build_env = dict(os.environ)
    prebuilt = os.environ.get("ARTISYNTH_SERVER_BIN")
    if prebuilt:
        build_env["ARTISYNTH_SERVER_PREBUILT"] = prebuilt
    _run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", str(dist), str(CLIENT)],
        timeout=3600,
        env=build_env,
        cwd=tmp_path,
    )
    wheels = list(dist.glob("artisynth_rl-*.whl"))
    assert len(wheels) == 1, wheels
    assert re.search(r"-py3-none-(?!any)\w+\.whl$", wheels[0].name), wheels[0].name

    venv = tmp_path / "venv"
    # What the fresh environment runs with: no PYTHONPATH (nothing of the checkout), no
    # ARTISYNTH_* variables, no cargo on PATH.
    env = {k: v for k, v in os.environ.items() if not k.startswith(("ARTISYNTH_", "PYTHON", "VIRTUAL_ENV"))}
    cargo_free = [d for d in os.environ.get("PATH", "").split(os.pathsep) if d and not (Path(d) / "cargo").exists()]
    env["PATH"] = os.pathsep.join([str(venv / "bin"), *cargo_free])
    _run([sys.executable, "-m", "venv", str(venv)], timeout=300)
    vpy = venv / "bin" / "python"
    _run(
        [str(vpy), "-m", "pip", "install", "-q", str(wheels[0]), "-c", str(CLIENT / "constraints.txt")],
        timeout=1800,
        env=env,
        cwd=tmp_path,
    )
    assert (venv / "bin" / "artisynth-server").is_file()
    # SB3 (and torch) from this interpreter, after the fresh environment's own packages.
    where = "import sysconfig; print(sysconfig.get_paths()['purelib'])"
    purelib = Path(_run([str(vpy), "-c", where], 60, env=env, cwd=tmp_path).stdout.strip())
    ours = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (purelib / "zz_test_extra_site.pth").write_text("\n".join(sorted(ours)) + "\n")

    work = tmp_path / "work"
    work.mkdir()
    (work / "quickstart.py").write_text(readme_quickstart())
    (work / "checks.py").write_text(CHECKS)
    r = _run([str(vpy), "checks.py", "quickstart.py"], timeout=900, env=env, cwd=work)
    report = json.loads(r.stdout.strip().splitlines()[-1])
    assert report["checked"] == ["artisynth_rl/LumbarSpine-v0", "artisynth_rl/Point2Point-v0"], report
    assert Path(report["server"]).is_relative_to(venv.resolve())

    # `artisynth-rl train` starts the packaged server itself (torch from this interpreter too).
    tiny = ["--env", "Point2Point-v0", "--num-envs", "4", "--num-steps", "16", "--num-minibatches", "4"]
    tiny += ["--update-epochs", "2", "--total-timesteps", "64", "--no-progress", "--no-tensorboard"]
    tiny += ["--eval-episodes", "1", "--eval-max-steps", "5", "--run-dir", str(work / "run")]
    _run([str(venv / "bin" / "artisynth-rl"), "train", *tiny], timeout=600, env=env, cwd=work)
    assert (work / "run" / "policy.pt").is_file()

    # `artisynth-rl serve` runs the packaged server with the options given.
    port = _free_port()
    with (work / "serve.log").open("wb") as log:
        proc = subprocess.Popen(
            [str(venv / "bin" / "artisynth-rl"), "serve", "--bind", f"127.0.0.1:{port}", "--max-envs", "7"],
            env=env,
            cwd=work,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
    try:
        health = None
        for _ in range(600):
            if proc.poll() is not None:
                break
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=2) as resp:
                    health = json.loads(resp.read())
                    break
            except OSError:
                time.sleep(0.1)
        assert health is not None and health["status"] == "ok", (work / "serve.log").read_text()[-3000:]
    finally:
        proc.terminate()
        proc.wait(30)
    assert "max_envs=7" in re.sub(r"\x1b\[[0-9;]*m", "", (work / "serve.log").read_text())
    shutil.rmtree(venv, ignore_errors=True)
