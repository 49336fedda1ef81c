"""End-to-end test of the live viewer (``GET /viewer``) in headless Chromium.

Starts the real server (``artisynth_rl.launch_server``), opens the viewer in Debian's
``chromium`` driven by Playwright (never ``playwright install``: the browser comes from apt),
steps an environment over HTTP and checks through the page's own state (``window.viewerState``)
that the bodies, target and muscles are drawn and that the plots grow; then the same with a
token, and the replay of an episode file. Screenshots go to ``$ARTISYNTH_ARTIFACTS`` (default
``out/test-artifacts/``); with ``ARTISYNTH_UPDATE_DOCS=1`` the live one also replaces the
picture of docs/viewer.md, ``docs/img/viewer.png``.

Needs: ``pip install -r tests/requirements.txt`` (Playwright) and ``apt-get install chromium``;
skipped with a message otherwise.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = os.environ.get("ARTISYNTH_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-dev-shm-usage",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
TOKEN = "viewer-test-token-4f1c"
VIEWPORT = {"width": 1600, "height": 1000}
# A target that differs in the sagittal and the frontal plane.
TARGET = {"flexion_deg": 20.0, "lateral_bending_deg": 12.0, "axial_rotation_deg": 0.0}

sync_api = pytest.importorskip(
    "playwright.sync_api", reason="Playwright is not installed: pip install -r tests/requirements.txt"
)
if not Path(CHROMIUM).is_file():
    pytest.skip(
        f"no Chromium at {CHROMIUM}: apt-get install chromium (or set ARTISYNTH_CHROMIUM)",
        allow_module_level=True,
    )
launch = pytest.importorskip("artisynth_rl.server", reason="the artisynth_rl client is not installed")


def artifacts() -> Path:
    d = Path(os.environ.get("ARTISYNTH_ARTIFACTS") or ROOT / "out" / "test-artifacts")
    d.mkdir(parents=True, exist_ok=True)
    return d


class Http:
    """Minimal JSON client for the test's own requests."""

    def __init__(self, url: str, token: str | None = None) -> None:
        self.url = url
        self.token = token

    def __call__(self, method: str, path: str, body: Any = None) -> Any:
        headers = {"Accept": "application/json"}
        data = None
        if body is not None:
            data = json.dumps(body).encode()
            headers["Content-Type"] = "application/json"
        if self.token:
            headers["Authorization"] = f"Bearer {self.token}"
        req = urllib.request.Request(self.url + path, data=data, method=method, headers=headers)
        with urllib.request.urlopen(req, timeout=30) as resp:
            text = resp.read()
        return json.loads(text) if text else None


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS, headless=True)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture()
def server() -> Iterator[Any]:
    try:
        with launch.launch_server() as s:
            yield s
    except FileNotFoundError as e:
        pytest.skip(str(e))


@pytest.fixture()
def token_server() -> Iterator[Any]:
    # Debug-level request spans: they must show the event stream's URL with the token redacted.
    env = {"RUST_LOG": "info,tower_http=debug"}
    try:
        with launch.launch_server(args=["--token", TOKEN], env=env) as s:
            yield s
    except FileNotFoundError as e:
        pytest.skip(str(e))


def new_page(browser: Any) -> tuple[Any, list[str]]:
    page = browser.new_page(viewport=VIEWPORT, device_scale_factor=1)
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(f"pageerror: {e}"))
    page.on("console", lambda m: errors.append(f"console.error: {m.text}") if m.type == "error" else None)
    return page, errors


def state(page: Any) -> dict[str, Any]:
    return page.evaluate("() => JSON.parse(JSON.stringify(window.viewerState))")


def wait_for(page: Any, condition: str, timeout_ms: float = 15000) -> dict[str, Any]:
    """Wait until ``condition`` (JS over ``s = window.viewerState``) holds; returns the state."""
    try:
        page.wait_for_function(
            f"() => {{ const s = window.viewerState; return !!s && ({condition}); }}", timeout=timeout_ms
        )
    except sync_api.TimeoutError:
        raise AssertionError(f"timed out waiting for {condition}; viewerState = {state(page)}") from None
    return state(page)


def spine_env(http: Http, seed: int = 7) -> int:
    env = http("POST", "/envs", {"model": "lumbar-spine", "seed": seed, "config": {"max_steps": 200}})
    http("POST", f"/envs/{env['id']}/reset", {"options": {"target": TARGET}})
    return int(env["id"])


def drawn_pixels(page: Any, canvas_id: str) -> int:
    """Pixels of a canvas that are not (nearly) transparent."""
    return int(
        page.evaluate(
            """(id) => {
              const c = document.getElementById(id);
              const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
              let n = 0;
              for (let i = 3; i < d.length; i += 4) if (d[i] > 16) n++;
              return n;
            }""",
            canvas_id,
        )
    )


def step_and_watch(page: Any, http: Http, env: int, steps: int) -> dict[str, Any]:
    """Step `env` with FDAT `steps` times; the page must show every step (live, not polled)."""
    s = state(page)
    for _ in range(steps):
        t = http("POST", f"/envs/{env}/step", {"controller": "fdat"})
        s = wait_for(page, f"s.lastStep === {t['info']['step']} && s.framesDrawn > {s['framesDrawn']}")
    return s


def check_drawn(s: dict[str, Any]) -> None:
    assert s["bodiesDrawn"] >= 6, s
    assert s["musclesDrawn"] == 210, s
    assert s["ghostsDrawn"] == 5, s  # L1..L5 target orientations
    assert s["plotsDrawn"] > 0, s


def test_live_viewer_draws_the_spine_and_the_plots_follow_the_steps(server: Any, browser: Any) -> None:
    http = Http(server.url)
    env = spine_env(http)
    page, errors = new_page(browser)
    t0 = time.monotonic()
    page.goto(f"{server.url}/viewer?env={env}")
    s = wait_for(page, f"s.connected && s.env === {env} && s.framesDrawn > 0 && s.bodiesDrawn >= 6")
    assert s["mode"] == "live" and s["model"] == "lumbar-spine"
    assert s["lastStep"] == 0
    check_drawn(s)
    points0 = s["plotPoints"]

    s = step_and_watch(page, http, env, 5)
    assert s["lastStep"] == 5 and s["totalSteps"] == 5, s
    assert s["plotPoints"] >= points0 + 5, s
    check_drawn(s)
    for view in ("view-sagittal", "view-frontal", "view-top", "view-3d", "plot-distance", "plot-groups"):
        assert drawn_pixels(page, view) > 5000, view

    # More steps for a picture with the muscles at work and the target still ahead.
    s = step_and_watch(page, http, env, 7)
    assert s["lastStep"] == 12
    page.wait_for_timeout(300)
    shot = artifacts() / "viewer.png"
    page.screenshot(path=str(shot))
    assert shot.stat().st_size > 50_000
    if os.environ.get("ARTISYNTH_UPDATE_DOCS") == "1":
        docs = ROOT / "docs" / "img"
        docs.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(shot, docs / "viewer.png")

    # "Save frames" writes what the page received as an episode file (REPLAY.md).
    with page.expect_download() as dl:
        page.click("#record-save")
    saved = json.loads(Path(dl.value.path()).read_text())
    assert saved["format"] == "artisynth-rl-episode" and saved["model"] == "lumbar-spine"
    steps = saved["trials"][-1]["steps"]
    assert [f["step"] for f in steps] == list(range(13)), [f["step"] for f in steps]
    assert steps[-1]["info"]["step"] == 12 and steps[0]["info"] is None
    assert saved["config"]["weights"]["w_u"] == 1.0

    # The 3-D view turns with the mouse.
    box = page.locator("#view-3d").bounding_box()
    assert box is not None
    before = s["framesDrawn"]
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.mouse.move(box["x"] + box["width"] / 2 + 120, box["y"] + box["height"] / 2 + 30, steps=5)
    page.mouse.up()
    wait_for(page, f"s.framesDrawn > {before}")

    # The picker switches to another environment: a point2point one (a mass, six muscles and a
    # target position).
    p2p = http("POST", "/envs", {"model": "point2point", "seed": 5})["id"]
    http("POST", f"/envs/{p2p}/step", {"action": [0.6, 0.0, 0.3, 0.0, 0.0, 0.8]})
    page.click("#env-refresh")
    page.wait_for_selector(f"#env-select option[value='{p2p}']", state="attached")
    page.select_option("#env-select", str(p2p))
    s = wait_for(page, f"s.connected && s.env === {p2p} && s.model === 'point2point' && s.musclesDrawn === 6")
    assert s["bodiesDrawn"] == 1 and s["ghostsDrawn"] == 1 and s["lastStep"] == 1, s
    page.screenshot(path=str(artifacts() / "viewer-point2point.png"))

    # Deleting the environment ends the stream; the page says so and keeps the last picture.
    page.select_option("#env-select", str(env))
    wait_for(page, f"s.connected && s.env === {env} && s.lastStep === 12")
    http("DELETE", f"/envs/{env}")
    s = wait_for(page, "!s.connected && s.status.includes('deleted')")
    assert s["bodiesDrawn"] >= 6
    assert not errors, errors
    assert time.monotonic() - t0 < 60


def test_viewer_with_a_token_asks_for_it_and_streams_with_it(token_server: Any, browser: Any) -> None:
    http = Http(token_server.url, TOKEN)
    env = spine_env(http, seed=3)
    # Without the token the data routes answer 401, the page itself does not need it.
    with pytest.raises(urllib.error.HTTPError) as e:
        Http(token_server.url)("GET", "/envs")
    assert e.value.code == 401
    with urllib.request.urlopen(f"{token_server.url}/viewer", timeout=10) as resp:
        assert resp.status == 200
        csp = resp.headers["Content-Security-Policy"]
        assert "default-src 'none'" in csp and "script-src 'self'" in csp

    page, errors = new_page(browser)
    page.goto(f"{token_server.url}/viewer?env={env}")
    page.wait_for_selector("#token-form:not(.hidden)", timeout=15000)
    assert "token" in state(page)["status"]
    page.fill("#token-input", TOKEN)
    page.click("#token-form button[type=submit]")
    s = wait_for(page, f"s.connected && s.env === {env} && s.bodiesDrawn >= 6")
    check_drawn(s)
    s = step_and_watch(page, http, env, 3)
    assert s["lastStep"] == 3
    assert page.evaluate("() => sessionStorage.length") == 1
    page.screenshot(path=str(artifacts() / "viewer-token.png"))
    # The 401s of the first attempt are console errors of the browser; nothing else may fail.
    assert not [m for m in errors if "401" not in m], errors
    log = token_server.log_path.read_text(errors="replace")
    assert "/events" in log, "debug request spans are logged"
    assert TOKEN not in log, "the token leaked into the log"
    assert "token=REDACTED" in log


def replay_file(http: Http, steps: int) -> dict[str, Any]:
    """An episode file as the evaluation tool writes it: state snapshots plus each step's info."""
    env = spine_env(http, seed=11)
    frames = [http("GET", f"/envs/{env}/state")]
    for _ in range(steps):
        t = http("POST", f"/envs/{env}/step", {"controller": "fdat"})
        f = http("GET", f"/envs/{env}/state")
        f.update(reward=t["reward"], terminated=t["terminated"], truncated=t["truncated"], info=t["info"])
        frames.append(f)
    config = http("GET", f"/envs/{env}")["config"]
    http("DELETE", f"/envs/{env}")
    return {
        "format": "artisynth-rl-episode",
        "version": 1,
        "model": "lumbar-spine",
        "config": config,
        "trials": [{"name": "flexion", "target": TARGET, "steps": frames}],
    }


def test_replay_of_an_episode_file_plays_and_scrubs(server: Any, browser: Any, tmp_path: Path) -> None:
    http = Http(server.url)
    doc = replay_file(http, 10)
    path = tmp_path / "episode.json"
    path.write_text(json.dumps(doc))

    page, errors = new_page(browser)
    page.goto(f"{server.url}/viewer")
    wait_for(page, "s.status !== 'idle'")
    page.set_input_files("#replay-file", str(path))
    s = wait_for(page, "s.mode === 'replay' && s.replay.frames === 11 && s.bodiesDrawn >= 6")
    check_drawn(s)
    assert s["lastStep"] == 0 and s["plotPoints"] == 11
    page.evaluate(
        "() => { const r = document.getElementById('scrub'); r.value = '6'; r.dispatchEvent(new Event('input')); }"
    )
    s = wait_for(page, "s.lastStep === 6")
    page.click("#play")
    s = wait_for(page, "s.lastStep === 10 && !s.replay.playing", 10000)
    page.screenshot(path=str(artifacts() / "viewer-replay.png"))

    # The single-episode form {"frames": [...]} is read too.
    single = {"frames": doc["trials"][0]["steps"][:4]}
    assert page.evaluate("(t) => window.viewerLoadReplay(t, 'single.json')", json.dumps(single))
    s = wait_for(page, "s.replay.frames === 4 && s.lastStep === 0")
    assert s["replay"]["trials"] == 1
    assert not errors, errors


def test_the_viewer_draws_the_current_state_at_once_then_follows_the_stream(server: Any, browser: Any) -> None:
    """An environment that has not stepped since its reset is drawn from ``GET /envs/{id}/state``
    at once, before (here: while the test holds back) the event stream's first frame."""
    http = Http(server.url)
    env = spine_env(http, seed=5)  # reset, never stepped
    summary = http("GET", f"/envs/{env}")
    page, errors = new_page(browser)
    held: list[Any] = []

    def hold(route: Any) -> None:
        held.append(route)  # the streams get no answer until released

    page.route("**/events*", hold)
    page.goto(f"{server.url}/viewer?env={env}")
    s = wait_for(page, f"s.env === {env} && s.frameSource === 'state' && s.framesDrawn > 0")
    assert held, "the page opened no event stream"
    assert not s["connected"] and s["framesReceived"] == 0, s
    assert s["lastStep"] == 0 and s["episode"] == summary["episodes"] and s["model"] == "lumbar-spine", s
    assert "connecting to" not in s["status"], s
    check_drawn(s)
    for view in ("view-sagittal", "view-frontal", "view-top", "view-3d"):
        assert drawn_pixels(page, view) > 5000, view

    # Picking another environment that never stepped: drawn at once as well.
    p2p = http("POST", "/envs", {"model": "point2point", "seed": 2})["id"]
    page.click("#env-refresh")
    page.wait_for_selector(f"#env-select option[value='{p2p}']", state="attached")
    page.select_option("#env-select", str(p2p))
    s = wait_for(page, f"s.env === {p2p} && s.frameSource === 'state' && s.musclesDrawn === 6")
    assert s["bodiesDrawn"] == 1 and s["ghostsDrawn"] == 1 and s["lastStep"] == 0 and not s["connected"], s

    # Released, the stream takes over and the page follows the steps.
    page.unroute("**/events*")
    for route in held:
        with contextlib.suppress(sync_api.Error):  # streams the page has closed meanwhile
            route.continue_()
    page.select_option("#env-select", str(env))
    s = wait_for(page, f"s.env === {env} && s.connected && s.frameSource === 'stream'")
    assert s["lastStep"] == 0
    s = step_and_watch(page, http, env, 2)
    assert s["lastStep"] == 2 and s["frameSource"] == "stream", s
    check_drawn(s)
    assert not errors, errors
