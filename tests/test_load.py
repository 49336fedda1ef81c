"""Load test, short: ``target/release/examples/loadtest`` (``server/examples/loadtest.rs``) starts
the real server and runs concurrent clients that create, reset, step and delete lumbar-spine
environments for ``ARTISYNTH_LOAD_SECONDS`` (10 s), then 200 idle environments for the memory
per environment. It must see zero errors, no environment left, and the server's resident memory
back within warm + max(20 %, 10 MiB) once every environment is deleted. No timing assertions:
throughput and latencies are reported only (in the test's output and its JSON report).
"""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _binary(env: str, default: Path) -> Path:
    p = Path(os.environ.get(env, default))
    if not p.is_file():
        pytest.skip(f"{p} is missing: cargo build --release --workspace --bins --example loadtest")
    return p


def test_many_clients_create_step_delete_without_errors_and_memory_comes_back(tmp_path: Path) -> None:
    loadtest = _binary("ARTISYNTH_LOADTEST_BIN", ROOT / "target/release/examples/loadtest")
    server = _binary("ARTISYNTH_SERVER_BIN", ROOT / "target/release/artisynth-server")
    report = tmp_path / "load.json"
    seconds = os.environ.get("ARTISYNTH_LOAD_SECONDS", "10")
    cmd = [
        str(loadtest),
        "--server",
        str(server),
        "--clients",
        "32",
        "--duration",
        seconds,
        "--steps",
        "20",
        "--memory-envs",
        "200",
        "--tolerance-pct",
        "20",
        "--tolerance-mib",
        "10",
        "--json",
        str(report),
    ]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    print(run.stdout)
    assert report.exists(), run.stdout + run.stderr
    r = json.loads(report.read_text())
    assert r["errors"] == 0, r["first_errors"]
    assert r["live_envs_after"] == 0
    assert r["steps"] > 0
    rss = r["rss_mib"]
    if rss["warm"] is not None:
        assert r["memory_ok"], f"resident memory did not come back: {rss}"
        mem = r["memory"]
        assert mem["rss_after_delete_mib"] <= mem["rss_before_mib"] + 10, mem
    assert run.returncode == 0, run.stdout + run.stderr
