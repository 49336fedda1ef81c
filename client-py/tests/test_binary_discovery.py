"""Where :func:`find_server_binary` looks, in order, and ``artisynth-rl serve``."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from artisynth_rl import find_server_binary
from artisynth_rl import server as server_mod


def _fake_binary(d: Path) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    p = d / "artisynth-server"
    p.write_text("#!/bin/sh\nexit 0\n")
    p.chmod(0o755)
    return p


@pytest.fixture()
def nowhere(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> Path:
    """No env var, no checkout, no wheel, nothing on PATH: each test adds one place."""
    monkeypatch.delenv("ARTISYNTH_SERVER_BIN", raising=False)
    monkeypatch.setattr(server_mod, "_repo_candidates", lambda: [])
    monkeypatch.setattr(server_mod, "_installed_candidates", lambda: [])
    monkeypatch.setenv("PATH", str(tmp_path / "empty-path"))
    return tmp_path


def test_nothing_found_names_the_ways_to_get_one(nowhere: Path) -> None:
    with pytest.raises(FileNotFoundError, match=r"pip wheel \./client-py"):
        find_server_binary()


def test_the_scripts_directory_of_the_environment_is_looked_at(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    scripts = tmp_path / "venv" / "bin"
    fake = _fake_binary(scripts)
    monkeypatch.delenv("ARTISYNTH_SERVER_BIN", raising=False)
    monkeypatch.setattr(server_mod, "_repo_candidates", lambda: [])
    monkeypatch.setattr(server_mod.sysconfig, "get_path", lambda name, *a, **k: str(scripts))
    assert fake in server_mod._installed_candidates()
    assert find_server_binary() == fake


def test_the_environment_variable_comes_before_the_installed_binary(
    nowhere: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    installed = _fake_binary(nowhere / "venv" / "bin")
    chosen = _fake_binary(nowhere / "own-build")
    monkeypatch.setattr(server_mod, "_installed_candidates", lambda: [installed])
    assert find_server_binary() == installed
    monkeypatch.setenv("ARTISYNTH_SERVER_BIN", str(chosen))
    assert find_server_binary() == chosen


def test_the_installed_binary_comes_before_a_checkout_and_path(nowhere: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    installed = _fake_binary(nowhere / "venv" / "bin")
    repo = _fake_binary(nowhere / "repo" / "target" / "release")
    on_path = _fake_binary(nowhere / "path-dir")
    monkeypatch.setenv("PATH", str(on_path.parent))
    assert find_server_binary() == on_path
    monkeypatch.setattr(server_mod, "_repo_candidates", lambda: [repo])
    assert find_server_binary() == repo
    monkeypatch.setattr(server_mod, "_installed_candidates", lambda: [installed])
    assert find_server_binary() == installed


def _cli(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "artisynth_rl.cli", *args], capture_output=True, text=True, timeout=60, env=env
    )


def test_serve_passes_every_argument_to_the_server() -> None:
    exe = find_server_binary()  # the real one (ARTISYNTH_SERVER_BIN or the checkout's)
    env = dict(os.environ, ARTISYNTH_SERVER_BIN=str(exe))
    r = _cli("serve", "--version", env=env)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("artisynth-server "), r.stdout
    r = _cli("serve", "--help", env=env)
    assert r.returncode == 0 and "--max-envs" in r.stdout and "--bind" in r.stdout, r.stdout
    r = _cli("serve", "--no-such-option", env=env)
    assert r.returncode != 0 and "--no-such-option" in r.stderr


def test_serve_without_a_binary_says_where_it_looked(tmp_path: Path) -> None:
    env = dict(os.environ, ARTISYNTH_SERVER_BIN=str(tmp_path / "missing"))
    r = _cli("serve", env=env)
    assert r.returncode == 2 and "ARTISYNTH_SERVER_BIN" in r.stderr, r.stderr
