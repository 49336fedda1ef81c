"""The evaluation metrics (error_c, error_s, error_t, error_e) on small trajectories with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from artisynth_rl.evaluate import (
    Stat,
    breakdown,
    error_c,
    error_e,
    error_s,
    error_t,
    holdable_summary,
    markdown_table,
    spread_index,
    summarize,
)


def close(s: Stat, mean: float, std: float) -> None:
    assert s.mean == pytest.approx(mean, abs=1e-12), s
    assert s.std == pytest.approx(std, abs=1e-12), s


def test_constant_distances_have_no_jitter() -> None:
    d = [[2.0, 2.0, 2.0], [4.0, 4.0, 4.0]]
    close(error_c(d), 3.0, 1.0)  # six samples: three 2s and three 4s
    close(error_s(d), 0.0, 0.0)


def test_linear_ramp() -> None:
    # 0, 1, 2, 3: mean 1.5, population std sqrt(1.25); ten times that in the second trial.
    ramp = np.arange(4.0)
    d = np.stack([ramp, 10 * ramp])
    s1, s2 = math.sqrt(1.25), 10 * math.sqrt(1.25)
    close(error_s(d), (s1 + s2) / 2, (s2 - s1) / 2)
    all_samples = np.concatenate([ramp, 10 * ramp])
    close(error_c(d), float(all_samples.mean()), float(all_samples.std()))
    assert error_c(d).mean == pytest.approx(8.25)


def test_ragged_trials_weigh_samples_in_error_c_and_trials_in_error_s() -> None:
    d = [[1.0], [3.0, 3.0, 3.0]]
    close(error_c(d), 2.5, math.sqrt(0.75))  # samples 1, 3, 3, 3
    close(error_s(d), 0.0, 0.0)  # each trial is constant


def test_error_t_counts_steps_within_a_trial_only() -> None:
    u = np.array([0.6, 0.8, 0.0])  # a unit vector
    a = np.stack([t * u for t in range(4)])  # a_t = t u: every step has norm 1
    close(error_t([a]), 1.0, 0.0)
    close(error_e([a]), 1.5, math.sqrt(1.25))  # norms 0, 1, 2, 3
    # Two trials: the jump from the last sample of one to the first of the next is not a step.
    b = 5 * u + np.zeros((3, 3))  # constant: steps of norm 0
    close(error_t([a, b]), 0.6, math.sqrt(0.24))  # steps 1, 1, 1, 0, 0
    close(error_e([a, b]), 3.0, float(np.std([0, 1, 2, 3, 5, 5, 5])))


def test_alternating_excitations() -> None:
    e1 = np.array([1.0, 0.0])
    a = np.stack([np.zeros(2), e1, np.zeros(2), e1])
    close(error_t([a]), 1.0, 0.0)
    close(error_e([a]), 0.5, 0.5)
    # The first sample's jump from the reset is not counted: a constant action has error_t 0
    # (the paper's PPO row).
    c = np.full((5, 210), 0.5)
    close(error_t([c]), 0.0, 0.0)
    close(error_e([c]), math.sqrt(210 * 0.25), 0.0)


def test_a_3d_array_is_trials_by_samples_by_muscles() -> None:
    rng = np.random.default_rng(0)
    x = rng.random((3, 5, 4))
    steps = np.concatenate([np.linalg.norm(np.diff(x[i], axis=0), axis=1) for i in range(3)])
    close(error_t(x), float(steps.mean()), float(steps.std()))
    n = np.linalg.norm(x.reshape(-1, 4), axis=1)
    close(error_e(x), float(n.mean()), float(n.std()))


def test_empty_metrics_are_nan() -> None:
    s = error_t([np.zeros((1, 3))])  # one sample: no step
    assert math.isnan(s.mean) and math.isnan(s.std)


def test_summarize_and_breakdown() -> None:
    d = [[5.0, 1.0, 0.5], [9.0, 8.0, 7.0], [2.0, 0.2, 0.1]]
    a = [np.zeros((3, 2)), np.ones((3, 2)), np.zeros((3, 2))]
    s = summarize(d, a)
    assert s["trials"] == 3 and s["samples"] == 9
    assert s["final_distance"]["mean"] == pytest.approx((0.5 + 7.0 + 0.1) / 3)
    assert s["final_distance_median"] == pytest.approx(0.5)
    assert s["error_t"]["mean"] == 0.0
    assert s["error_e"]["mean"] == pytest.approx(math.sqrt(2) / 3)
    rows = breakdown([10.0, -20.0, 20.0], d, threshold_deg=1.0)
    by = {r["bin"]: r for r in rows}
    assert by["extension < -15"]["trials"] == 1
    assert by["extension < -15"]["error_c"] == pytest.approx(8.0)
    assert by["extension < -15"]["reached"] == 0.0
    assert by["extension -15..0"]["trials"] == 0 and math.isnan(by["extension -15..0"]["error_c"])
    assert by["flexion 0..15"]["reached"] == 1.0 and by["flexion > 15"]["final_distance"] == pytest.approx(0.1)
    with pytest.raises(ValueError):
        breakdown([1.0], d)


def test_spread_index_maps_groups_to_fascicles() -> None:
    muscles = [
        {"name": "RA_r", "group": "RA", "side": "right"},
        {"name": "MF_1_l", "group": "MF", "side": "left"},
        {"name": "MF_2_l", "group": "MF", "side": "left"},
    ]
    assert spread_index(["MF_l", "RA_r"], muscles).tolist() == [1, 0, 0]
    assert spread_index(["RA_r", "MF_1_l", "MF_2_l"], muscles).tolist() == [0, 1, 2]  # muscles mode
    with pytest.raises(ValueError, match="no action drives"):
        spread_index(["RA_r"], muscles)


def test_markdown_table_has_both_rows_and_the_paper() -> None:
    from artisynth_rl.evaluate import Controller, Evaluation, Trial

    ctrls = [Controller("policy", "PPO", "policy", {}), Controller("fdat", "FDAT", "fdat", {})]
    metrics = {}
    for name, t in (("policy", 50.0), ("fdat", 545.0)):
        m = summarize([[1.0, 2.0]], [np.zeros((2, 3))])
        m["time_us"] = t
        m["time_relative"] = t / 50.0
        m["breakdown"] = breakdown([5.0], [[1.0, 2.0]])
        metrics[name] = m
    trial = Trial(
        "policy",
        0,
        1,
        {"flexion_deg": 5.0},
        np.ones(2),
        np.zeros((2, 3)),
        np.zeros((2, 3)),
        np.zeros(2),
        np.zeros((2, 4)),
    )
    for m in metrics.values():
        m["holdable"] = holdable_summary([trial])
    ev = Evaluation(
        ctrls, {"policy": [trial], "fdat": [trial]}, metrics, {"trials": 1, "steps": 2, "seed": 1}, None, [], []
    )
    md = markdown_table(ev)
    assert "| this run | PPO | 2 ± 0 | 0 ± 0 | 2 / 0 | 1.5 ± 0.5 |" in md  # second half, worst trial, whole trial
    assert "| 50.0 us | 1.0 |" in md and "| 545.0 us | 10.9 |" in md
    assert "| paper | FDAT | 8.00e-04 |" in md and "| paper | RL (PPO) | 6.825 |" in md
    assert "flexion 0..15 deg" in md and "1 trials" in md
    assert "| PPO | 1 of 1 | 1 ± 0 |" in md


def test_holdable_summary_keeps_the_holdable_trials_and_their_second_halves() -> None:
    from artisynth_rl.evaluate import Trial

    def trial(distance: list[float], holdable: bool) -> Trial:
        n = len(distance)
        exc = np.zeros((n, 2))
        exc[:, 0] = np.arange(n)  # excitation 0, 1, 2, 3 on one muscle: steps of 1
        return Trial(
            "fdat",
            0,
            1,
            {"flexion_deg": 0.0},
            np.array(distance),
            exc,
            exc,
            np.zeros(n),
            np.zeros((0, 1)),
            holdable=holdable,
        )

    h = holdable_summary([trial([4.0, 2.0, 1.0, 0.5], True), trial([9.0, 9.0, 9.0, 9.0], False)])
    assert h["trials"] == 1 and h["of"] == 2
    assert h["all"]["error_c"]["mean"] == pytest.approx(1.875)
    assert h["steady"]["error_c"]["mean"] == pytest.approx(0.75)
    assert h["steady"]["error_t"]["mean"] == pytest.approx(1.0)  # one step within [2, 3]
    assert h["steady"]["error_e"]["mean"] == pytest.approx(2.5)
    assert h["final_distance_max"] == pytest.approx(0.5)
    assert holdable_summary([trial([1.0, 1.0], False)]) == {"trials": 0, "of": 1}


def test_fascicle_excitations_clip_and_spread_the_actions() -> None:
    from artisynth_rl.evaluate import fascicle_excitations

    action_of = [1, 0, 0, 2]  # fascicle j is driven by action action_of[j]
    a = np.array([[0.2, 1.5, -0.1], [0.4, 0.5, 0.6]])
    out = fascicle_excitations(a, action_of)
    assert out.tolist() == [[1.0, 0.2, 0.2, 0.0], [0.5, 0.4, 0.4, 0.6]]
    # error_e on the fascicles: the group value counts once per fascicle it drives.
    close(error_e([out[1:]]), math.sqrt(0.25 + 0.16 + 0.16 + 0.36), 0.0)
    assert fascicle_excitations(np.array([0.3, 0.7]), [0, 1]).tolist() == [0.3, 0.7]  # muscles mode


def test_one_set_of_fdat_settings() -> None:
    """evaluate --fdat and imitate's expert share one constant; the evaluate options default to it."""
    pytest.importorskip("torch")
    import argparse

    from artisynth_rl.evaluate import FDAT_RECOMMENDED, add_parser
    from artisynth_rl.imitate import FDAT_EXPERT, ImitateArgs

    assert FDAT_EXPERT is FDAT_RECOMMENDED["fdat"]
    assert ImitateArgs().force_scale == FDAT_RECOMMENDED["force_scale"] == 1.0  # task v1: the task's own strength
    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers(dest="command"))
    ns = parser.parse_args(["evaluate"])
    assert ns.force_scale == FDAT_RECOMMENDED["force_scale"]
    fd = FDAT_RECOMMENDED["fdat"]
    assert (ns.fdat_tau, ns.fdat_w_u, ns.fdat_w_d, ns.fdat_w_r) == (fd["tau"], fd["w_u"], fd["w_d"], fd["w_r"])
