"""The trials: controllers (a policy, FDAT, zero excitation) run on seeded target-reaching episodes.

Two runners, one set of metrics (:mod:`artisynth_rl.evaluate.metrics`):

- :func:`evaluate` is the paper's Table 1: every controller on the same ``trials`` targets, one
  :class:`~artisynth_rl.envs.SpineEnv` per controller and server, the state read back for the
  viewer's frames, FDAT's solve times, each target's holdability;
- :func:`evaluate_policy` is the quick held-out measurement of training (``eval.json``, DAgger's
  per-iteration rows): a policy on ``episodes`` targets at once, one batch request per step.

Both measure ``error_t`` and ``error_e`` on the fascicle excitations the server applied, spread
from the actions by the server's own ``action_of`` map (``POST /envs``).

This module imports without torch (FDAT and zero excitation need none); timing a policy imports
it when called.
"""

from __future__ import annotations

import math
import os
import queue
import shutil
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._http import HttpClient, json_dumps
from ..envs import SpineEnv
from ..errors import ProtocolError
from ..policy import Policy
from ..vector import ArtiSynthVectorEnv
from .metrics import breakdown, error_c, error_e, error_t, fascicle_excitations, norms, step_norms, summarize

__all__ = [
    "FDAT_DEFAULT",
    "FDAT_RECOMMENDED",
    "Controller",
    "Evaluation",
    "Trial",
    "action_map",
    "evaluate",
    "evaluate_policy",
    "fdat_step",
    "holdable_summary",
    "round_state",
    "run_trial",
    "spread_index",
    "time_actor",
    "time_policy",
    "write_trials_json",
]

Float = NDArray[np.float64]

#: FDAT as the project recommends it for tracking: task v1's (the task's strength, force scale 1,
#: the default tau and approach time and the reward's own weights at the degree scale; sim/tests/fdat_tracking.rs).
#: The one set of FDAT settings of the package: ``evaluate
#: --fdat`` runs it and ``imitate`` learns from it (``imitate.FDAT_EXPERT`` is its ``fdat`` part).
FDAT_RECOMMENDED: dict[str, Any] = {
    "force_scale": 1.0,
    "fdat": {"tau": 0.03, "approach_time": 0.4, "w_u": None, "w_d": 1e-3, "w_r": 1e-2},
}
#: FDAT with the server's defaults: the reward's weights and the task's strength.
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
    """For each muscle, the action element that drives it, rebuilt from the names.

    ``muscles`` mode: the action names are the muscle names. ``groups`` mode: ``GROUP_side``
    (``r``, ``l``, ``c``) or ``GROUP``. The evaluators do not use it: they take the server's
    ``action_of`` (:func:`action_map`); it stays for callers and as a cross-check of that map.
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


def action_map(env: SpineEnv | ArtiSynthVectorEnv, n_muscles: int | None = None) -> NDArray[np.intp]:
    """The server's ``action_of`` of ``env``: for each fascicle, the action element that drives it.

    Raises:
        ProtocolError: when the server did not report it (a server older than this client) or
            reported one that does not fit the action space or ``n_muscles``.
    """
    of = np.asarray(env.action_of, dtype=np.intp)
    act_dim = int(np.prod(env.excitation_space.shape))
    if of.size == 0:
        raise ProtocolError("the server reports no action_of (the action of each fascicle): update the server")
    if (n_muscles is not None and of.size != n_muscles) or of.min() < 0 or of.max() >= act_dim:
        raise ProtocolError(
            f"action_of of {of.size} entries in [{of.min()}, {of.max()}] does not fit {act_dim} actions"
        )
    return of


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
    action_of = action_map(env, len(muscles)) if ctrl.kind in ("policy", "zero") else None
    low = np.asarray(env.excitation_space.low, dtype=np.float64)
    high = np.asarray(env.excitation_space.high, dtype=np.float64)
    if record:
        frames.append(_dumps(_frame(state0, episode, reset_info, None, False, False, None, None)))
    dist, exc, act, rew, obs_seen, solve, qp, iters = [], [], [], [], [], [], [], []
    diverged = False
    for t in range(steps):
        fdat: dict[str, Any] | None = None
        if ctrl.kind == "policy":
            assert ctrl.policy is not None and action_of is not None
            obs_seen.append(np.asarray(obs, dtype=np.float64))
            a = np.asarray(ctrl.policy.act(obs, deterministic=True), dtype=np.float32)
            obs, reward, terminated, truncated, info = env.step(a)
            sent = a.astype(np.float64)
            applied = fascicle_excitations(sent, action_of, low, high)
        elif ctrl.kind == "zero":
            assert action_of is not None
            a = np.zeros(act_dim, dtype=np.float32)
            obs, reward, terminated, truncated, info = env.step(a)
            sent = a.astype(np.float64)
            applied = fascicle_excitations(sent, action_of, low, high)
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
    import torch  # lazy: only a policy needs torch (the module docstring)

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
    import torch  # lazy: only a policy needs torch (the module docstring)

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


# -- trials.json -----------------------------------------------------------------------------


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


# -- the held-out evaluation of training --------------------------------------------------------


def evaluate_policy(
    act: Callable[[NDArray[np.float32]], NDArray[Any]],
    base_url: str | Sequence[str],
    model: str,
    config: Mapping[str, Any],
    episodes: int = 20,
    seed: int = 1_000_000,
    max_steps: int = 100,
    terminate_on_success: bool = False,
) -> dict[str, Any]:
    """Run ``episodes`` held-out episodes in parallel (episode i seeded ``seed + i``) and measure them.

    Args:
        act: ``act(obs) -> excitations`` for a batch (e.g. :meth:`Policy.act`).
        base_url: Server(s).
        model: Server model.
        config: Environment configuration (``max_steps`` and ``terminate_on_success`` are set here).
        episodes: Number of episodes (one environment each).
        seed: Seed of the first episode.
        max_steps: Episode length.
        terminate_on_success: End an episode when it reaches the target.

    Returns:
        ``distance_mean`` (``error_c``: over every step of every episode), ``distance_final_mean``,
        ``_std`` and ``_median`` (at the last step), ``success_rate`` (episodes whose distance fell
        under the threshold at some step), ``return_mean``, ``error_t`` and ``error_e`` (the
        metrics of :mod:`~artisynth_rl.evaluate.metrics` on the applied fascicle excitations, as
        :func:`evaluate` computes them; NaN without samples), ``distance_final`` (per episode);
        distances in the task unit (degrees or metres).
    """
    cfg = {**config, "max_steps": int(max_steps), "terminate_on_success": bool(terminate_on_success)}
    env = ArtiSynthVectorEnv(episodes, base_url, model, cfg, seed=seed)
    try:
        action_of = action_map(env)
        low, high = env.single_action_space.low, env.single_action_space.high
        obs, _ = env.reset(seed=seed)
        n = episodes
        alive = np.ones(n, dtype=bool)
        success = np.zeros(n, dtype=bool)
        returns = np.zeros(n)
        final = np.full(n, np.nan)
        distances: list[list[float]] = [[] for _ in range(n)]
        excitations: list[list[Float]] = [[] for _ in range(n)]
        for _t in range(max_steps):
            a = np.clip(np.asarray(act(obs), dtype=np.float32), low, high)
            env.step_async(a)
            b = env.step_wait_batch()
            d = b.step_infos["distance"]
            applied = fascicle_excitations(a, action_of, low, high)
            live = np.flatnonzero(alive)
            for i in live.tolist():
                distances[i].append(float(d[i]))
                excitations[i].append(applied[i])
            returns[live] += b.rewards[live]
            success[live] |= b.step_infos["success"][live]
            ended = live[(b.terminated | b.truncated)[live]]
            final[ended] = d[ended]
            alive[ended] = False
            obs = b.observations
            if not alive.any():
                break
        final[alive] = d[alive]
    finally:
        env.close()
    exc = [np.asarray(x, dtype=np.float64).reshape(len(x), action_of.size) for x in excitations]
    return {
        "episodes": n,
        "seed": seed,
        "max_steps": max_steps,
        "distance_mean": error_c(distances).mean,
        "distance_final_mean": float(np.mean(final)),
        "distance_final_std": float(np.std(final)),
        "distance_final_median": float(np.median(final)),
        "success_rate": float(success.mean()),
        "return_mean": float(returns.mean()),
        "error_t": error_t(exc).mean,
        "error_e": error_e(exc).mean,
        "distance_final": final.tolist(),
    }
