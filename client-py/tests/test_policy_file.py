"""The policy file: save/load round trip, weights-only loading, normalization, deterministic acting."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("torch")

import torch

from artisynth_rl import ArtiSynthVectorEnv
from artisynth_rl.policy import (
    FORMAT,
    VERSION,
    Policy,
    PolicyFormatError,
    RunningMeanStd,
    canonical_json,
    fetch_model,
    load_policy_file,
    model_sha256,
    save_policy_file,
)
from artisynth_rl.ppo import Agent, Args, _rng_state, _set_rng_state, policy_metadata


def policy_data(symmetric: bool, obs_dim: int = 6, act_dim: int = 6) -> dict[str, Any]:
    torch.manual_seed(3)
    agent = Agent(obs_dim, act_dim, actor_hidden=(8, 8), critic_hidden=(8,), log_std_init=-1.0)
    rms = RunningMeanStd((obs_dim,))
    rms.update(np.random.default_rng(0).normal(2.0, 3.0, size=(100, obs_dim)))
    low, high = (-1.0, 1.0) if symmetric else (0.0, 1.0)
    return {
        "algo": "ppo",
        "architecture": {
            "obs_dim": obs_dim,
            "act_dim": act_dim,
            "actor_hidden": [8, 8],
            "critic_hidden": [8],
            "activation": "tanh",
            "log_std_init": -1.0,
        },
        "state_dict": agent.state_dict(),
        "obs_rms": rms.to_dict(),
        "env": {
            "env_id": "artisynth_rl/Point2Point-v0",
            "model": "point2point",
            "config": {"max_steps": 50, "observation": "paper", "action": "muscles"},
            "observation": "paper",
            "action": "muscles",
            "symmetric_actions": symmetric,
            "action_low": [low] * act_dim,
            "action_high": [high] * act_dim,
            "excitation_low": [0.0] * act_dim,
            "excitation_high": [1.0] * act_dim,
        },
        "model": {"name": "point2point", "sha256": "0" * 64},
        "command": "artisynth-rl train --env Point2Point-v0",
        "args": {"seed": 1},
        "stats": {"global_step": 10},
    }


def test_round_trip(tmp_path: Path) -> None:
    data = policy_data(symmetric=False)
    path = save_policy_file(tmp_path / "sub" / "policy.pt", data)
    assert path.exists() and not path.with_name("policy.pt.tmp").exists()
    loaded = load_policy_file(path)
    assert loaded["format"] == FORMAT and loaded["version"] == VERSION
    for key in ("algo", "architecture", "env", "model", "command", "args", "stats", "obs_rms"):
        assert loaded[key] == data[key], key
    for k, v in data["state_dict"].items():
        assert torch.equal(loaded["state_dict"][k], v)
    # Weights only: the file is a plain dict torch can read without unpickling code.
    raw = torch.load(path, weights_only=True)
    assert raw["format"] == FORMAT
    policy = Policy.load(path)
    assert policy.model_name == "point2point" and policy.observation_mode == "paper"
    assert policy.env_kwargs(max_steps=100)["config"]["max_steps"] == 100
    assert "Point2Point" in policy.env_id and policy.command.startswith("artisynth-rl train")


def test_act_is_deterministic_and_matches_the_network(tmp_path: Path) -> None:
    data = policy_data(symmetric=False)
    policy = Policy.load(save_policy_file(tmp_path / "p.pt", data))
    obs = np.random.default_rng(1).normal(2.0, 3.0, size=(7, 6)).astype(np.float32)
    a1 = policy.act(obs)
    a2 = Policy.load(tmp_path / "p.pt").act(obs)
    assert a1.dtype == np.float32 and a1.shape == (7, 6)
    assert np.array_equal(a1, a2)
    assert np.allclose(policy.act(obs[3]), a1[3], atol=1e-6)  # one observation (BLAS may round differently)
    # By hand: normalize with the saved statistics, the actor's mean, clip to [0, 1].
    rms = RunningMeanStd.from_dict(data["obs_rms"])
    z = np.clip((obs - rms.mean) / np.sqrt(rms.var + 1e-8), -10, 10).astype(np.float32)
    agent = Agent(6, 6, (8, 8), (8,))
    agent.load_state_dict(data["state_dict"])
    with torch.no_grad():
        want = np.clip(agent.actor_mean(torch.as_tensor(z)).numpy(), 0.0, 1.0)
    assert np.allclose(a1, want, atol=1e-6)
    # Stochastic actions: seeded, reproducible, inside the excitation box.
    policy.seed(5)
    s1 = policy.act(obs, deterministic=False)
    policy.seed(5)
    s2 = policy.act(obs, deterministic=False)
    assert np.array_equal(s1, s2) and not np.array_equal(s1, a1)
    assert s1.min() >= 0.0 and s1.max() <= 1.0


def test_symmetric_policy_returns_excitations(tmp_path: Path) -> None:
    data = policy_data(symmetric=True)
    policy = Policy.load(save_policy_file(tmp_path / "p.pt", data))
    obs = np.random.default_rng(2).normal(0.0, 30.0, size=(50, 6)).astype(np.float32)
    a = policy.act(obs, deterministic=False)
    assert a.min() >= 0.0 and a.max() <= 1.0
    agent = Agent(6, 6, (8, 8), (8,))
    agent.load_state_dict(data["state_dict"])
    with torch.no_grad():
        raw = np.clip(agent.actor_mean(torch.as_tensor(policy.normalize(obs))).numpy(), -1, 1)
    assert np.allclose(policy.act(obs), (raw + 1) / 2, atol=1e-6)


def test_bad_files(tmp_path: Path) -> None:
    torch.save({"format": "something-else"}, tmp_path / "x.pt")
    with pytest.raises(PolicyFormatError):
        load_policy_file(tmp_path / "x.pt")
    torch.save({"format": FORMAT, "version": 99}, tmp_path / "y.pt")
    with pytest.raises(PolicyFormatError, match="version 99"):
        load_policy_file(tmp_path / "y.pt")
    with pytest.raises(ValueError, match="state_dict"):
        save_policy_file(tmp_path / "z.pt", {"algo": "ppo", "architecture": {}, "env": {}, "model": {}})


def test_running_mean_std_matches_numpy() -> None:
    x = np.random.default_rng(4).normal(1.0, 2.0, size=(1000, 3))
    rms = RunningMeanStd((3,), epsilon=1e-12)
    for chunk in np.array_split(x, 7):
        rms.update(chunk)
    assert np.allclose(rms.mean, x.mean(0)) and np.allclose(rms.var, x.var(0))
    back = RunningMeanStd.from_dict(json.loads(json.dumps(rms.to_dict())))
    assert np.array_equal(back.normalize(x), rms.normalize(x))


def test_rng_state_round_trip(tmp_path: Path) -> None:
    """Checkpoints keep the random states (weights-only loadable) so a resumed run goes on."""
    np.random.seed(1)
    torch.manual_seed(1)
    state = _rng_state()
    torch.save({"rng": state}, tmp_path / "s.pt")
    want = (np.random.rand(3), torch.rand(3))
    _set_rng_state(torch.load(tmp_path / "s.pt", weights_only=True)["rng"])
    got = (np.random.rand(3), torch.rand(3))
    assert np.array_equal(want[0], got[0]) and torch.equal(want[1], got[1])


def test_model_hash_and_metadata(server_url: str) -> None:
    """The hash is SHA-256 of the canonical JSON of GET /models/{name}; the metadata comes from the env."""
    detail, sha = fetch_model(server_url, "point2point")
    assert (
        sha
        == hashlib.sha256(
            json.dumps(detail, sort_keys=True, separators=(",", ":"), ensure_ascii=False).encode()
        ).hexdigest()
    )
    assert sha == model_sha256(json.loads(canonical_json(detail))) and len(sha) == 64
    assert fetch_model(server_url, "point2point")[1] == sha
    assert fetch_model(server_url, "lumbar-spine")[1] != sha
    env = ArtiSynthVectorEnv(2, server_url, "point2point", {"max_steps": 7}, seed=0)
    try:
        meta = policy_metadata(Args(env_id="Point2Point-v0"), env, [server_url], "ppo")
    finally:
        env.close()
    assert meta["model"] == {"name": "point2point", "sha256": sha}
    assert meta["env"]["config"]["max_steps"] == 7 and meta["env"]["observation"] == "paper"
    assert meta["architecture"]["obs_dim"] == 6 and meta["architecture"]["act_dim"] == 6
    assert meta["env"]["action_low"] == [0.0] * 6


COMMITTED = sorted((Path(__file__).resolve().parents[2] / "docs" / "results" / "policies").glob("*.pt"))


@pytest.mark.parametrize("path", COMMITTED, ids=[p.stem for p in COMMITTED])
def test_committed_policies_load_and_act(path: Path) -> None:
    """The policies docs/results.md evaluates stay readable by this version, act inside their
    action box, and name the task they were trained on."""
    policy = Policy.load(path)
    data = load_policy_file(path)
    obs = np.zeros(int(data["architecture"]["obs_dim"]), dtype=np.float32)
    a = policy.act(obs)
    assert a.shape == (int(data["architecture"]["act_dim"]),)
    assert np.all(np.isfinite(a)) and a.min() >= 0.0 and a.max() <= 1.0
    assert data["env"]["env_id"].startswith("artisynth_rl/LumbarSpine-v")
    if path.stem == "ppo_best":  # issue 14's run: task v1 with the linear distance penalty
        assert data["env"]["env_id"] == "artisynth_rl/LumbarSpine-v1"
        assert data["env"]["config"]["tracking_penalty"] == "linear"
        assert data["env"]["config"]["action"] == "spans"
