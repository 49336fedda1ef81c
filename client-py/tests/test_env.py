"""Single environments against the real server: Gymnasium and SB3 checkers, seeding, errors."""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import artisynth_rl
from artisynth_rl import (
    ArtiSynthBase,
    InvalidRequestError,
    NotFoundError,
    Point2PointEnv,
    ServerUnavailableError,
    SpineEnv,
    SymmetricActions,
    launch_server,
    reward_from_terms,
)
from artisynth_rl.server import free_port

P2P_ID = "artisynth_rl/Point2Point-v0"
SPINE_ID = "artisynth_rl/LumbarSpine-v1"


def rollout(env: gym.Env[Any, Any], seed: int, actions: np.ndarray) -> list[tuple[Any, ...]]:
    """(obs, reward, terminated, truncated, info) of an episode with fixed actions, resets included."""
    obs, info = env.reset(seed=seed)
    out: list[tuple[Any, ...]] = [(obs, 0.0, False, False, info)]
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, term, trunc, info))
        if term or trunc:
            obs, info = env.reset()
            out.append((obs, 0.0, False, False, info))
    return out


def assert_same(a: list[tuple[Any, ...]], b: list[tuple[Any, ...]]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x[0], y[0])
        assert x[1:4] == y[1:4]
        assert x[4] == y[4]


# -- checkers ---------------------------------------------------------------------------------


def test_gymnasium_check_env_point2point(server_url: str) -> None:
    env = Point2PointEnv(server_url)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any checker warning fails the test
        gym_check_env(env, skip_render_check=True)
    env.close()


def test_gymnasium_check_env_spine(server_url: str) -> None:
    env = SpineEnv(server_url)
    assert env.observation_space.shape == (40,)
    assert env.action_space.shape == (210,)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("model", [artisynth_rl.POINT2POINT, artisynth_rl.SPINE])
@pytest.mark.parametrize("symmetric", [False, True])
def test_sb3_check_env(server_url: str, model: str, symmetric: bool) -> None:
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = ArtiSynthBase(server_url, model, symmetric_actions=symmetric)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env, warn=True)
    messages = [str(w.message) for w in caught if issubclass(w.category, UserWarning)]
    if symmetric:
        assert messages == []  # nothing to recommend with a [-1, 1] action Box
    else:
        assert all("symmetric and normalized Box action space" in m for m in messages), messages
    env.close()


def test_sb3_check_env_on_the_wrapper(server_url: str) -> None:
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = SymmetricActions(Point2PointEnv(server_url))
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        sb3_check_env(env, warn=True)
    env.close()


# -- API contract -----------------------------------------------------------------------------


def test_gymnasium_make_and_types(server_url: str) -> None:
    env = gym.make(P2P_ID, base_url=server_url, config={"max_steps": 3})
    assert isinstance(env.unwrapped, Point2PointEnv)
    assert env.unwrapped.config["max_steps"] == 3
    obs, info = env.reset(seed=1)
    assert obs.dtype == np.float32 and obs in env.observation_space
    assert {"distance", "distance_m", "target"} <= set(info)
    for step in range(1, 4):
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert obs.dtype == np.float32 and obs in env.observation_space
        assert type(r) is float and type(term) is bool and type(trunc) is bool
        assert info["step"] == step
        for key in ("distance", "distance_m", "phi_u", "phi_d", "phi_r", "bonus", "success", "time"):
            assert key in info
    assert trunc or term  # max_steps = 3
    env.close()


def test_gymnasium_make_spine(server_url: str) -> None:
    env = gym.make(SPINE_ID, base_url=server_url, symmetric_actions=True)
    assert isinstance(env.unwrapped, SpineEnv)
    obs, info = env.reset(seed=0)
    assert obs.shape == (40,) and obs in env.observation_space
    assert "distance_deg" in info and set(info["target"]) >= {"flexion_deg"}
    obs, r, *_, info = env.step(env.action_space.sample())
    assert obs in env.observation_space and type(r) is float and "distance_deg" in info
    env.close()


def test_task_v0_keeps_its_meaning(server_url: str) -> None:
    """LumbarSpine-v0 runs the earlier task on a v1 server: its keys are filled in, never reinterpreted."""
    v1 = gym.make(SPINE_ID, base_url=server_url)
    v0 = gym.make("artisynth_rl/LumbarSpine-v0", base_url=server_url, config={"force_scale": 2.0})
    c0, c1 = v0.unwrapped.config, v1.unwrapped.config  # type: ignore[attr-defined]
    assert c1["strength"] == "paper" and c1["target_sampling"] == "holdable" and c1["tracking_scale"] == "degrees"
    assert c0["strength"] == "myotorso" and c0["force_scale"] == 2.0
    assert c0["target_range"]["flexion_deg"] == [-30.0, 30.0] and c0["target_sampling"] == "uniform"
    assert c0["tracking_scale"] == "literal" and c0["delta_t"] == 1.0
    # A stored v0 configuration keeps its explicit keys over the v0 defaults.
    assert artisynth_rl.task_config("artisynth_rl/LumbarSpine-v0", {"delta_t": 0.5})["delta_t"] == 0.5
    assert artisynth_rl.task_config("artisynth_rl/LumbarSpine-v1", {"delta_t": 0.5}) == {"delta_t": 0.5}
    v0.close()
    v1.close()


def test_spaces_come_from_the_server(server_url: str) -> None:
    env = Point2PointEnv(server_url)
    spaces = env.client.call("GET", f"/envs/{env.env_id}/spaces")
    assert env.observation_space.shape == tuple(spaces["observation_space"]["shape"]) == (6,)
    assert env.action_space.shape == (6,)
    assert np.array_equal(env.action_space.low, np.zeros(6, np.float32))
    assert np.array_equal(env.action_space.high, np.ones(6, np.float32))
    assert len(env.action_names) == 6
    env.close()


def test_same_seed_same_episode(server_url: str) -> None:
    rng = np.random.default_rng(0)
    actions = rng.random((12, 6), dtype=np.float32)
    cfg = {"max_steps": 5}
    a, b = Point2PointEnv(server_url, cfg), Point2PointEnv(server_url, cfg, seed=999)
    ra, rb = rollout(a, 7, actions), rollout(b, 7, actions)
    assert_same(ra, rb)
    assert_same(ra, rollout(a, 7, actions))  # the same env again
    other = rollout(a, 8, actions)
    assert not np.array_equal(other[0][0], ra[0][0])
    a.close()
    b.close()


def test_reward_is_the_paper_formula_and_can_be_overridden(server_url: str) -> None:
    class Doubled(Point2PointEnv):
        def shape_reward(self, reward: float, info: dict[str, Any]) -> float:
            return 2.0 * reward_from_terms(info, self.config["weights"])

    plain, doubled = Point2PointEnv(server_url), Doubled(server_url)
    plain.reset(seed=3)
    doubled.reset(seed=3)
    a = np.full(6, 0.3, np.float32)
    for _ in range(4):
        _, r, *_, info = plain.step(a)
        _, r2, *_ = doubled.step(a)
        assert r == pytest.approx(reward_from_terms(info, plain.config["weights"]), abs=1e-12)
        assert r2 == pytest.approx(2.0 * r, abs=1e-12)
    plain.close()
    doubled.close()


def test_symmetric_option_equals_wrapper_and_maps_to_excitations(server_url: str) -> None:
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1, 1, (8, 6)).astype(np.float32)
    opt = Point2PointEnv(server_url, symmetric_actions=True)
    wrapped = SymmetricActions(Point2PointEnv(server_url))
    plain = Point2PointEnv(server_url)
    assert opt.action_space == wrapped.action_space
    assert float(opt.action_space.low[0]) == -1.0 and float(opt.action_space.high[0]) == 1.0
    assert_same(rollout(opt, 5, actions), rollout(wrapped, 5, actions))
    assert_same(rollout(opt, 5, actions), rollout(plain, 5, (actions + 1) * np.float32(0.5)))
    for e in (opt, wrapped, plain):
        e.close()


def test_json_actions_reach_the_server_exactly(server_url: str) -> None:
    """A float32 action sent as JSON arrives as exactly that value (as it does in a binary batch).

    Guards the server's correctly rounded JSON float parsing (serde_json's ``float_roundtrip``):
    without it about 1 value in 10 with 16-17 significant digits arrived 1 ulp off, and JSON
    single envs and binary vector envs drifted apart.
    """
    env = Point2PointEnv(server_url)
    env.reset(seed=0)
    rng = np.random.default_rng(2)
    for _ in range(50):
        a = rng.random(6, dtype=np.float32)
        env.step(a)
        got = [m["excitation"] for m in env.get_state()["muscles"]]
        assert got == a.astype(np.float64).tolist()
    env.close()


def test_out_of_range_actions_are_clipped_and_counted(server_url: str) -> None:
    env = Point2PointEnv(server_url)
    env.reset(seed=0)
    *_, info = env.step(np.array([2.0, -1.0, 0.5, 0.5, 0.5, 1.0], np.float32))
    assert info["clipped"] == 2
    env.close()


def test_reset_options_target(server_url: str) -> None:
    env = Point2PointEnv(server_url)
    _, info = env.reset(seed=0)
    target = [float(x) + 0.01 for x in info["target"]["position"]]
    _, info = env.reset(options={"target": {"position": target}})
    assert info["target"]["position"] == pytest.approx(target)
    env.close()


def test_state_snapshot(server_url: str) -> None:
    env = Point2PointEnv(server_url)
    env.reset(seed=0)
    env.step(np.full(6, 0.5, np.float32))
    state = env.get_state()
    assert state["step"] == 1 and state["model"] == "point2point"
    assert any(b["name"] == "point" for b in state["bodies"])
    env.close()


def test_hold_says_which_targets_the_muscles_can_hold(server_url: str) -> None:
    env = SpineEnv(server_url)  # the paper's strength (task v1's default)
    flex = {"lateral_bending_deg": 0.0, "axial_rotation_deg": 0.0}
    env.reset(seed=0, options={"target": {"flexion_deg": 15.0, **flex}})
    h = env.hold()
    assert h["holdable"] is True and h["residual_nm"] <= h["tolerance_nm"] and h["worst_joint"] is None
    assert len(h["activation"]) == 210 and all(0.0 <= a <= 1.0 for a in h["activation"])
    env.reset(seed=0, options={"target": {"flexion_deg": -28.0, **flex}})
    h = env.hold()
    assert h["holdable"] is False and h["residual_nm"] > 1.0 and h["worst_joint"]
    env.close()
    p2p = Point2PointEnv(server_url)
    with pytest.raises(InvalidRequestError) as e:
        p2p.hold()
    assert e.value.status == 422 and e.value.field == "model"
    p2p.close()


def test_close_deletes_the_server_env(server_url: str) -> None:
    env = Point2PointEnv(server_url)
    env_id = env.env_id
    probe = Point2PointEnv(server_url)
    assert probe.client.call("GET", f"/envs/{env_id}")["id"] == env_id
    env.close()
    env.close()  # twice is fine
    with pytest.raises(NotFoundError) as e:
        probe.client.call("GET", f"/envs/{env_id}")
    assert e.value.status == 404 and e.value.detail
    with pytest.raises(RuntimeError, match="closed"):
        env.step(np.zeros(6, np.float32))
    probe.close()


# -- errors -----------------------------------------------------------------------------------


def test_wrong_action_shape_is_a_clear_value_error(server_url: str) -> None:
    env = Point2PointEnv(server_url)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(5,\).*\(6,\)"):
        env.step(np.zeros(5, np.float32))
    # The server's own check, bypassing the client's: 422 with the problem detail.
    with pytest.raises(InvalidRequestError) as e:
        env.client.call("POST", f"/envs/{env.env_id}/step", {"action": [0.0] * 5})
    err = e.value
    assert err.status == 422 and err.field is not None and "action" in err.field
    assert "6" in err.detail and "5" in err.detail
    assert isinstance(err, ValueError)
    env.close()


def test_non_finite_action_is_rejected(server_url: str) -> None:
    env = Point2PointEnv(server_url)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action\[1\] = nan is not a finite number"):
        env.step(np.array([0.0, np.nan, 0, 0, 0, 0], np.float32))
    env.close()


def test_bad_model_and_config(server_url: str) -> None:
    with pytest.raises(NotFoundError) as e:
        ArtiSynthBase(server_url, "no-such-model")
    assert "no-such-model" in e.value.detail
    with pytest.raises(InvalidRequestError) as e2:
        Point2PointEnv(server_url, {"max_steps": 0})
    assert e2.value.field is not None and "max_steps" in e2.value.field
    with pytest.raises(InvalidRequestError) as e3:
        Point2PointEnv(server_url, {"no_such_key": 1})
    assert "no_such_key" in str(e3.value)


def test_no_server_at_the_url() -> None:
    with pytest.raises(ServerUnavailableError, match="unreachable"):
        Point2PointEnv(f"http://127.0.0.1:{free_port()}")


def test_dead_server_gives_a_clear_exception() -> None:
    with launch_server() as server:
        env = Point2PointEnv(server.url)
        env.reset(seed=0)
        env.step(np.zeros(6, np.float32))
        server.stop()
        with pytest.raises(ServerUnavailableError) as e:
            env.step(np.zeros(6, np.float32))
        assert server.url in str(e.value)
        env.close()  # closing against a dead server does not raise


def test_token_and_env_limit() -> None:
    """A server with --token and --max-envs: 401 without the token, 429 past the limit."""
    from artisynth_rl import TooManyEnvsError, UnauthorizedError

    with launch_server(args=["--token", "s3cret", "--max-envs", "2"]) as server:
        with pytest.raises(UnauthorizedError) as e:
            Point2PointEnv(server.url)
        assert e.value.status == 401
        with pytest.raises(UnauthorizedError):
            Point2PointEnv(server.url, token="wrong")
        envs = [Point2PointEnv(server.url, token="s3cret") for _ in range(2)]
        with pytest.raises(TooManyEnvsError) as e2:
            Point2PointEnv(server.url, token="s3cret")
        assert e2.value.status == 429
        envs[0].close()  # one slot free: the vector env creates one env, then gets 429
        with pytest.raises(TooManyEnvsError):
            artisynth_rl.ArtiSynthVectorEnv(2, server.url, "point2point", token="s3cret")
        envs[1].close()  # it deleted the one it had created, so two fit now
        venv = artisynth_rl.ArtiSynthVectorEnv(2, server.url, "point2point", token="s3cret")
        venv.reset(seed=0)
        venv.step(np.zeros((2, 6), np.float32))
        venv.close()
