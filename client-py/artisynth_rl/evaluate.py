"""The evaluation of the paper's Table 1: a trained policy against FDAT on fixed target-reaching trials.

``artisynth-rl evaluate --policy runs/RUN/policy.pt --fdat`` runs ``--trials`` (60) seeded trials of
``--steps`` (100) samples each for every controller, on identical targets (trial i is reset with
seed ``--seed + i``; the reset infos are checked to agree), and writes to ``--out``:

- ``results.md``: the metrics table with the paper's Table 1 beside it, and the flexion/extension
  breakdown;
- ``metrics.json``: the same numbers, the settings, the machine;
- ``trials.json``: every trial, in the viewer's episode-file format (``server/viewer/replay.js``):
  ``{"format": "artisynth-rl-episode", "version": 1, "model", "timestep", "config", "controllers",
  "trials": [{"name", "controller", "trial", "seed", "target", "metrics", "series", "steps":
  [frame, ...]}]}``, where a frame is the server's state snapshot (``GET /envs/{id}/state``,
  numbers rounded as the server's event stream rounds them) plus ``episode``, ``info``,
  ``reward``, ``terminated``, ``truncated``, ``action`` (and ``fdat`` for FDAT). ``series`` holds
  the full-resolution per-sample data whatever ``--state-every`` thins the frames to;
- ``distance.png``, ``excitation_heatmap.png``, ``metrics.png``, ``flexion_extension.png``.

The file reads top to bottom: the metrics (pure numpy), then the trials, then the writers and
plots, then the command line.

Metrics (REFERENCE.md section 4), from the distance ``d`` of the server's ``info.distance_deg``
(the rotation angles of L1..L5 to their targets, stacked, in degrees) and the fascicle excitations
``a_t`` actually applied (210 values; a ``groups`` policy's 20 values spread to their fascicles):

- ``error_c``: the mean of ``d`` over every sample of every trial (and its standard deviation);
- ``error_s``: the standard deviation of ``d`` within each trial, averaged over the trials (the
  paper's "lack of jitter"; with the standard deviation of those per-trial values);
- ``error_t``: ``E||a_t - a_{t-1}||`` over consecutive samples of a trial (99 per trial of 100:
  the jump from the reset's zero excitation to the first action is not counted);
- ``error_e``: ``E||a_t||`` over every sample.

Standard deviations are population ones (``ddof=0``). Time per action: FDAT's ``solve_time_us``
as the server measures it (linearization and QP), against the policy's forward pass timed in
Python around :meth:`Policy.act` (one observation at a time, after a warm-up, over every
observation the policy saw in the trials); both are medians and exclude HTTP.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import queue
import shutil
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from contextlib import ExitStack, suppress
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from .envs import SpineEnv
    from .policy import Policy

__all__ = [
    "FDAT_DEFAULT",
    "FDAT_RECOMMENDED",
    "PAPER_TABLE1",
    "Controller",
    "Stat",
    "Trial",
    "add_parser",
    "breakdown",
    "error_c",
    "error_e",
    "error_s",
    "error_t",
    "evaluate",
    "markdown_table",
    "run_cli",
    "summarize",
]

Float = NDArray[np.float64]


# -- metrics ------------------------------------------------------------------------------------


class Stat(NamedTuple):
    """A metric: its mean and (population) standard deviation."""

    mean: float
    std: float


def _stat(values: Float) -> Stat:
    if values.size == 0:
        return Stat(math.nan, math.nan)
    return Stat(float(np.mean(values)), float(np.std(values)))


def _series(distances: Sequence[ArrayLike] | ArrayLike) -> list[Float]:
    """Per-trial 1-D distance arrays from a 2-D array ``(trials, T)`` or a ragged sequence."""
    return [np.asarray(d, dtype=np.float64).reshape(-1) for d in distances]  # type: ignore[union-attr]


def _excitations(excitations: Sequence[ArrayLike] | ArrayLike) -> list[Float]:
    """Per-trial 2-D excitation arrays ``(T, n)`` from a 3-D array or a ragged sequence."""
    out = []
    for a in excitations:  # type: ignore[union-attr]
        x = np.asarray(a, dtype=np.float64)
        out.append(x.reshape(x.shape[0], -1) if x.size else x.reshape(0, 0))
    return out


def error_c(distances: Sequence[ArrayLike] | ArrayLike) -> Stat:
    """Mean distance to the target over every sample of every trial (and its standard deviation)."""
    d = _series(distances)
    return _stat(np.concatenate(d) if d else np.zeros(0))


def error_s(distances: Sequence[ArrayLike] | ArrayLike) -> Stat:
    """Standard deviation of the distance within each trial, averaged over the trials (and its std)."""
    per_trial = np.array([float(np.std(d)) for d in _series(distances) if d.size])
    return _stat(per_trial)


def step_norms(excitation: ArrayLike) -> Float:
    """``||a_t - a_{t-1}||`` for consecutive samples of one trial (``T - 1`` values)."""
    a = _excitations([excitation])[0]
    if a.shape[0] < 2:
        return np.zeros(0)
    out: Float = np.linalg.norm(np.diff(a, axis=0), axis=1)
    return out


def norms(excitation: ArrayLike) -> Float:
    """``||a_t||`` for every sample of one trial."""
    a = _excitations([excitation])[0]
    if a.shape[0] == 0:
        return np.zeros(0)
    out: Float = np.linalg.norm(a, axis=1)
    return out


def error_t(excitations: Sequence[ArrayLike] | ArrayLike) -> Stat:
    """``E||a_t - a_{t-1}||`` over consecutive samples within each trial (and its std)."""
    parts = [step_norms(a) for a in _excitations(excitations)]
    return _stat(np.concatenate(parts) if parts else np.zeros(0))


def error_e(excitations: Sequence[ArrayLike] | ArrayLike) -> Stat:
    """``E||a_t||`` over every sample of every trial (and its std)."""
    parts = [norms(a) for a in _excitations(excitations)]
    return _stat(np.concatenate(parts) if parts else np.zeros(0))


def summarize(
    distances: Sequence[ArrayLike] | ArrayLike, excitations: Sequence[ArrayLike] | ArrayLike
) -> dict[str, Any]:
    """The four metrics as ``{name: {"mean", "std"}}``, error_c and error_s over the second half of
    each trial (``error_c_second_half``, ``error_s_second_half``), the final distance and sample counts."""
    d = _series(distances)
    finals = np.array([x[-1] for x in d if x.size])
    out: dict[str, Any] = {
        name: fn(arg)._asdict()
        for name, fn, arg in (
            ("error_c", error_c, d),
            ("error_s", error_s, d),
            ("error_t", error_t, excitations),
            ("error_e", error_e, excitations),
        )
    }
    # The paper's columns measure the tracking once the model is at the target: error_c and error_s
    # over the second half of each trial, beside the whole-trial figures above.
    half = [x[x.size // 2 :] for x in d]
    out["error_c_second_half"] = error_c(half)._asdict()
    out["error_s_second_half"] = error_s(half)._asdict()
    out["final_distance"] = _stat(finals)._asdict()
    out["final_distance_median"] = float(np.median(finals)) if finals.size else math.nan
    out["trials"] = len(d)
    out["samples"] = int(sum(x.size for x in d))
    return out


#: Target-flexion bins of the breakdown, degrees: (label, low, high).
FLEXION_BINS: tuple[tuple[str, float, float], ...] = (
    ("extension < -15", -math.inf, -15.0),
    ("extension -15..0", -15.0, 0.0),
    ("flexion 0..15", 0.0, 15.0),
    ("flexion > 15", 15.0, math.inf),
)


def breakdown(
    flexion_deg: ArrayLike,
    distances: Sequence[ArrayLike] | ArrayLike,
    threshold_deg: float = 1.0,
    bins: Sequence[tuple[str, float, float]] = FLEXION_BINS,
) -> list[dict[str, Any]]:
    """Per target-flexion bin: trials, ``error_c``, mean final distance, share ending within ``threshold_deg``."""
    f = np.asarray(flexion_deg, dtype=np.float64).reshape(-1)
    d = _series(distances)
    if len(d) != f.size:
        raise ValueError(f"{f.size} targets but {len(d)} distance series")
    rows = []
    for label, lo, hi in bins:
        idx = [i for i in range(f.size) if lo <= f[i] < hi]
        sel = [d[i] for i in idx]
        finals = np.array([x[-1] for x in sel if x.size])
        rows.append(
            {
                "bin": label,
                "low": lo,
                "high": hi,
                "trials": len(idx),
                "error_c": error_c(sel).mean if sel else math.nan,
                "final_distance": float(np.mean(finals)) if finals.size else math.nan,
                "reached": float(np.mean(finals < threshold_deg)) if finals.size else math.nan,
            }
        )
    return rows


def holdable_summary(trials: Sequence[Trial]) -> dict[str, Any]:
    """The metrics on the trials whose target the controller's muscles can hold at all: over all
    samples, and over the second half of each trial (``steady``: once the target is reached)."""
    held = [t for t in trials if t.holdable]
    out: dict[str, Any] = {"trials": len(held), "of": len(trials)}
    if not held:
        return out
    out["all"] = summarize([t.distance for t in held], [t.excitation for t in held])
    out["steady"] = summarize(
        [t.distance[t.distance.size // 2 :] for t in held],
        [t.excitation[t.excitation.shape[0] // 2 :] for t in held],
    )
    out["final_distance_max"] = float(max(t.distance[-1] for t in held if t.distance.size))
    return out


# -- the paper ----------------------------------------------------------------------------------

#: The paper's Table 1 (REFERENCE.md section 4): (method, error_c, error_s, error_t, error_e, time).
PAPER_TABLE1: tuple[dict[str, Any], ...] = (
    {
        "method": "FDAT",
        "error_c": Stat(0.0008, math.nan),
        "error_s": Stat(0.0001, math.nan),
        "error_t": Stat(0.0028, 0.0148),
        "error_e": Stat(1.4854, 2.1091),
        "time": 10.9,
    },
    {
        "method": "RL (PPO)",
        "error_c": Stat(6.8254, math.nan),
        "error_s": Stat(0.0011, math.nan),
        "error_t": Stat(0.0, 0.0),
        "error_e": Stat(9.8065, 2.1651),
        "time": 1.0,
    },
)

# -- controllers and trials ---------------------------------------------------------------------

#: FDAT as the project recommends it for tracking: task v1's (the task's strength, force scale 1,
#: the default tau and the reward's own weights, at the degree scale; sim/tests/fdat_tracking.rs).
FDAT_RECOMMENDED: dict[str, Any] = {
    "force_scale": 1.0,
    "fdat": {"tau": 0.05, "w_u": None, "w_d": 1e-3, "w_r": 1e-2},
}
#: FDAT with the server's defaults: the reward weights and MyoTorso's muscle strength.
FDAT_DEFAULT: dict[str, Any] = {"force_scale": 1.0}


@dataclass
class Controller:
    """One row of the table: a policy, or FDAT with its environment configuration."""

    #: Short name (``policy``, ``fdat``, ``fdat-default``): file names, JSON keys.
    name: str
    #: What the table says.
    label: str
    #: ``policy``, ``fdat`` or ``zero`` (zero excitation: the passive spine, a reference).
    kind: str
    #: The environment configuration its env is created with.
    config: dict[str, Any]
    #: Server model.
    model: str = "lumbar-spine"
    #: The policy (``kind == "policy"``).
    policy: Policy | None = None
    #: Where the policy came from.
    source: str = ""


@dataclass
class Trial:
    """One trial of one controller, at full resolution (small: no states)."""

    controller: str
    index: int
    seed: int
    target: dict[str, Any]
    #: ``info.distance_deg`` after each step.
    distance: Float
    #: Applied fascicle excitations ``(T, n_muscles)``.
    excitation: Float
    #: The actions sent (``(T, act_dim)``; FDAT: its excitations).
    action: Float
    reward: Float
    #: Observations the policy acted on (``(T, obs_dim)``; empty for FDAT).
    observations: Float
    #: FDAT's solve and QP times per step, us (empty for a policy).
    solve_time_us: Float = field(default_factory=lambda: np.zeros(0))
    qp_time_us: Float = field(default_factory=lambda: np.zeros(0))
    iterations: Float = field(default_factory=lambda: np.zeros(0))
    diverged: bool = False
    #: Distance at reset.
    initial_distance: float = math.nan
    #: Whether this controller's muscles can hold the target at rest at all (``GET /envs/{id}/hold``).
    holdable: bool = True
    #: The least static joint-moment residual of the target posture, N m (0 when holdable).
    hold_residual_nm: float = math.nan

    @property
    def flexion_deg(self) -> float:
        """The target's flexion (positive forward), degrees."""
        return float(self.target.get("flexion_deg", math.nan))


def spread_index(action_names: Sequence[str], muscles: Sequence[Mapping[str, Any]]) -> NDArray[np.intp]:
    """For each muscle, the action element that drives it.

    ``muscles`` mode: the action names are the muscle names. ``groups`` mode: ``GROUP_side``
    (``r``, ``l``, ``c``) or ``GROUP``.
    """
    pos = {n: i for i, n in enumerate(action_names)}
    out = np.zeros(len(muscles), dtype=np.intp)
    for j, m in enumerate(muscles):
        name, group, side = str(m.get("name", "")), str(m.get("group", "")), str(m.get("side", ""))
        for key in (name, f"{group}_{side[:1]}", group):
            if key in pos:
                out[j] = pos[key]
                break
        else:
            raise ValueError(f"no action drives muscle {name!r} (group {group!r}, side {side!r})")
    return out


def _last(x: Float) -> float:
    return float(x[-1]) if x.size else math.nan


def _r(x: float, scale: float) -> float:
    return round(float(x) * scale) / scale


def _rv(v: Sequence[float], scale: float) -> list[float]:
    return [round(float(x) * scale) / scale for x in v]


def round_state(state: Mapping[str, Any]) -> dict[str, Any]:
    """A state snapshot with its numbers rounded as the server's event stream rounds a frame.

    Positions and path points to 10 um, quaternions, velocities, excitations, activations and
    lengths to 1e-6, forces to 1 mN; the schema is unchanged.
    """
    out = dict(state)
    if "time" in out:
        out["time"] = _r(out["time"], 1e9)
    bodies = []
    for b in state.get("bodies", []):
        nb = dict(b)
        for key, scale in (("position", 1e5), ("orientation", 1e6), ("velocity", 1e6), ("angular_velocity", 1e6)):
            if key in nb:
                nb[key] = _rv(nb[key], scale)
        bodies.append(nb)
    out["bodies"] = bodies
    muscles = []
    for m in state.get("muscles", []):
        nm = dict(m)
        for key, scale in (
            ("excitation", 1e6),
            ("activation", 1e6),
            ("length", 1e6),
            ("velocity", 1e6),
            ("force", 1e3),
        ):
            if key in nm:
                nm[key] = _r(nm[key], scale)
        if "path" in nm:
            nm["path"] = [_rv(p, 1e5) for p in nm["path"]]
        muscles.append(nm)
    out["muscles"] = muscles
    return out


def fdat_step(env: SpineEnv) -> dict[str, Any]:
    """One step with the server's FDAT controller (``{"controller": "fdat"}``); the raw response."""
    r: dict[str, Any] = env.client.call("POST", f"/envs/{env.env_id}/step", {"controller": "fdat"})
    return r


def _dumps(obj: Any) -> bytes:
    from ._http import json_dumps

    return json_dumps(obj)


def _frame(
    state: Mapping[str, Any],
    episode: int,
    info: Mapping[str, Any],
    reward: float | None,
    terminated: bool,
    truncated: bool,
    action: Float | None,
    fdat: Mapping[str, Any] | None,
) -> dict[str, Any]:
    f = round_state(state)
    f["episode"] = episode
    f["info"] = dict(info)
    f["reward"] = reward
    f["terminated"] = terminated
    f["truncated"] = truncated
    f["action"] = None if action is None else _rv(action.tolist(), 1e6)
    if fdat is not None:
        f["fdat"] = {k: v for k, v in fdat.items() if k != "excitation"}
    return f


def run_trial(
    env: SpineEnv,
    ctrl: Controller,
    index: int,
    seed: int,
    steps: int,
    state_every: int,
    frames_path: Path | None,
    episode: int,
) -> Trial:
    """Run one trial: reset with ``seed``, ``steps`` steps (fewer if the simulation diverges).

    With ``frames_path``, the trial's frames (every ``state_every``-th state, the first and the
    last always) are written there as a JSON array. The applied excitations are checked against
    the state's per-muscle excitation wherever a state is read (at least once per trial).
    """
    obs, reset_info = env.reset(seed=seed)
    hold = env.hold()
    obs_dim, act_dim = int(np.size(obs)), int(np.prod(env.action_space.shape or (0,)))
    target = dict(reset_info.get("target") or {})
    record = frames_path is not None and state_every > 0
    frames: list[bytes] = []
    state0 = env.get_state()
    muscles = state0["muscles"]
    spread = spread_index(env.action_names, muscles) if ctrl.kind in ("policy", "zero") else None
    low = np.asarray(env.excitation_space.low, dtype=np.float64)
    high = np.asarray(env.excitation_space.high, dtype=np.float64)
    if record:
        frames.append(_dumps(_frame(state0, episode, reset_info, None, False, False, None, None)))
    dist, exc, act, rew, obs_seen, solve, qp, iters = [], [], [], [], [], [], [], []
    diverged = False
    for t in range(steps):
        fdat: dict[str, Any] | None = None
        if ctrl.kind == "policy":
            assert ctrl.policy is not None and spread is not None
            obs_seen.append(np.asarray(obs, dtype=np.float64))
            a = np.asarray(ctrl.policy.act(obs, deterministic=True), dtype=np.float32)
            obs, reward, terminated, truncated, info = env.step(a)
            sent = a.astype(np.float64)
            applied = np.clip(sent, low, high)[spread]
        elif ctrl.kind == "zero":
            assert spread is not None
            a = np.zeros(act_dim, dtype=np.float32)
            obs, reward, terminated, truncated, info = env.step(a)
            sent = a.astype(np.float64)
            applied = np.clip(sent, low, high)[spread]
        else:
            r = fdat_step(env)
            info = r.get("info") or {}
            reward, terminated, truncated = float(r["reward"]), bool(r["terminated"]), bool(r["truncated"])
            fdat = r["fdat"]
            applied = np.asarray(fdat["excitation"], dtype=np.float64)
            sent = applied
            solve.append(float(fdat["solve_time_us"]))
            qp.append(float(fdat["qp_time_us"]))
            iters.append(float(fdat["iterations"]))
        dist.append(float(info.get("distance_deg", info.get("distance", math.nan))))
        exc.append(applied)
        act.append(sent)
        rew.append(float(reward))
        ended = terminated or truncated
        keep = record and ((t + 1) % state_every == 0 or ended or t + 1 == steps)
        if keep or t == 0:
            state = env.get_state()
            got = np.array([float(m["excitation"]) for m in state["muscles"]])
            if got.shape != applied.shape or not np.allclose(got, applied, atol=1e-6, rtol=0):
                raise RuntimeError(
                    f"{ctrl.name} trial {index} step {t + 1}: the state's excitations differ from the applied ones "
                    f"(max difference {np.max(np.abs(got - applied)) if got.shape == applied.shape else 'shape'})"
                )
            if keep:
                frames.append(_dumps(_frame(state, episode, info, float(reward), terminated, truncated, sent, fdat)))
        if bool(info.get("diverged", False)):
            diverged = True
        if ended:
            break
    if record and frames_path is not None:
        frames_path.write_bytes(b"[" + b",".join(frames) + b"]")
    n = len(muscles)
    return Trial(
        controller=ctrl.name,
        index=index,
        seed=seed,
        target=target,
        distance=np.asarray(dist, dtype=np.float64),
        excitation=np.asarray(exc, dtype=np.float64).reshape(-1, n),
        action=np.asarray(act, dtype=np.float64).reshape(len(act), n if ctrl.kind == "fdat" else act_dim),
        reward=np.asarray(rew, dtype=np.float64),
        observations=np.asarray(obs_seen, dtype=np.float64).reshape(len(obs_seen), obs_dim),
        solve_time_us=np.asarray(solve, dtype=np.float64),
        qp_time_us=np.asarray(qp, dtype=np.float64),
        iterations=np.asarray(iters, dtype=np.float64),
        diverged=diverged,
        initial_distance=float(reset_info.get("distance_deg", reset_info.get("distance", math.nan))),
        holdable=bool(hold["holdable"]),
        hold_residual_nm=float(hold["residual_nm"]),
    )


def time_policy(policy: Policy, observations: Float, warmup: int = 50, threads: int = 1) -> Float:
    """Seconds per :meth:`Policy.act` call on single observations (after ``warmup`` calls), one per row."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(max(1, threads))
    try:
        obs = np.asarray(observations, dtype=np.float32)
        if obs.shape[0] == 0:
            return np.zeros(0)
        for i in range(warmup):
            policy.act(obs[i % obs.shape[0]], deterministic=True)
        out = np.empty(obs.shape[0])
        clock = time.perf_counter_ns
        for i in range(obs.shape[0]):
            t0 = clock()
            policy.act(obs[i], deterministic=True)
            out[i] = (clock() - t0) * 1e-9
        return out
    finally:
        torch.set_num_threads(before)


def time_actor(policy: Policy, observations: Float, warmup: int = 50, threads: int = 1) -> Float:
    """Seconds per call of the actor network alone (a ready float32 tensor in, means out), one per row.

    For reference beside :func:`time_policy`: what the network costs without the observation
    normalization, the tensor conversions and the clipping around it.
    """
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(max(1, threads))
    try:
        x = torch.as_tensor(policy.normalize(np.asarray(observations, dtype=np.float32)))
        if x.shape[0] == 0:
            return np.zeros(0)
        actor = policy.agent.actor_mean
        rows = [x[i : i + 1] for i in range(x.shape[0])]
        out = np.empty(len(rows))
        clock = time.perf_counter_ns
        with torch.no_grad():
            for i in range(warmup):
                actor(rows[i % len(rows)])
            for i, r in enumerate(rows):
                t0 = clock()
                actor(r)
                out[i] = (clock() - t0) * 1e-9
        return out
    finally:
        torch.set_num_threads(before)


@dataclass
class Evaluation:
    """Everything one evaluation produced."""

    controllers: list[Controller]
    trials: dict[str, list[Trial]]
    #: Per controller: ``summarize`` plus ``time_us`` (median time per action) and more.
    metrics: dict[str, dict[str, Any]]
    settings: dict[str, Any]
    trials_file: Path | None
    muscle_groups: list[str]
    #: Group of each muscle (action order).
    muscle_group_of: list[str]
    success_threshold_deg: float = 1.0


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def evaluate(
    controllers: Sequence[Controller],
    urls: Sequence[str],
    *,
    trials: int = 60,
    steps: int = 100,
    seed: int = 1_000_000,
    state_every: int = 1,
    out_dir: Path | None = None,
    token: str | None = None,
    torch_threads: int = 1,
    settings: Mapping[str, Any] | None = None,
    log: Callable[[str], None] = _log,
) -> Evaluation:
    """Run every controller on the same ``trials`` targets; write ``trials.json`` into ``out_dir`` if given.

    Trials are spread over the servers ``urls`` (one worker thread and one env per controller
    per server).
    """
    from .envs import SpineEnv

    if not controllers:
        raise ValueError("nothing to evaluate: give a policy, FDAT, or both")
    if not urls:
        raise ValueError("no server")
    names = [c.name for c in controllers]
    if len(set(names)) != len(names):
        raise ValueError(f"controller names repeat: {names}")
    jobs: queue.Queue[tuple[int, int]] = queue.Queue()
    for ci in range(len(controllers)):
        for i in range(trials):
            jobs.put((ci, i))
    results: dict[tuple[int, int], Trial] = {}
    errors: list[BaseException] = []
    lock = threading.Lock()
    chunk_dir = Path(tempfile.mkdtemp(prefix="trials-", dir=out_dir)) if out_dir is not None else None
    meta: dict[str, Any] = {}
    started = time.monotonic()

    def worker(url: str) -> None:
        envs: dict[int, SpineEnv] = {}
        try:
            while not errors:
                try:
                    ci, i = jobs.get_nowait()
                except queue.Empty:
                    return
                c = controllers[ci]
                env = envs.get(ci)
                if env is None:
                    env = envs[ci] = SpineEnv(url, model=c.model, config=c.config, token=token)
                    with lock:
                        meta.setdefault("effective_config", {})[c.name] = env.config
                path = chunk_dir / f"{ci:02d}-{i:05d}.json" if chunk_dir is not None else None
                episode = ci * trials + i + 1
                tr = run_trial(env, c, i, seed + i, steps, state_every, path, episode)
                with lock:
                    results[(ci, i)] = tr
                    done = sum(1 for k in results if k[0] == ci)
                if done % max(1, trials // 6) == 0 or done == trials:
                    log(
                        f"  {c.name}: {done}/{trials} trials ({time.monotonic() - started:.0f} s; last: target "
                        f"{tr.flexion_deg:+.1f} deg, final distance {_last(tr.distance):.4g} deg)"
                    )
        except BaseException as e:
            with lock:
                errors.append(e)
        finally:
            for env in envs.values():
                env.close()

    threads = [threading.Thread(target=worker, args=(u,), daemon=True) for u in urls]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if errors:
        if chunk_dir is not None:
            shutil.rmtree(chunk_dir, ignore_errors=True)
        raise errors[0]

    by_ctrl = {c.name: [results[(ci, i)] for i in range(trials)] for ci, c in enumerate(controllers)}
    # The same targets for every controller.
    first = by_ctrl[controllers[0].name]
    for c in controllers[1:]:
        for a, b in zip(first, by_ctrl[c.name], strict=True):
            if a.target != b.target:
                raise RuntimeError(
                    f"trial {a.index} (seed {a.seed}): {controllers[0].name} got target {a.target}, "
                    f"{c.name} got {b.target}; the task configurations differ"
                )

    # Muscle groups, from a model description.
    from ._http import HttpClient

    with HttpClient(urls[0], token=token) as client:
        detail = client.call("GET", f"/models/{controllers[0].model}")
    group_of = [str(m.get("group", "")) for m in detail.get("muscles", [])]
    groups = [str(g["name"]) for g in detail.get("groups", [])] or sorted(set(group_of))
    timestep = float(detail.get("timestep", 0.01))

    metrics: dict[str, dict[str, Any]] = {}
    for c in controllers:
        ts = by_ctrl[c.name]
        m = summarize([t.distance for t in ts], [t.excitation for t in ts])
        m["diverged"] = sum(t.diverged for t in ts)
        if c.kind == "fdat":
            solve = np.concatenate([t.solve_time_us for t in ts])
            qp = np.concatenate([t.qp_time_us for t in ts])
            m["time_us"] = float(np.median(solve))
            m["time_what"] = "FDAT solve_time_us (server: linearization + QP), median over every step"
            m["solve_time_us"] = {
                "median": float(np.median(solve)),
                "mean": float(np.mean(solve)),
                "p90": float(np.percentile(solve, 90)),
            }
            m["qp_time_us"] = {"median": float(np.median(qp)), "mean": float(np.mean(qp))}
            m["qp_iterations_mean"] = float(np.mean(np.concatenate([t.iterations for t in ts])))
        elif c.kind == "zero":
            m["time_us"] = math.nan
            m["time_what"] = "nothing to compute (zero excitation)"
        else:
            assert c.policy is not None
            obs = np.concatenate([t.observations for t in ts])
            log(f"  {c.name}: timing the forward pass on {obs.shape[0]} observations")
            secs = time_policy(c.policy, obs, threads=torch_threads) * 1e6
            m["time_us"] = float(np.median(secs))
            m["time_what"] = f"Policy.act on one observation (torch, {torch_threads} thread(s)), median over every step"
            m["forward_time_us"] = {
                "median": float(np.median(secs)),
                "mean": float(np.mean(secs)),
                "p90": float(np.percentile(secs, 90)),
            }
            m["actor_only_time_us"] = float(np.median(time_actor(c.policy, obs, threads=torch_threads) * 1e6))
        m["breakdown"] = breakdown([t.flexion_deg for t in ts], [t.distance for t in ts])
        m["holdable"] = holdable_summary(ts)
        metrics[c.name] = m
    fastest = min((m["time_us"] for m in metrics.values() if math.isfinite(m["time_us"])), default=math.nan)
    for m in metrics.values():
        m["time_relative"] = m["time_us"] / fastest if fastest > 0 else math.nan

    threshold = float(controllers[0].config.get("success_threshold_deg", 1.0))
    full_settings = {
        **(settings or {}),
        "trials": trials,
        "steps": steps,
        "seed": seed,
        "state_every": state_every,
        "servers": list(urls),
        "effective_config": meta.get("effective_config", {}),
        "timestep": timestep,
        "wall_s": round(time.monotonic() - started, 1),
    }
    ev = Evaluation(
        controllers=list(controllers),
        trials=by_ctrl,
        metrics=metrics,
        settings=full_settings,
        trials_file=None,
        muscle_groups=groups,
        muscle_group_of=group_of,
        success_threshold_deg=threshold,
    )
    if out_dir is not None and chunk_dir is not None:
        try:
            ev.trials_file = write_trials_json(ev, out_dir / "trials.json", chunk_dir if state_every > 0 else None)
        finally:
            shutil.rmtree(chunk_dir, ignore_errors=True)
    return ev


# -- writers ------------------------------------------------------------------------------------


def _trial_name(c: Controller, t: Trial) -> str:
    return f"{c.name} #{t.index + 1} (seed {t.seed}, flexion {t.flexion_deg:+.1f} deg)"


def _trial_header(
    c: Controller, t: Trial, groups: Sequence[str], group_of: Sequence[str], state_every: int
) -> dict[str, Any]:
    gi = np.array([groups.index(g) if g in groups else -1 for g in group_of])
    series: dict[str, Any] = {
        "distance_deg": t.distance.tolist(),
        "reward": t.reward.tolist(),
        "excitation_norm": norms(t.excitation).tolist(),
        "excitation_step_norm": step_norms(t.excitation).tolist(),
        "group_excitation": {
            g: (t.excitation[:, gi == k].mean(axis=1).round(6).tolist() if t.excitation.size else [])
            for k, g in enumerate(groups)
        },
    }
    if t.solve_time_us.size:
        series["solve_time_us"] = t.solve_time_us.tolist()
        series["qp_time_us"] = t.qp_time_us.tolist()
    m = summarize([t.distance], [t.excitation])
    return {
        "name": _trial_name(c, t),
        "controller": c.name,
        "trial": t.index,
        "seed": t.seed,
        "target": t.target,
        "initial_distance_deg": t.initial_distance,
        "diverged": t.diverged,
        "holdable": t.holdable,
        "hold_residual_nm": t.hold_residual_nm,
        "metrics": {
            "distance_mean": m["error_c"]["mean"],
            "distance_std": m["error_s"]["mean"],
            "distance_final": float(t.distance[-1]) if t.distance.size else math.nan,
            "error_t": m["error_t"]["mean"],
            "error_e": m["error_e"]["mean"],
        },
        "state_every": state_every,
        "series": series,
    }


def _doc_header(ev: Evaluation, source: str) -> dict[str, Any]:
    c0 = ev.controllers[0]
    return {
        "format": "artisynth-rl-episode",
        "version": 1,
        "source": source,
        "model": c0.model,
        "timestep": ev.settings.get("timestep", 0.01),
        "config": ev.settings.get("effective_config", {}).get(c0.name, c0.config),
        "controllers": {
            c.name: {
                "label": c.label,
                "kind": c.kind,
                "source": c.source,
                "config": ev.settings.get("effective_config", {}).get(c.name, c.config),
            }
            for c in ev.controllers
        },
        "settings": {k: v for k, v in ev.settings.items() if k != "effective_config"},
        "muscle_groups": ev.muscle_groups,
    }


def _open_doc(header: Mapping[str, Any]) -> bytes:
    head = _dumps(dict(header))
    return head[:-1] + b',"trials":['


def write_trials_json(ev: Evaluation, path: Path, chunk_dir: Path | None) -> Path:
    """Write every trial (its frames from ``chunk_dir``, written by :func:`run_trial`) to ``path``, streaming."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    every = int(ev.settings.get("state_every", 1))
    with tmp.open("wb") as f:
        f.write(_open_doc(_doc_header(ev, "artisynth-rl evaluate")))
        first = True
        for ci, c in enumerate(ev.controllers):
            for t in ev.trials[c.name]:
                head = _dumps(_trial_header(c, t, ev.muscle_groups, ev.muscle_group_of, every))
                chunk = chunk_dir / f"{ci:02d}-{t.index:05d}.json" if chunk_dir is not None else None
                frames = chunk.read_bytes() if chunk is not None and chunk.exists() else b"[]"
                f.write((b"" if first else b",") + head[:-1] + b',"steps":' + frames + b"}")
                first = False
        f.write(b"]}")
    os.replace(tmp, path)
    return path


def write_example(
    src: Path, dst: Path, trials: Sequence[int] = (0,), every: int = 5, controllers: Sequence[str] | None = None
) -> Path:
    """A small viewer file from ``trials.json``: the given trials (0-based) of the given controllers (default:
    all), every ``every``-th step (and the last)."""
    from ._http import json_loads

    doc = json_loads(src.read_bytes())
    keep = []
    for t in doc["trials"]:
        if int(t["trial"]) in trials and (not controllers or t["controller"] in controllers):
            steps = t["steps"]
            thin = [f for k, f in enumerate(steps) if int(f.get("step", k)) % every == 0 or k == len(steps) - 1]
            keep.append({**t, "steps": thin, "state_every": every})
    doc["trials"] = keep
    doc["settings"] = {**doc.get("settings", {}), "example_of": src.name, "example_every": every}
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(_dumps(doc))
    return dst


def _fmt(x: float | None, digits: int = 4) -> str:
    """``digits`` significant digits; scientific notation below 1e-3; a dash for NaN."""
    if x is None or not math.isfinite(x):
        return "-"
    if x == 0:
        return "0"
    if 1e-3 <= abs(x) < 1e5:
        return f"{x:.{digits}g}"
    return f"{x:.{max(1, digits - 2)}e}"


def _pm(s: Mapping[str, float] | Stat) -> str:
    mean, std = (s.mean, s.std) if isinstance(s, Stat) else (s["mean"], s["std"])
    if std is None or math.isnan(std):
        return _fmt(mean)
    return f"{_fmt(mean)} ± {_fmt(std)}"


def _us(x: float) -> str:
    return f"{x:.1f} us" if math.isfinite(x) else "-"


def _rel(x: float) -> str:
    return f"{x:.1f}" if math.isfinite(x) else "-"


def markdown_table(ev: Evaluation) -> str:
    """The metrics table (this run, then the paper's Table 1) and the flexion/extension breakdown, as Markdown."""
    lines = [
        "| | method | error_c (deg) | error_s (deg) | error_t | error_e | time per action | time (relative) "
        "| final distance (deg) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c in ev.controllers:
        m = ev.metrics[c.name]
        lines.append(
            f"| this run | {c.label} | {_pm(m['error_c'])} | {_pm(m['error_s'])} | {_pm(m['error_t'])} | "
            f"{_pm(m['error_e'])} | {_us(m['time_us'])} | {_rel(m['time_relative'])} | {_pm(m['final_distance'])} |"
        )
    for p in PAPER_TABLE1:
        lines.append(
            f"| paper | {p['method']} | {_pm(p['error_c'])} | {_pm(p['error_s'])} | {_pm(p['error_t'])} | "
            f"{_pm(p['error_e'])} | - | {p['time']:.1f} | - |"
        )
    out = "\n".join(lines) + "\n"
    thr = ev.success_threshold_deg
    bl = [
        "",
        f"Breakdown by target flexion (negative: extension): error_c, mean final distance, and the share of "
        f"trials that end within {thr:g} deg.",
        "",
        "| method | " + " | ".join(f"{b[0]} deg" for b in FLEXION_BINS) + " |",
        "|---|" + "---|" * len(FLEXION_BINS),
    ]
    for c in ev.controllers:
        cells = []
        for row in ev.metrics[c.name]["breakdown"]:
            if not row["trials"]:
                cells.append("-")
                continue
            cells.append(
                f"{row['trials']} trials: {_fmt(row['error_c'], 3)} / {_fmt(row['final_distance'], 3)} deg, "
                f"{row['reached'] * 100:.0f} %"
            )
        bl.append(f"| {c.label} | " + " | ".join(cells) + " |")
    hl = [
        "",
        "On the targets each controller's muscles can hold at rest at all (`GET /envs/{id}/hold`; the others no "
        "controller can reach): all samples, then the second half of each trial (after arrival).",
        "",
        "| method | holdable trials | error_c (deg) | final distance (deg), mean / max | second half: error_c "
        "| error_s | error_t | error_e |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in ev.controllers:
        h = ev.metrics[c.name]["holdable"]
        if not h.get("trials"):
            hl.append(f"| {c.label} | 0 of {h['of']} | - | - | - | - | - | - |")
            continue
        a, st = h["all"], h["steady"]
        hl.append(
            f"| {c.label} | {h['trials']} of {h['of']} | {_pm(a['error_c'])} | "
            f"{_fmt(a['final_distance']['mean'], 3)} / {_fmt(h['final_distance_max'], 3)} | {_pm(st['error_c'])} | "
            f"{_fmt(st['error_s']['mean'], 3)} | {_pm(st['error_t'])} | {_pm(st['error_e'])} |"
        )
    return out + "\n".join(bl) + "\n" + "\n".join(hl) + "\n"


def machine() -> dict[str, Any]:
    """The machine this ran on: CPU model, cores, OS, Python, numpy, torch."""
    model = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info: dict[str, Any] = {
        "cpu": model,
        "cores": os.cpu_count(),
        "system": f"{platform.system()} {platform.release()}",
        "python": platform.python_version(),
        "numpy": np.__version__,
    }
    with suppress(OSError):
        info["load_average"] = [round(x, 2) for x in os.getloadavg()]
    try:
        import torch

        info["torch"] = torch.__version__
    except ImportError:
        pass
    return info


def _json_safe(obj: Any) -> Any:
    """``obj`` with NaN and infinities as ``null`` and numpy numbers as Python ones (strict JSON)."""
    if isinstance(obj, Mapping):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json_safe(obj.tolist())
    if isinstance(obj, np.generic):
        return _json_safe(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_results(ev: Evaluation, out_dir: Path, command: str) -> dict[str, Path]:
    """``results.md``, ``metrics.json`` and the plots in ``out_dir``; returns what was written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    mach = {**machine(), **ev.settings.get("machine", {})}
    stamp = datetime.now(timezone.utc).isoformat(timespec="seconds")
    doc = {
        "command": command,
        "date": stamp,
        "machine": mach,
        "settings": ev.settings,
        "controllers": {c.name: {"label": c.label, "kind": c.kind, "source": c.source} for c in ev.controllers},
        "metrics": ev.metrics,
        "paper_table1": [{k: (v._asdict() if isinstance(v, Stat) else v) for k, v in p.items()} for p in PAPER_TABLE1],
        "targets": [t.target for t in ev.trials[ev.controllers[0].name]],
    }
    paths = {"metrics": out_dir / "metrics.json"}
    paths["metrics"].write_text(json.dumps(_json_safe(doc), indent=1, allow_nan=False) + "\n")
    md = [
        "# Evaluation: trained policy against FDAT (the paper's Table 1)",
        "",
        f"{ev.settings['trials']} trials of {ev.settings['steps']} samples, target i reset with seed "
        f"{ev.settings['seed']} + i, the same targets for every controller. Distances in degrees (L1..L5 "
        "rotations to their targets, stacked); error_t and error_e on the 210 applied fascicle excitations.",
        "",
        markdown_table(ev),
        "",
        f"Command: `{command}`",
        "",
        f"Machine: {mach.get('cpu', '?')}, {mach.get('cores', '?')} cores, {mach.get('system', '')}; "
        f"Python {mach.get('python', '')}, torch {mach.get('torch', '-')}; load average at the end "
        f"{mach.get('load_average', '?')}. Date: {stamp}.",
        "",
    ]
    for c in ev.controllers:
        m = ev.metrics[c.name]
        extra = f"; the actor network alone: {m['actor_only_time_us']:.1f} us" if "actor_only_time_us" in m else ""
        md.append(f"- {c.label}: time per action = {m['time_what']}{extra}.")
    paths["results"] = out_dir / "results.md"
    paths["results"].write_text("\n".join(md) + "\n")
    paths.update(plot_all(ev, out_dir))
    return paths


# -- plots --------------------------------------------------------------------------------------

#: Plot colours per controller kind, in order.
_COLOURS = ("#1f77b4", "#d62728", "#ff7f0e", "#2ca02c", "#9467bd")
#: Fixed colours of the usual controllers (the same in every figure and every run).
_NAMED_COLOURS = {"policy": "#1f77b4", "fdat": "#d62728", "fdat-default": "#ff7f0e", "zero": "#8c564b"}


def _colour(c: Controller, k: int) -> str:
    return _NAMED_COLOURS.get(c.name, _COLOURS[(k + 3) % len(_COLOURS)])


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=90)
    _plt().close(fig)
    return path


def plot_all(ev: Evaluation, out_dir: Path) -> dict[str, Path]:
    """Every figure (PNG) into ``out_dir``."""
    return {
        "distance": plot_distance(ev, out_dir / "distance.png"),
        "heatmap": plot_heatmaps(ev, out_dir / "excitation_heatmap.png"),
        "metrics_plot": plot_metrics(ev, out_dir / "metrics.png"),
        "breakdown": plot_breakdown(ev, out_dir / "flexion_extension.png"),
    }


def plot_distance(ev: Evaluation, path: Path) -> Path:
    """Distance to the target over time: every trial (coloured by target flexion) and the median, per controller."""
    plt = _plt()
    n = len(ev.controllers)
    cols = min(n, 3)
    rows = -(-n // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(4.0 * cols + 0.8, 3.0 * rows + 0.4), sharey=True, squeeze=False, layout="constrained"
    )
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    dt = float(ev.settings.get("timestep", 0.01))
    cmap = plt.get_cmap("coolwarm")
    lim = max(1.0, max(abs(t.flexion_deg) for ts in ev.trials.values() for t in ts if not math.isnan(t.flexion_deg)))
    for ax, c in zip(axes.ravel()[:n], ev.controllers, strict=True):
        ts = ev.trials[c.name]
        for t in ts:
            x = np.arange(1, t.distance.size + 1) * dt
            ax.plot(x, np.maximum(t.distance, 1e-5), color=cmap(0.5 + 0.5 * t.flexion_deg / lim), lw=0.6, alpha=0.7)
        longest = max((t.distance.size for t in ts), default=0)
        if longest:
            grid = np.full((len(ts), longest), np.nan)
            for k, t in enumerate(ts):
                grid[k, : t.distance.size] = t.distance
            ax.plot(
                np.arange(1, longest + 1) * dt,
                np.maximum(np.nanmedian(grid, axis=0), 1e-5),
                color="k",
                lw=2,
                label="median",
            )
        ax.axhline(ev.success_threshold_deg, color="grey", ls="--", lw=0.8, label=f"{ev.success_threshold_deg:g} deg")
        ax.set_yscale("log")
        ax.set_title(c.label, fontsize=9)
        ax.set_xlabel("time (s)")
        ax.grid(True, which="major", alpha=0.3)
    for r in range(rows):
        axes[r][0].set_ylabel("distance to target (deg)")
    axes[0][0].legend(fontsize=7, loc="lower left")
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(-lim, lim))
    fig.colorbar(sm, ax=axes.ravel().tolist(), label="target flexion (deg)", fraction=0.03, pad=0.01)
    return _save(fig, path)


def _group_means(t: Trial, groups: Sequence[str], group_of: Sequence[str]) -> Float:
    gi = np.array([groups.index(g) if g in groups else -1 for g in group_of])
    out: Float = (
        np.stack([t.excitation[:, gi == k].mean(axis=1) for k in range(len(groups))])
        if t.excitation.size
        else np.zeros((len(groups), 0))
    )
    return out


def plot_heatmaps(ev: Evaluation, path: Path) -> Path:
    """Mean excitation of each muscle group over time, per controller, for flexion and for extension targets."""
    plt = _plt()
    n = len(ev.controllers)
    fig, axes = plt.subplots(n, 2, figsize=(10, 0.6 + 2.0 * n), squeeze=False, sharex=True, layout="constrained")
    dt = float(ev.settings.get("timestep", 0.01))
    groups, group_of = ev.muscle_groups, ev.muscle_group_of
    image = None
    for r, c in enumerate(ev.controllers):
        ts = ev.trials[c.name]
        for col, (label, sel) in enumerate(
            (
                ("flexion targets", [t for t in ts if t.flexion_deg >= 0]),
                ("extension targets", [t for t in ts if t.flexion_deg < 0]),
            )
        ):
            ax = axes[r][col]
            if sel:
                longest = max(t.excitation.shape[0] for t in sel)
                acc = np.zeros((len(groups), longest))
                cnt = np.zeros(longest)
                for t in sel:
                    g = _group_means(t, groups, group_of)
                    acc[:, : g.shape[1]] += g
                    cnt[: g.shape[1]] += 1
                mean = acc / np.maximum(cnt, 1)
                image = ax.imshow(
                    mean,
                    aspect="auto",
                    origin="upper",
                    vmin=0,
                    vmax=1,
                    cmap="magma",
                    extent=(0.5 * dt, (longest + 0.5) * dt, len(groups) - 0.5, -0.5),
                    interpolation="nearest",
                )
            ax.set_yticks(range(len(groups)))
            ax.set_yticklabels(groups, fontsize=7)
            ax.set_title(f"{c.name}: {label} ({len(sel)} trials)", fontsize=8)
            if r == n - 1:
                ax.set_xlabel("time (s)")
    if image is not None:
        fig.colorbar(image, ax=axes.ravel().tolist(), label="mean excitation", fraction=0.025, pad=0.01)
    return _save(fig, path)


def plot_metrics(ev: Evaluation, path: Path) -> Path:
    """The four metrics and the relative time per action: this run's controllers beside the paper's (log scale)."""
    plt = _plt()
    keys = ("error_c", "error_s", "error_t", "error_e", "time")
    titles = ("error_c (deg)", "error_s (deg)", "error_t", "error_e", "time (relative)")
    fig, axes = plt.subplots(1, len(keys), figsize=(13, 3.6))
    rows: list[tuple[str, str, dict[str, Stat]]] = []
    for k, c in enumerate(ev.controllers):
        m = ev.metrics[c.name]
        vals = {key: Stat(m[key]["mean"], m[key]["std"]) for key in keys[:4]}
        vals["time"] = Stat(m["time_relative"], math.nan)
        rows.append((c.name, _colour(c, k), vals))
    for p, colour in zip(PAPER_TABLE1, ("#7f7f7f", "#bcbcbc"), strict=True):
        vals = {key: p[key] for key in keys[:4]}
        vals["time"] = Stat(float(p["time"]), math.nan)
        rows.append((f"paper {p['method']}", colour, vals))
    for ax, key, title in zip(axes, keys, titles, strict=True):
        x = np.arange(len(rows))
        means = np.array([r[2][key].mean for r in rows])
        stds = np.array([r[2][key].std for r in rows])
        ok = np.isfinite(means) & (means > 0)
        shown = np.where(ok, means, np.nan)
        bars = ax.bar(x, np.nan_to_num(shown, nan=0.0), color=[r[1] for r in rows], edgecolor="k", linewidth=0.5)
        for b, r in zip(bars, rows, strict=True):
            if r[0].startswith("paper"):
                b.set_hatch("//")
        up = np.where(np.isfinite(stds) & ok, stds, 0.0)
        ax.errorbar(x[ok], shown[ok], yerr=[np.zeros(int(ok.sum())), up[ok]], fmt="none", ecolor="k", elinewidth=0.8)
        for xi, v, good in zip(x, means, ok, strict=True):
            ax.annotate(
                _fmt(float(v), 3),
                (xi, v if good else 0.01),
                xytext=(0, 2),
                textcoords="offset points",
                ha="center",
                va="bottom",
                fontsize=6,
                xycoords=("data", "data") if good else ("data", "axes fraction"),
            )
        ax.set_yscale("log")
        ax.set_title(title, fontsize=9)
        ax.set_xticks(x)
        ax.set_xticklabels([r[0] for r in rows], rotation=45, ha="right", fontsize=7)
        ax.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def plot_breakdown(ev: Evaluation, path: Path) -> Path:
    """Where each controller fails: final and mean distance against the target flexion, and the per-bin means."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for k, c in enumerate(ev.controllers):
        ts = ev.trials[c.name]
        colour = _colour(c, k)
        f = np.array([t.flexion_deg for t in ts])
        final = np.array([t.distance[-1] if t.distance.size else math.nan for t in ts])
        mean = np.array([t.distance.mean() if t.distance.size else math.nan for t in ts])
        a1.scatter(f, np.maximum(final, 1e-5), s=14, color=colour, label=f"{c.name}: final")
        a1.scatter(f, np.maximum(mean, 1e-5), s=14, facecolors="none", edgecolors=colour, label=f"{c.name}: mean")
    a1.axhline(ev.success_threshold_deg, color="grey", ls="--", lw=0.8)
    a1.axvspan(-90, -15, color="#dddddd", alpha=0.5, zorder=0)
    lo = min((t.flexion_deg for ts in ev.trials.values() for t in ts), default=-30.0)
    hi = max((t.flexion_deg for ts in ev.trials.values() for t in ts), default=30.0)
    a1.set_xlim(min(lo, -15) - 2, hi + 2)
    a1.set_yscale("log")
    a1.set_xlabel("target flexion (deg; negative: extension)")
    a1.set_ylabel("distance (deg)")
    a1.set_title("per trial (shaded: extension beyond 15 deg)", fontsize=9)
    a1.legend(fontsize=6, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.2))
    a1.grid(True, alpha=0.3)
    width = 0.8 / max(1, len(ev.controllers))
    x = np.arange(len(FLEXION_BINS))
    for k, c in enumerate(ev.controllers):
        rows = ev.metrics[c.name]["breakdown"]
        vals = np.array([r["error_c"] for r in rows], dtype=np.float64)
        finals = np.array([r["final_distance"] for r in rows], dtype=np.float64)
        xs = x + (k - (len(ev.controllers) - 1) / 2) * width
        a2.bar(xs, np.where(np.isfinite(vals) & (vals > 0), vals, 0.0), width, color=_colour(c, k), label=c.name)
        good = np.isfinite(finals) & (finals > 0)
        a2.scatter(xs[good], finals[good], marker="_", s=120, color="k", zorder=3, label="final" if k == 0 else None)
    a2.set_xticks(x)
    a2.set_xticklabels(
        [
            f"{b[0]}\n({r['trials']})"
            for b, r in zip(FLEXION_BINS, ev.metrics[ev.controllers[0].name]["breakdown"], strict=True)
        ],
        fontsize=7,
    )
    a2.set_yscale("log")
    a2.set_ylabel("distance (deg)")
    a2.set_title("by target flexion (trials): error_c (bars), mean final distance (black)", fontsize=9)
    a2.legend(fontsize=7)
    a2.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


# -- command line -------------------------------------------------------------------------------

DESCRIPTION = """\
Evaluate a trained policy against FDAT as the paper's Table 1 does: --trials seeded
target-reaching trials of --steps samples (terminate_on_success off), the same targets for every
controller, the policy acting deterministically (its mean).

--fdat adds FDAT as the project recommends it (the task's strength, force scale 1, tau 0.05, the
reward's w_d 1e-3 and w_r 1e-2; change them with --force-scale and --fdat-*);
--fdat-default adds FDAT with the server's defaults (the reward weights, force scale 1); --zero
adds zero excitation (the passive spine) as a reference. Give --policy several times for one row
per policy. Each policy runs with the configuration it was trained with (max_steps and
terminate_on_success replaced); FDAT and zero excitation run on the first policy's task
configuration.

Writes to --out: results.md (the table beside the paper's), metrics.json, trials.json (every
trial, the per-step state in the server's state schema: a viewer replay file), and PNG plots.
Without --server-url a local server is started.
"""

EPILOG = """\
examples:
  artisynth-rl evaluate --policy runs/RUN/policy.pt --fdat --fdat-default --out out/eval
  artisynth-rl evaluate --fdat --trials 10 --steps 50 --out out/fdat-only
  artisynth-rl evaluate --policy runs/RUN/policy.pt --fdat --state-every 5 --example docs/example.json
"""


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``evaluate`` to the ``artisynth-rl`` subparsers."""
    p: argparse.ArgumentParser = sub.add_parser(
        "evaluate",
        help="evaluate a policy against FDAT (the paper's Table 1): table, trial JSON, plots",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--policy",
        action="append",
        metavar="PATH",
        help="policy file (policy.pt or a checkpoint); several: one row each (FDAT runs on the first one's task)",
    )
    p.add_argument(
        "--policy-label", action="append", metavar="TEXT", help="a policy's name in the table, in --policy order"
    )
    p.add_argument(
        "--fdat", action="store_true", help="evaluate FDAT (recommended settings, see --force-scale, --fdat-*)"
    )
    p.add_argument(
        "--fdat-default",
        action="store_true",
        help="also evaluate FDAT with the server's defaults (reward weights, force scale 1)",
    )
    p.add_argument(
        "--zero", action="store_true", help="also evaluate zero excitation (the passive spine), a reference row"
    )
    p.add_argument("--trials", type=int, default=60, help="number of trials (default: 60)")
    p.add_argument("--steps", type=int, default=100, help="samples per trial (max_steps; default: 100)")
    p.add_argument("--seed", type=int, default=1_000_000, help="trial i is reset with seed SEED + i (default: 1000000)")
    p.add_argument(
        "--server-url",
        action="append",
        default=[],
        metavar="URL",
        help="server; several: trials spread over them (default: start one)",
    )
    p.add_argument(
        "--token", default=os.environ.get("ARTISYNTH_TOKEN"), help="bearer token (default: $ARTISYNTH_TOKEN)"
    )
    p.add_argument("--out", default="out/evaluate", metavar="DIR", help="output directory (default: out/evaluate)")
    rec = FDAT_RECOMMENDED["fdat"]
    p.add_argument(
        "--force-scale",
        type=float,
        default=FDAT_RECOMMENDED["force_scale"],
        help="FDAT's force_scale, a multiplier on the task's strength (default: 1)",
    )
    p.add_argument("--fdat-tau", type=float, default=rec["tau"], help=f"FDAT's tau, s (default: {rec['tau']})")
    p.add_argument(
        "--fdat-w-u", type=float, default=rec["w_u"], help="FDAT's tracking weight (default: the reward's w_u)"
    )
    p.add_argument("--fdat-w-d", type=float, default=rec["w_d"], help=f"FDAT's w_d (default: {rec['w_d']:g})")
    p.add_argument("--fdat-w-r", type=float, default=rec["w_r"], help=f"FDAT's w_r (default: {rec['w_r']:g})")
    p.add_argument(
        "--state-every",
        type=int,
        default=1,
        metavar="N",
        help="keep every N-th state in trials.json (0: none; default: 1)",
    )
    p.add_argument(
        "--example",
        metavar="PATH",
        help="also write a small viewer file: trial 1 of every controller (see --example-trials)",
    )
    p.add_argument(
        "--example-trials",
        type=int,
        nargs="+",
        default=[1],
        metavar="I",
        help="trials (1-based) in --example (default: 1)",
    )
    p.add_argument(
        "--example-every", type=int, default=5, metavar="N", help="every N-th step in --example (default: 5)"
    )
    p.add_argument(
        "--example-controllers",
        nargs="+",
        metavar="NAME",
        help="controllers in --example (policy, policy-2, fdat, fdat-default, zero; default: all)",
    )
    p.add_argument("--torch-threads", type=int, default=1, help="torch threads while timing the policy (default: 1)")
    return p


#: How a policy file's ``algo`` is named in the table.
ALGO_NAMES = {"ppo": "PPO", "sb3-ppo": "SB3 PPO", "dagger-fdat": "DAgger on FDAT"}


def _controllers(ns: argparse.Namespace, steps: int) -> list[Controller]:
    from .policy import Policy

    task = {"max_steps": steps, "terminate_on_success": False}
    out: list[Controller] = []
    base: dict[str, Any] = {}
    model = "lumbar-spine"
    labels = list(ns.policy_label or [])
    for k, path in enumerate(ns.policy or []):
        policy = Policy.load(path)
        if policy.model_name != "lumbar-spine":
            raise ValueError(f"{path} was trained on {policy.model_name!r}; evaluate compares on the lumbar spine")
        kw = policy.env_kwargs(**task)
        if k == 0:  # FDAT runs on the first policy's task
            model = str(kw["model"])
            base = dict(policy.config)
        where = Path(path)
        shown = f"{where.parent.name}/{where.name}" if where.parent.name else where.name
        algo = ALGO_NAMES.get(str(policy.data.get("algo")), str(policy.data.get("algo")))
        label = labels[k] if k < len(labels) else f"{algo} ({shown}, {policy.observation_mode}/{policy.action_mode})"
        name = "policy" if k == 0 else f"policy-{k + 1}"
        out.append(Controller(name, label, "policy", dict(kw["config"]), str(kw["model"]), policy, str(path)))
    fdat_task = {k: v for k, v in base.items() if k not in ("force_scale", "fdat", "action", "observation")}
    fdat_task.update(task)
    if ns.fdat:
        fd = {"tau": ns.fdat_tau, "w_u": ns.fdat_w_u, "w_d": ns.fdat_w_d, "w_r": ns.fdat_w_r}
        cfg = {**fdat_task, "force_scale": ns.force_scale, "fdat": fd}
        parts = [f"tau {ns.fdat_tau:g}"] + [f"{k} {v:g}" for k, v in fd.items() if k != "tau" and v is not None]
        label = f"FDAT (force scale {ns.force_scale:.3g}, {', '.join(parts)})"
        out.append(Controller("fdat", label, "fdat", cfg, model, source="server FDAT"))
    if ns.fdat_default:
        cfg = {**fdat_task, **FDAT_DEFAULT}
        out.append(
            Controller(
                "fdat-default",
                "FDAT (defaults: reward weights, force scale 1)",
                "fdat",
                cfg,
                model,
                source="server FDAT",
            )
        )
    if ns.zero:
        cfg = {**fdat_task, "force_scale": float(base.get("force_scale", 1.0))}
        out.append(Controller("zero", "zero excitation (passive spine)", "zero", cfg, model, source="constant 0"))
    return out


def run_cli(ns: argparse.Namespace) -> int:
    """``artisynth-rl evaluate``."""
    from .policy import command_line
    from .server import launch_server

    def fail(msg: str) -> int:
        print(f"artisynth-rl evaluate: error: {msg}", file=sys.stderr)
        return 2

    if not (ns.policy or ns.fdat or ns.fdat_default or ns.zero):
        return fail("give --policy, --fdat or both")
    if ns.trials < 1 or ns.steps < 1 or ns.state_every < 0:
        return fail("--trials and --steps must be at least 1, --state-every at least 0")
    try:
        controllers = _controllers(ns, ns.steps)
    except (OSError, ValueError) as e:
        return fail(str(e))
    out_dir = Path(ns.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    command = command_line()
    with ExitStack() as stack:
        urls = list(ns.server_url)
        if not urls:
            server = stack.enter_context(launch_server())
            urls = [server.url]
            _log(f"started a server at {server.url}")
        for c in controllers:
            if c.policy is not None and not c.policy.check_model(urls[0], ns.token):
                _log(f"warning: the server's {c.model} model differs from the one {c.source} was trained on (hash)")
        _log(
            f"evaluating {', '.join(c.name for c in controllers)}: {ns.trials} trials x {ns.steps} samples, "
            f"seeds {ns.seed}..{ns.seed + ns.trials - 1}"
        )
        ev = evaluate(
            controllers,
            urls,
            trials=ns.trials,
            steps=ns.steps,
            seed=ns.seed,
            state_every=ns.state_every,
            out_dir=out_dir,
            token=ns.token,
            torch_threads=ns.torch_threads,
            settings={"machine": {"load_average_start": [round(x, 2) for x in os.getloadavg()]}},
        )
    paths = write_results(ev, out_dir, command)
    if ns.example and ev.trials_file is not None:
        paths["example"] = write_example(
            ev.trials_file,
            Path(ns.example),
            [i - 1 for i in ns.example_trials],
            ns.example_every,
            ns.example_controllers,
        )
    if ev.trials_file is not None:
        paths["trials"] = ev.trials_file
    print(markdown_table(ev))
    for name, p in paths.items():
        print(f"{name}: {p} ({p.stat().st_size / 1024:.0f} KiB)")
    return 0
