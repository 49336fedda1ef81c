"""The two evaluators measure alike: the held-out one of training (``evaluate_policy``) and the
Table 1 one (``evaluate``) give the same distances, ``error_t`` and ``error_e`` on the same targets,
both over the fascicle excitations the server applied, spread by the server's ``action_of``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

from test_evaluate_cli import untrained_spine_policy

from artisynth_rl import SpineEnv
from artisynth_rl._http import HttpClient
from artisynth_rl.evaluate import Controller, evaluate, evaluate_policy, spread_index
from artisynth_rl.policy import Policy


def test_the_server_reports_the_fascicle_map_the_names_imply(server_url: str) -> None:
    with HttpClient(server_url) as client:
        muscles = client.call("GET", "/models/lumbar-spine")["muscles"]
    for mode in ("muscles", "groups"):
        env = SpineEnv(server_url, config={"action": mode})
        try:
            with HttpClient(server_url) as client:
                spaces = client.call("GET", f"/envs/{env.env_id}/spaces")
            assert spaces["action_of"] == env.action_of and spaces["action_names"] == env.action_names
            assert len(env.action_of) == len(muscles) == 210
            assert env.action_of == spread_index(env.action_names, muscles).tolist()
        finally:
            env.close()
    assert max(env.action_of) == 19  # groups: 20 actions


def test_held_out_metrics_are_on_the_applied_fascicle_excitations(server_url: str) -> None:
    """A groups policy alternating between two fixed actions: error_e and error_t are the norms of
    the spread 210-vectors, not of the 20 group values."""
    rng = np.random.default_rng(5)
    v, w = rng.uniform(0.1, 0.9, 20).astype(np.float32), rng.uniform(0.1, 0.9, 20).astype(np.float32)
    calls = [0]

    def act(obs: np.ndarray) -> np.ndarray:
        calls[0] += 1
        return np.tile(v if calls[0] % 2 else w, (obs.shape[0], 1))

    env = SpineEnv(server_url, config={"action": "groups"})
    of, config = np.asarray(env.action_of), dict(env.config)
    env.close()
    r = evaluate_policy(act, server_url, "lumbar-spine", config, episodes=2, seed=3, max_steps=4)
    spread_v, spread_w = v.astype(np.float64)[of], w.astype(np.float64)[of]
    assert r["error_e"] == pytest.approx((np.linalg.norm(spread_v) + np.linalg.norm(spread_w)) / 2, rel=1e-12)
    assert r["error_t"] == pytest.approx(np.linalg.norm(spread_v - spread_w), rel=1e-12)
    assert r["error_e"] > 2 * np.linalg.norm(v)  # about sqrt(210 / 20) times the group norm


@pytest.mark.parametrize("action", ["muscles", "groups"])
def test_both_evaluators_agree(server_url: str, tmp_path: Path, action: str) -> None:
    policy = Policy.load(untrained_spine_policy(server_url, tmp_path / "policy.pt", action=action))
    seed, steps, trials = 11, 4, 2
    kw = policy.env_kwargs(max_steps=steps, terminate_on_success=False)
    ev = evaluate(
        [Controller("policy", "untrained", "policy", kw["config"], kw["model"], policy)],
        [server_url],
        trials=trials,
        steps=steps,
        seed=seed,
        log=lambda _msg: None,
    )
    table = ev.metrics["policy"]
    held = evaluate_policy(
        lambda o: policy.act(o, deterministic=True),
        server_url,
        policy.model_name,
        policy.config,
        episodes=trials,
        seed=seed,
        max_steps=steps,
    )
    # The same numbers up to float32 rounding: the held-out runner acts on a batch of
    # observations, the Table 1 runner on one at a time (the untrained actions are ~1e-2, their
    # steps ~1e-5).
    assert held["distance_mean"] == pytest.approx(table["error_c"]["mean"], rel=1e-6)
    assert held["error_t"] == pytest.approx(table["error_t"]["mean"], rel=1e-4, abs=1e-8)
    assert held["error_e"] == pytest.approx(table["error_e"]["mean"], rel=1e-6)
    assert held["distance_final"] == pytest.approx([t.distance[-1] for t in ev.trials["policy"]], rel=1e-6)
