"""Contract test: schemathesis against the served ``openapi.yaml`` of the real server.

Every operation of the document gets generated requests (its examples, schemathesis' coverage
cases and random valid and invalid data, bounded by ``ARTISYNTH_CONTRACT_EXAMPLES``) and each
answer must not be a 5xx, must use a status the document lists for the operation, and must match
the response schema. The server runs with a token (sent with every request) and a small
``--max-envs`` so that creating environments also meets the 429 answer.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from artisynth_rl import launch_server

TOKEN = "contract-test-token"
CHECKS = "not_a_server_error,status_code_conformance,content_type_conformance,response_schema_conformance"


def _schemathesis() -> list[str]:
    exe = Path(sys.executable).with_name("schemathesis")
    if exe.exists():
        return [str(exe)]
    found = shutil.which("schemathesis")
    if found is None:
        pytest.skip("schemathesis is not installed (pip install -r tests/requirements.txt)")
    return [found]


def test_the_server_keeps_the_openapi_contract(tmp_path: Path) -> None:
    examples = os.environ.get("ARTISYNTH_CONTRACT_EXAMPLES", "15")
    with launch_server(args=["--token", TOKEN, "--max-envs", "48", "--idle-timeout", "0"]) as server:
        cmd = [
            *_schemathesis(),
            "run",
            f"{server.url}/openapi.yaml",
            "--url",
            server.url,
            "--header",
            f"Authorization: Bearer {TOKEN}",
            "--checks",
            CHECKS,
            "--phases",
            "examples,coverage,fuzzing",
            "--max-examples",
            examples,
            "--seed",
            "20240601",
            "--workers",
            "2",
            "--request-timeout",
            "30",
            "--max-time",
            os.environ.get("ARTISYNTH_CONTRACT_MAX_TIME", "100"),
            "--report",
            "junit",
            "--report-dir",
            str(tmp_path),
            "--output-truncate",
            "false",
        ]
        env = dict(os.environ, NO_COLOR="1", SCHEMATHESIS_TELEMETRY="false")
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path)
        alive = server.alive
        log = server.log_tail(60)
    out = run.stdout + run.stderr
    assert alive, f"the server died during the contract test:\n{log}\n{out[-4000:]}"
    assert run.returncode == 0, f"schemathesis found contract violations:\n{out[-20000:]}"
    assert "passed" in out.lower() or "no issues found" in out.lower(), out[-4000:]
