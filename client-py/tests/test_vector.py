"""The vector env against N single envs, across autoresets; seeding; several servers."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import artisynth_rl
from artisynth_rl import (
    ArtiSynthVectorEnv,
    InvalidRequestError,
    Point2PointEnv,
    Point2PointVectorEnv,
    SpineVectorEnv,
    launch_server,
)

# Short episodes so that a few dozen steps cross several autoresets; success on so that some end
# terminated (a generous threshold), others truncated.
CFG: dict[str, Any] = {"max_steps": 4, "success_threshold_m": 0.05}


def random_actions(seed: int, shape: tuple[int, ...], low: float = 0.0, high: float = 1.0) -> np.ndarray:
    """Any float32 values: JSON single steps and binary batch steps must see the same bits."""
    return np.random.default_rng(seed).uniform(low, high, size=shape).astype(np.float32)


INFO_KEYS = ("distance", "phi_u", "phi_d", "phi_r", "bonus", "success", "step", "time", "clipped", "diverged")


def singles_reference(
    url: str, n: int, seed: int, actions: np.ndarray, config: dict[str, Any], model: str = "point2point"
) -> list[dict[str, Any]]:
    """What N single envs give, stepped as a same-step-autoreset vector env would step them."""
    envs = [artisynth_rl.ArtiSynthBase(url, model, config) for _ in range(n)]
    obs = np.stack([e.reset(seed=seed + i)[0] for i, e in enumerate(envs)])
    out = [{"obs": obs}]
    for a in actions:
        rec: dict[str, Any] = {"obs": [], "rew": [], "term": [], "trunc": [], "info": [], "final": {}}
        for i, e in enumerate(envs):
            o, r, term, trunc, info = e.step(a[i])
            if term or trunc:
                rec["final"][i] = (o, info)
                o, info = e.reset()
            for k, v in (("obs", o), ("rew", r), ("term", term), ("trunc", trunc), ("info", info)):
                rec[k].append(v)
        out.append(rec)
    for e in envs:
        e.close()
    return out


def check_against_singles(venv: ArtiSynthVectorEnv, ref: list[dict[str, Any]], seed: int, actions: np.ndarray) -> int:
    obs, _ = venv.reset(seed=seed)
    assert np.array_equal(obs, ref[0]["obs"])
    endings = 0
    for t, a in enumerate(actions):
        obs, rew, term, trunc, info = venv.step(a)
        want = ref[t + 1]
        assert obs.dtype == np.float32 and obs.shape == (venv.num_envs, venv.single_observation_space.shape[0])
        assert np.array_equal(obs, np.stack(want["obs"])), f"step {t}"
        assert rew.tolist() == want["rew"]
        # Info columns in the types of the single env's JSON infos.
        assert info["success"].dtype == np.bool_ and info["diverged"].dtype == np.bool_
        assert info["step"].dtype == np.int64 and info["clipped"].dtype == np.int64
        assert info["distance"].dtype == np.float64 and info["phi_u"].dtype == np.float64
        assert term.tolist() == want["term"] and trunc.tolist() == want["trunc"]
        ended = sorted(want["final"])
        if ended:
            endings += len(ended)
            assert np.flatnonzero(info["_final_obs"]).tolist() == ended
            assert np.flatnonzero(info["_final_info"]).tolist() == ended
            for i in ended:
                final_obs, final_info = want["final"][i]
                assert np.array_equal(info["final_obs"][i], final_obs)
                for key in INFO_KEYS:
                    assert info["final_info"][key][i] == final_info[key], key
        else:
            assert "final_obs" not in info
        for i in range(venv.num_envs):
            if i in want["final"]:  # it shows its reset: the new episode's distance, no step keys
                assert info["_distance"][i] and not info["_phi_u"][i] and not info["_step"][i]
                assert info["distance"][i] == want["info"][i]["distance"]
                continue
            for key in INFO_KEYS:
                assert info[key][i] == want["info"][i][key], (t, i, key)
                assert info["_" + key][i]
    return endings


def test_vector_equals_single_envs_across_autoresets(server_url: str) -> None:
    n, seed, steps = 5, 11, 14
    actions = random_actions(2, (steps, n, 6))
    ref = singles_reference(server_url, n, seed, actions, CFG)
    venv = Point2PointVectorEnv(n, server_url, config=CFG)
    assert venv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    endings = check_against_singles(venv, ref, seed, actions)
    assert endings >= n * 2  # crossed several autoresets
    # Again after a reseed: the same numbers.
    assert check_against_singles(venv, ref, seed, actions) == endings
    venv.close()


def test_vector_over_several_servers_equals_one(server_url: str) -> None:
    n, seed, steps = 5, 3, 9
    actions = random_actions(4, (steps, n, 6))
    ref = singles_reference(server_url, n, seed, actions, CFG)
    with launch_server() as second:
        venv = Point2PointVectorEnv(n, [server_url, second.url], config=CFG)
        assert venv.base_urls == [server_url, second.url]
        assert check_against_singles(venv, ref, seed, actions) > 0
        venv.close()
    # More URLs than environments: the extra servers get none.
    venv = Point2PointVectorEnv(2, [server_url, server_url, server_url], config=CFG)
    assert len(venv.base_urls) == 2
    venv.reset(seed=0)
    venv.step(np.zeros((2, 6), np.float32))
    venv.close()


def test_several_connections_to_one_server_equal_one(server_url: str) -> None:
    n, seed, steps = 5, 3, 9
    actions = random_actions(5, (steps, n, 6))
    ref = singles_reference(server_url, n, seed, actions, CFG)
    venv = Point2PointVectorEnv(n, server_url, config=CFG, connections_per_server=2)
    assert venv.base_urls == [server_url, server_url]
    assert [e for _, e in venv.env_locations] == venv.env_ids
    assert check_against_singles(venv, ref, seed, actions) > 0
    venv.close()
    with pytest.raises(ValueError, match="connections_per_server"):
        Point2PointVectorEnv(n, server_url, connections_per_server=0)
    default = Point2PointVectorEnv(64, server_url)
    assert default.base_urls == [server_url]  # one connection a server unless asked
    default.close()


def test_creation_seed_is_seed_plus_i(server_url: str) -> None:
    venv = Point2PointVectorEnv(3, server_url, seed=40)
    obs, _ = venv.reset()  # no reset seed: each env goes on from its creation seed
    singles = [Point2PointEnv(server_url, seed=40 + i) for i in range(3)]
    want = np.stack([e.reset()[0] for e in singles])
    assert np.array_equal(obs, want)
    for e in singles:
        e.close()
    venv.close()


def test_reset_infos_seed_lists_and_mask(server_url: str) -> None:
    venv = Point2PointVectorEnv(3, server_url)
    obs, info = venv.reset(seed=[5, None, 7])
    assert info["_seed"].tolist() == [True, False, True]
    assert info["seed"][0] == 5 and info["seed"][2] == 7
    assert info["distance_m"].shape == (3,) and info["_distance_m"].all()
    assert info["target"]["position"][0].shape == (3,)
    single = Point2PointEnv(server_url)
    assert np.array_equal(obs[2], single.reset(seed=7)[0])
    mask = np.array([False, True, False])
    obs2, info2 = venv.reset(seed=[None, 7, None], options={"reset_mask": mask})
    assert np.array_equal(obs2[[0, 2]], obs[[0, 2]])
    assert np.array_equal(obs2[1], obs[2])
    assert info2["_distance"].tolist() == [False, True, False]
    # A reset option (a fixed target) goes to every environment reset.
    target = [float(x) for x in info["target"]["position"][0]]
    _, info3 = venv.reset(options={"target": {"position": target}})
    assert all(np.allclose(p, target) for p in info3["target"]["position"])
    with pytest.raises(ValueError):
        venv.reset(seed=[1, 2])
    single.close()
    venv.close()


def test_step_infos_have_the_single_env_keys(server_url: str) -> None:
    venv = Point2PointVectorEnv(2, server_url)
    venv.reset(seed=0)
    _, rew, term, trunc, info = venv.step(np.full((2, 6), 0.5, np.float32))
    assert rew.dtype == np.float64 and term.dtype == np.bool_ and trunc.dtype == np.bool_
    assert info["distance_m"].tolist() == info["distance"].tolist()
    assert info["step"].dtype == np.int64 and info["success"].dtype == np.bool_
    assert info["step"].tolist() == [1, 1]
    venv.close()


def test_step_returns_arrays_of_its_own(server_url: str) -> None:
    """``step`` hands out writable arrays; a batch's observations are read-only views."""
    venv = Point2PointVectorEnv(2, server_url)
    venv.reset(seed=0)
    obs, rew, _, _, info = venv.step(np.full((2, 6), 0.5, np.float32))
    assert obs.flags.writeable and rew.flags.writeable and info["distance"].flags.writeable
    venv.step_async(np.full((2, 6), 0.5, np.float32))
    b = venv.step_wait_batch()
    assert not b.observations.flags.writeable and b.rewards.flags.writeable
    assert b.final.size == 0  # two steps into 30-step episodes
    assert b.step_infos["distance"] is b.infos["distance"]
    venv.close()


def test_wrong_action_shape(server_url: str) -> None:
    venv = Point2PointVectorEnv(2, server_url)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match=r"\(2, 6\)"):
        venv.step(np.zeros((2, 5), np.float32))
    with pytest.raises(ValueError):
        venv.step(np.zeros((3, 6), np.float32))
    bad = np.zeros((2, 6), np.float32)
    bad[1, 4] = np.inf
    with pytest.raises(InvalidRequestError) as e:  # the server's check, through the binary batch
        venv.step(bad)
    assert e.value.status == 422 and "finite" in e.value.detail
    venv.step(np.zeros((2, 6), np.float32))  # still usable
    venv.close()


def test_make_vec_entry_point_and_symmetric(server_url: str) -> None:
    venv = gym.make_vec(
        "artisynth_rl/Point2Point-v0",
        num_envs=3,
        vectorization_mode="vector_entry_point",
        base_url=server_url,
        symmetric_actions=True,
        config=CFG,
    )
    assert isinstance(venv, Point2PointVectorEnv)
    assert venv.num_envs == 3
    assert venv.single_action_space.low.min() == -1.0
    assert venv.action_space.shape == (3, 6)
    actions = random_actions(5, (6, 3, 6), -1.0, 1.0)
    ref = singles_reference(server_url, 3, 2, (actions + 1) * np.float32(0.5), CFG)
    check_against_singles(venv, ref, 2, actions)
    venv.close()
    spine = gym.make_vec(
        "artisynth_rl/LumbarSpine-v1", num_envs=2, vectorization_mode="vector_entry_point", base_url=server_url
    )
    assert isinstance(spine, SpineVectorEnv)
    assert spine.single_observation_space.shape == (40,) and spine.single_action_space.shape == (210,)
    spine.close()


def test_shape_rewards_hook(server_url: str) -> None:
    class Terms(Point2PointVectorEnv):
        def shape_rewards(self, rewards: np.ndarray, infos: dict[str, np.ndarray]) -> np.ndarray:
            w = self.config["weights"]
            return np.asarray(
                infos["bonus"]
                - w["w_u"] * infos["phi_u"]
                - w["w_d"] * infos["phi_d"]
                - w["w_r"] * infos["phi_r"]
                + 100.0
            )

    plain, shaped = Point2PointVectorEnv(2, server_url, config=CFG), Terms(2, server_url, config=CFG)
    plain.reset(seed=1)
    shaped.reset(seed=1)
    for _ in range(6):  # across an autoreset: the terms are those of the ended episode's last step
        a = np.full((2, 6), 0.2, np.float32)
        _, r, *_ = plain.step(a)
        _, r2, *_ = shaped.step(a)
        assert np.allclose(r2, r + 100.0, atol=1e-9)
    plain.close()
    shaped.close()


def test_close_deletes_server_envs(server_url: str) -> None:
    venv = Point2PointVectorEnv(3, server_url)
    ids = list(venv.env_ids)
    venv.close()
    probe = Point2PointEnv(server_url)
    listed = {e["id"] for e in probe.client.call("GET", "/envs")["envs"]}
    assert not set(ids) & listed
    probe.close()
    with pytest.raises(RuntimeError):
        venv.step(np.zeros((3, 6), np.float32))
