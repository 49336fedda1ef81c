"""Contract test: schemathesis against the served ``openapi.yaml`` of the real server.

Every operation of the document gets generated requests (its examples, schemathesis' coverage
cases and random valid and invalid data, ``ARTISYNTH_CONTRACT_EXAMPLES`` per operation and round)
and each answer must not be a 5xx, must use a status the document lists for the operation, and
must match the response schema. The server runs with a token (sent with every request) and a small
``--max-envs`` so that creating environments also meets the 429 answer. Schemathesis repeats its
fuzzing rounds until ``ARTISYNTH_CONTRACT_MAX_TIME`` seconds (default 40) are spent: one run on
two cores generated 5,334 cases in 100 s, and 40 s give about 2,000 (set it higher for a longer
hunt).

The event stream (``GET /envs/{id}/events``) is left out of schemathesis' run: a stream of an
environment that exists ends only when the environment goes, so each such generated request
waited (one run spent 92 of its 120 s there), and schemathesis cannot read the events' schemas
out of ``text/event-stream``. :func:`test_the_event_stream_keeps_the_openapi_contract` checks it
instead: each event's data against its schema in the served document, and the problems' status
codes, content type and schema.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import jsonschema_rs
import pytest
import yaml
from artisynth_rl import launch_server

TOKEN = "contract-test-token"
CHECKS = "not_a_server_error,status_code_conformance,content_type_conformance,response_schema_conformance"
EVENTS = "/envs/{id}/events"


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
            "--exclude-path",
            EVENTS,
            "--workers",
            "2",
            "--request-timeout",
            "30",
            "--max-time",
            os.environ.get("ARTISYNTH_CONTRACT_MAX_TIME", "40"),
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


def _schema(doc: dict[str, Any], ref: str) -> jsonschema_rs.Validator:
    """A validator of the document's schema at ``ref`` (its own ``$ref``s resolved in the document)."""
    return jsonschema_rs.validator_for({"$ref": ref, "components": doc["components"]})


def _events(lines: Iterator[str]) -> Iterator[dict[str, str]]:
    """The events of a ``text/event-stream`` body: each a dict of its fields (comments skipped)."""
    event: dict[str, str] = {}
    for line in lines:
        if not line:
            if event:
                yield event
            event = {}
        elif not line.startswith(":"):
            name, _, value = line.partition(":")
            event[name] = value.removeprefix(" ")
    if event:
        yield event


def test_the_event_stream_keeps_the_openapi_contract() -> None:
    auth = {"Authorization": f"Bearer {TOKEN}"}
    with (
        launch_server(args=["--token", TOKEN, "--idle-timeout", "0"]) as server,
        httpx.Client(base_url=server.url, headers=auth, timeout=30) as http,
    ):
        doc = yaml.safe_load(http.get("/openapi.yaml").text)
        operation = doc["paths"][EVENTS]["get"]
        documented = {int(code) for code in operation["responses"]}
        frame, end = _schema(doc, "#/components/schemas/EventFrame"), _schema(doc, "#/components/schemas/EventEnd")
        problem = _schema(doc, "#/components/schemas/Problem")
        env_id = http.post("/envs", json={"model": "lumbar-spine"}).raise_for_status().json()["id"]

        # The problems: each status documented, a problem body of the document's schema.
        for path, headers, status in [
            (f"/envs/{env_id + 1000}/events", auth, 404),
            (f"/envs/{env_id}/events?fps=fast", auth, 400),
            (f"/envs/{env_id}/events", {"Authorization": "Bearer wrong"}, 401),
            (f"/envs/{env_id}/events?token=wrong", {}, 401),
        ]:
            resp = httpx.get(server.url + path, headers=headers, timeout=30)
            assert resp.status_code == status, (path, resp.status_code, resp.text)
            assert status in documented, (path, status)
            assert resp.headers["content-type"].startswith("application/problem+json"), resp.headers
            problem.validate(resp.json())

        # The stream: a frame at once, one after a step, and the end when the env is deleted.
        with http.stream("GET", f"/envs/{env_id}/events?fps=60") as resp:
            assert resp.status_code == 200 and 200 in documented
            assert resp.headers["content-type"].startswith("text/event-stream"), resp.headers
            events = _events(resp.iter_lines())
            first = next(events)
            assert first["event"] == "frame" and first["retry"] == "2000", first
            frame.validate(json.loads(first["data"]))
            step = http.post(f"/envs/{env_id}/step", json={"action": [0.1] * 210})
            step.raise_for_status()
            second = next(events)
            assert second["event"] == "frame", second
            data = json.loads(second["data"])
            frame.validate(data)
            assert data["step"] == 1 and data["info"] is not None, data
            http.delete(f"/envs/{env_id}").raise_for_status()
            last = next(events)
            assert last["event"] == "end", last
            end.validate(json.loads(last["data"]))
            assert json.loads(last["data"])["reason"] == "deleted"
            assert next(events, None) is None, "the stream ends after its end event"
