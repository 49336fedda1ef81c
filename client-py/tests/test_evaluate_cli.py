"""``artisynth-rl evaluate`` end to end: an untrained spine policy against FDAT, few trials and samples."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("matplotlib")

from artisynth_rl.envs import SpineEnv
from artisynth_rl.policy import RunningMeanStd, fetch_model, save_policy_file

PNGS = ("distance.png", "excitation_heatmap.png", "metrics.png", "flexion_extension.png")


def cli() -> list[str]:
    """The console script next to this Python, else ``python -m artisynth_rl.cli``."""
    script = Path(sys.executable).with_name("artisynth-rl")
    return [str(script)] if script.exists() else [sys.executable, "-m", "artisynth_rl.cli"]


def untrained_spine_policy(url: str, path: Path, action: str = "muscles") -> Path:
    """A policy file with the default networks, untrained, and zero-trained observation statistics."""
    from artisynth_rl.ppo import Agent

    env = SpineEnv(url, config={"action": action})
    try:
        obs_dim = int(np.prod(env.observation_space.shape))
        box = env.action_space
        act_dim = int(np.prod(box.shape))
        agent = Agent(obs_dim, act_dim)
        _, sha = fetch_model(url, env.model)
        data = {
            "algo": "ppo",
            "architecture": {
                "obs_dim": obs_dim,
                "act_dim": act_dim,
                "actor_hidden": [32, 64, 128, 256],
                "critic_hidden": [64, 64],
                "activation": "tanh",
                "log_std_init": -1.0,
            },
            "state_dict": agent.state_dict(),
            "obs_rms": RunningMeanStd((obs_dim,)).to_dict(),
            "env": {
                "env_id": "artisynth_rl/LumbarSpine-v1",
                "model": env.model,
                "config": env.config,
                "observation": env.config["observation"],
                "action": env.config["action"],
                "symmetric_actions": False,
                "action_low": box.low.tolist(),
                "action_high": box.high.tolist(),
                "excitation_low": env.excitation_space.low.tolist(),
                "excitation_high": env.excitation_space.high.tolist(),
            },
            "model": {"name": env.model, "sha256": sha},
            "command": "test",
            "args": {},
        }
    finally:
        env.close()
    return save_policy_file(path, data)


def run(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "MPLBACKEND": "Agg"}
    p = subprocess.run([*cli(), *args], capture_output=True, text=True, timeout=timeout, env=env)
    assert p.returncode == 0, p.stderr[-3000:]
    return p


def test_evaluate_writes_the_table_the_trials_and_the_plots(server_url: str, tmp_path: Path) -> None:
    policy = untrained_spine_policy(server_url, tmp_path / "policy.pt")
    out = tmp_path / "eval"
    example = tmp_path / "example.json"
    p = run(
        "evaluate",
        "--policy",
        str(policy),
        "--fdat",
        "--trials",
        "2",
        "--steps",
        "5",
        "--seed",
        "7",
        "--server-url",
        server_url,
        "--out",
        str(out),
        "--state-every",
        "2",
        "--example",
        str(example),
        "--example-every",
        "4",
    )
    assert (
        "| paper | FDAT |" in p.stdout and "| this run | PPO (" in p.stdout and "/policy.pt, paper/muscles)" in p.stdout
    )

    md = (out / "results.md").read_text()
    for row in (
        "| this run | PPO",
        "| this run | FDAT (force scale 1,",
        "| paper | FDAT | 8.00e-04",
        "| paper | RL (PPO)",
    ):
        assert row in md, row
    assert "Command: `" in md and "evaluate" in md and "Machine:" in md
    assert "| holdable trials |" in md, "the table of the targets the muscles can hold"
    for png in PNGS:
        assert (out / png).stat().st_size > 1000, png
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    metrics = json.loads((out / "metrics.json").read_text())
    for name in ("policy", "fdat"):
        m = metrics["metrics"][name]
        assert m["trials"] == 2 and m["samples"] == 10
        for key in ("error_c", "error_s", "error_t", "error_e"):
            assert np.isfinite(m[key]["mean"]) and m[key]["std"] >= 0
        assert m["time_us"] > 0 and m["time_relative"] >= 1.0
    assert min(m["time_relative"] for m in metrics["metrics"].values()) == 1.0
    # The FDAT env ran the recommended settings on the policy's task.
    cfg = metrics["settings"]["effective_config"]["fdat"]
    # One set of weights: the reward's (w_d 1e-3, w_r 1e-2), at the task's strength.
    assert cfg["force_scale"] == 1.0 and cfg["fdat"]["w_d"] == 1e-3 and cfg["fdat"]["w_r"] == 1e-2
    assert cfg["strength"] == "paper" and cfg["tracking_scale"] == "degrees"
    for key in ("error_c_second_half", "error_s_second_half"):
        assert np.isfinite(metrics["metrics"]["fdat"][key]["mean"])
    assert cfg["max_steps"] == 5 and cfg["terminate_on_success"] is False
    assert metrics["settings"]["effective_config"]["policy"]["max_steps"] == 5

    doc = json.loads((out / "trials.json").read_text())
    assert doc["format"] == "artisynth-rl-episode" and doc["model"] == "lumbar-spine"
    assert [t["controller"] for t in doc["trials"]] == ["policy", "policy", "fdat", "fdat"]
    by = {(t["controller"], t["trial"]): t for t in doc["trials"]}
    for i in range(2):
        assert by[("policy", i)]["target"] == by[("fdat", i)]["target"]  # the same targets
        assert by[("policy", i)]["seed"] == 7 + i
        # Holdability depends on the muscle strength, so each controller's env answers for itself.
        for c in ("policy", "fdat"):
            assert isinstance(by[(c, i)]["holdable"], bool) and by[(c, i)]["hold_residual_nm"] >= 0
    t = by[("fdat", 0)]
    assert len(t["series"]["distance_deg"]) == 5 and len(t["series"]["excitation_step_norm"]) == 4
    assert len(t["series"]["solve_time_us"]) == 5 and set(t["series"]["group_excitation"]) >= {"RA", "MF"}
    # Frames: the reset, every second state, the last; each the server's state snapshot and more.
    assert [f["step"] for f in t["steps"]] == [0, 2, 4, 5]
    f = t["steps"][1]
    for key in ("time", "step", "model", "bodies", "target", "muscles", "diverged", "info", "reward", "action", "fdat"):
        assert key in f, key
    assert len(f["muscles"]) == 210 and {"excitation", "activation", "path", "group"} <= set(f["muscles"][0])
    assert f["info"]["distance_deg"] == t["series"]["distance_deg"][1]
    assert t["steps"][0]["reward"] is None
    assert [m["excitation"] for m in f["muscles"]] == pytest.approx(f["action"], abs=2e-6)

    ex = json.loads(example.read_text())
    assert [t["name"] for t in ex["trials"]] == [by[("policy", 0)]["name"], by[("fdat", 0)]["name"]]
    assert [f["step"] for f in ex["trials"][0]["steps"]] == [0, 4, 5]


def test_evaluate_a_groups_policy_spreads_its_actions(server_url: str, tmp_path: Path) -> None:
    policy = untrained_spine_policy(server_url, tmp_path / "groups.pt", action="groups")
    out = tmp_path / "eval"
    run(
        "evaluate",
        "--policy",
        str(policy),
        "--trials",
        "1",
        "--steps",
        "3",
        "--server-url",
        server_url,
        "--out",
        str(out),
    )
    doc = json.loads((out / "trials.json").read_text())
    (t,) = doc["trials"]
    f = t["steps"][-1]
    assert len(f["action"]) == 20 and len(f["muscles"]) == 210
    # error_e is on the 210 applied excitations, not the 20 group values.
    spread = np.array([m["excitation"] for m in f["muscles"]])
    assert t["series"]["excitation_norm"][-1] == pytest.approx(float(np.linalg.norm(spread)), abs=1e-5)


def test_evaluate_zero_excitation_reference(server_url: str, tmp_path: Path) -> None:
    out = tmp_path / "eval"
    run(
        "evaluate",
        "--zero",
        "--trials",
        "1",
        "--steps",
        "3",
        "--state-every",
        "0",
        "--server-url",
        server_url,
        "--out",
        str(out),
    )
    m = json.loads((out / "metrics.json").read_text())["metrics"]["zero"]
    assert m["error_e"]["mean"] == 0.0 and m["error_t"]["mean"] == 0.0 and m["time_us"] is None
    assert "| this run | zero excitation (passive spine) |" in (out / "results.md").read_text()
    for png in PNGS:
        assert (out / png).stat().st_size > 1000, png


def test_evaluate_needs_something_to_evaluate(tmp_path: Path) -> None:
    p = subprocess.run([*cli(), "evaluate", "--out", str(tmp_path)], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "give --policy, --fdat or both" in p.stderr


def test_help() -> None:
    p = subprocess.run([*cli(), "evaluate", "--help"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0
    for flag in ("--policy", "--fdat", "--fdat-default", "--trials", "--steps", "--state-every", "--force-scale"):
        assert flag in p.stdout, flag


def test_task_v1_re_evaluates_an_earlier_task_on_the_faithful_one(server_url: str, tmp_path: Path) -> None:
    """``--task v1``: a v0 policy keeps only its observation and action modes; FDAT and the policy
    then run on task v1's defaults (the same targets); ``--task trained`` keeps the v0 task."""
    import argparse

    from artisynth_rl.envs import TASK_V0
    from artisynth_rl.evaluate import add_parser
    from artisynth_rl.evaluate.cli import _controllers
    from artisynth_rl.policy import load_policy_file

    path = untrained_spine_policy(server_url, tmp_path / "v1.pt", action="groups")
    data = load_policy_file(path)
    data["env"]["env_id"] = "artisynth_rl/LumbarSpine-v0"
    data["env"]["config"] = {k: v for k, v in data["env"]["config"].items() if k not in TASK_V0}
    data["env"]["config"]["force_scale"] = 2.0
    v0 = save_policy_file(tmp_path / "v0.pt", data)
    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers(dest="command"))
    for task, strength in (("trained", "myotorso"), ("v1", None)):
        ns = parser.parse_args(["evaluate", "--policy", str(v0), "--fdat", "--task", task])
        policy, fdat = _controllers(ns, steps=5)
        assert policy.config.get("strength") == strength, (task, policy.config)
        assert fdat.config.get("strength") == strength
        assert policy.config["action"] == "groups" and policy.config["max_steps"] == 5
        if task == "v1":
            assert "force_scale" not in policy.config and "target_range" not in policy.config
        else:
            assert policy.config["force_scale"] == 2.0
