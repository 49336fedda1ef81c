"""Imitation of FDAT by DAgger: a policy network that learns the server's FDAT excitations.

FDAT (``POST /envs/{id}/track``) is an expert that can be asked what it would do in any state,
so the policy can be trained on the states it visits itself (DAgger, Ross et al. 2011) rather
than only on the expert's own trajectories, whose small errors a cloned policy compounds:

    for iteration i = 0, 1, ...:
        run the envs for one episode each; at every step ask FDAT for its excitations (the
        label), and apply them with probability beta_i = beta_decay ** i, else the policy's
        aggregate (observation, FDAT excitations) into the data set
        fit the actor's mean to the labels (mean squared error, Adam) on all the data so far
        measure the deterministic policy on the held-out targets

The result is an ordinary policy file (:mod:`artisynth_rl.policy`, ``algo`` ``dagger-fdat``):
``artisynth-rl evaluate`` and the viewer read it as they read a PPO policy, and ``artisynth-rl
train --init-policy`` starts PPO from it. The policy acts on the muscles (210 excitations, what
FDAT returns) with the full observation, whose activations and velocities FDAT's solution
depends on.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from ._http import HttpClient
from .agent import Agent
from .evaluate import FDAT_RECOMMENDED, evaluate_policy
from .policy import RunningMeanStd, command_line, fetch_model, save_policy_file
from .server import server_urls
from .vector import ArtiSynthVectorEnv

__all__ = [
    "FDAT_EXPERT",
    "ImitateArgs",
    "add_parser",
    "expert_probability",
    "fit_actor",
    "imitate",
    "run_cli",
]

#: FDAT as the expert: the ``fdat`` part of the project's one set of tracking settings,
#: :data:`artisynth_rl.evaluate.FDAT_RECOMMENDED` (the same object; its force scale is
#: ``--force-scale``'s default).
FDAT_EXPERT: dict[str, Any] = FDAT_RECOMMENDED["fdat"]

#: CSV columns, one row per DAgger iteration.
CSV_FIELDS = (
    "iteration",
    "expert_probability",
    "samples",
    "wall_s",
    "fit_loss",
    "train_distance_end",
    "heldout_distance_mean",
    "heldout_distance_final_mean",
    "heldout_distance_final_median",
    "heldout_error_t",
    "heldout_error_e",
)


@dataclass
class ImitateArgs:
    """What ``artisynth-rl imitate`` takes (the ``--help`` text of each option is in :func:`add_parser`)."""

    run_dir: str = "runs/dagger_fdat"
    server_url: list[str] = field(default_factory=list)
    num_servers: int = 1
    num_envs: int = 32
    iterations: int = 30
    episode_steps: int = 100
    beta_decay: float = 0.5
    force_scale: float = float(FDAT_RECOMMENDED["force_scale"])
    observation: str = "full"
    actor_hidden: tuple[int, ...] = (256, 256)
    epochs: int = 4
    minibatch_size: int = 256
    learning_rate: float = 1e-3
    seed: int = 1
    eval_episodes: int = 20
    eval_seed: int = 1_000_000
    eval_max_steps: int = 100
    track_threads: int = 4
    torch_threads: int = 1


def expert_probability(iteration: int, beta_decay: float) -> float:
    """DAgger's mixture: the probability that a step applies FDAT's excitations, ``beta_decay ** i``.

    Iteration 0 is pure behaviour cloning (the expert drives); ``beta_decay`` 0 lets the policy
    drive from iteration 1 on.
    """
    if iteration < 0:
        raise ValueError("iteration must be >= 0")
    if not 0.0 <= beta_decay <= 1.0:
        raise ValueError(f"beta_decay must be in [0, 1], got {beta_decay}")
    return 1.0 if iteration == 0 else float(beta_decay**iteration)


def fit_actor(
    actor: Any,
    inputs: NDArray[np.float32],
    labels: NDArray[np.float32],
    epochs: int,
    minibatch_size: int,
    optimizer: Any,
    generator: Any,
) -> float:
    """Fit ``actor`` (a torch module) to ``labels`` by mean squared error; returns the last epoch's mean loss."""
    x = torch.as_tensor(inputs)
    y = torch.as_tensor(labels)
    n = x.shape[0]
    last = float("nan")
    for _ in range(max(1, epochs)):
        order = torch.randperm(n, generator=generator)
        total, count = 0.0, 0
        for start in range(0, n, minibatch_size):
            idx = order[start : start + minibatch_size]
            loss = torch.mean((actor(x[idx]) - y[idx]) ** 2)
            optimizer.zero_grad()
            loss.backward()  # type: ignore[no-untyped-call]
            optimizer.step()
            total += float(loss.detach()) * idx.numel()
            count += idx.numel()
        last = total / max(count, 1)
    return last


class _Expert:
    """FDAT's excitations for many environments at once: ``POST /envs/{id}/track`` from a few threads."""

    def __init__(self, threads: int) -> None:
        self._local = threading.local()
        self._clients: list[HttpClient] = []
        self._lock = threading.Lock()
        self._pool = ThreadPoolExecutor(max(1, threads), thread_name_prefix="fdat-expert")
        self._threads = max(1, threads)

    def _client(self, url: str) -> HttpClient:
        clients: dict[str, HttpClient] | None = getattr(self._local, "clients", None)
        if clients is None:
            clients = {}
            self._local.clients = clients
        if url not in clients:
            clients[url] = HttpClient(url)
            with self._lock:
                self._clients.append(clients[url])
        return clients[url]

    def _track(self, jobs: Sequence[tuple[int, str, int]]) -> list[tuple[int, list[float]]]:
        out = []
        for i, url, env_id in jobs:
            r = self._client(url).call("POST", f"/envs/{env_id}/track")
            out.append((i, r["action"]))
        return out

    def __call__(self, envs: ArtiSynthVectorEnv, act_dim: int) -> NDArray[np.float32]:
        """FDAT's excitations for every environment of ``envs``, shape ``(N, act_dim)``."""
        jobs = [(i, url, env_id) for i, (url, env_id) in enumerate(envs.env_locations)]
        chunks = [jobs[k :: self._threads] for k in range(self._threads)]
        labels = np.zeros((envs.num_envs, act_dim), dtype=np.float32)
        for part in self._pool.map(self._track, [c for c in chunks if c]):
            for i, action in part:
                labels[i] = action
        return labels

    def close(self) -> None:
        self._pool.shutdown(wait=True)
        with self._lock:
            for c in self._clients:
                c.close()
            self._clients.clear()


def imitate(args: ImitateArgs, log: Callable[[str], None] | None = None) -> Path:
    """Run DAgger with FDAT as the expert on the lumbar spine; returns the policy file's path."""
    say = log or (lambda s: print(s, file=sys.stderr, flush=True))
    if args.observation not in ("paper", "full"):
        raise ValueError(f"observation must be paper or full, got {args.observation!r}")
    for name in ("num_envs", "iterations", "episode_steps", "epochs", "minibatch_size"):
        if int(getattr(args, name)) < 1:
            raise ValueError(f"{name} must be at least 1")
    expert_probability(0, args.beta_decay)  # validates beta_decay

    run_dir = Path(args.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "args.json").write_text(json.dumps(dataclasses.asdict(args), indent=2) + "\n")
    rng = np.random.default_rng(args.seed)
    torch.manual_seed(args.seed)
    torch.set_num_threads(max(1, args.torch_threads))
    gen = torch.Generator().manual_seed(args.seed)

    config: dict[str, Any] = {
        "observation": args.observation,
        "action": "muscles",
        "max_steps": args.episode_steps,
        "terminate_on_success": False,
        "force_scale": args.force_scale,
        "fdat": dict(FDAT_RECOMMENDED["fdat"]),
    }
    started = time.perf_counter()
    with server_urls(args.server_url, args.num_servers) as urls:
        envs = ArtiSynthVectorEnv(args.num_envs, urls, "lumbar-spine", config, seed=args.seed)
        expert = _Expert(args.track_threads)
        csv_file = (run_dir / "progress.csv").open("w", newline="")
        try:
            obs_dim = int(np.prod(envs.single_observation_space.shape))
            act_dim = int(np.prod(envs.single_action_space.shape))
            low, high = envs.single_action_space.low, envs.single_action_space.high
            agent = Agent(obs_dim, act_dim, actor_hidden=args.actor_hidden)
            optimizer = torch.optim.Adam(agent.actor_mean.parameters(), lr=args.learning_rate)
            rms = RunningMeanStd((obs_dim,))
            writer = csv.DictWriter(csv_file, fieldnames=CSV_FIELDS)
            writer.writeheader()
            data_obs: list[NDArray[np.float32]] = []
            data_act: list[NDArray[np.float32]] = []

            def act(o: NDArray[Any]) -> NDArray[np.float32]:
                with torch.no_grad():
                    m = agent.actor_mean(torch.as_tensor(rms.normalize(o))).numpy()
                out: NDArray[np.float32] = np.clip(m, low, high).astype(np.float32)
                return out

            obs, _ = envs.reset(seed=args.seed)
            for it in range(args.iterations):
                beta = expert_probability(it, args.beta_decay)
                end_distance = np.zeros(args.num_envs)  # the distance at the episode's last step
                for _t in range(args.episode_steps):
                    labels = expert(envs, act_dim)
                    data_obs.append(np.asarray(obs, dtype=np.float32).copy())
                    data_act.append(labels)
                    applied = labels.copy()
                    if beta < 1.0:
                        own = rng.random(args.num_envs) >= beta
                        if own.any():
                            applied[own] = act(obs[own])
                    envs.step_async(applied)
                    batch = envs.step_wait_batch()
                    obs = batch.observations
                    end_distance = np.asarray(batch.step_infos["distance"], dtype=np.float64)
                inputs = np.concatenate(data_obs)
                rms = RunningMeanStd((obs_dim,))
                rms.update(inputs)
                loss = fit_actor(
                    agent.actor_mean,
                    rms.normalize(inputs),
                    np.concatenate(data_act),
                    args.epochs,
                    args.minibatch_size,
                    optimizer,
                    gen,
                )
                held = evaluate_policy(
                    act,
                    urls,
                    "lumbar-spine",
                    envs.config,
                    episodes=args.eval_episodes,
                    seed=args.eval_seed,
                    max_steps=args.eval_max_steps,
                )
                row = {
                    "iteration": it,
                    "expert_probability": beta,
                    "samples": int(inputs.shape[0]),
                    "wall_s": round(time.perf_counter() - started, 2),
                    "fit_loss": loss,
                    "train_distance_end": float(np.mean(end_distance)),
                    "heldout_distance_mean": held["distance_mean"],
                    "heldout_distance_final_mean": held["distance_final_mean"],
                    "heldout_distance_final_median": held["distance_final_median"],
                    "heldout_error_t": held["error_t"],
                    "heldout_error_e": held["error_e"],
                }
                writer.writerow(row)
                csv_file.flush()
                say(
                    f"iteration {it}: beta {beta:.3g}, {inputs.shape[0]} samples, loss {loss:.3g}, "
                    f"held-out distance mean {held['distance_mean']:.3g} deg, final "
                    f"{held['distance_final_mean']:.3g} (median {held['distance_final_median']:.3g}), "
                    f"{row['wall_s']:.0f} s"
                )
            _, sha = fetch_model(urls[0], "lumbar-spine")
            exc = envs.excitation_space
            path = save_policy_file(
                run_dir / "policy.pt",
                {
                    "algo": "dagger-fdat",
                    "architecture": {
                        "obs_dim": obs_dim,
                        "act_dim": act_dim,
                        "actor_hidden": list(args.actor_hidden),
                        "critic_hidden": [64, 64],
                        "activation": "tanh",
                        "log_std_init": -1.0,
                    },
                    "state_dict": agent.state_dict(),
                    "obs_rms": rms.to_dict(),
                    "env": {
                        "env_id": "artisynth_rl/LumbarSpine-v1",
                        "model": envs.model,
                        "config": envs.config,
                        "observation": args.observation,
                        "action": "muscles",
                        "symmetric_actions": False,
                        "action_low": envs.single_action_space.low.tolist(),
                        "action_high": envs.single_action_space.high.tolist(),
                        "excitation_low": exc.low.tolist(),
                        "excitation_high": exc.high.tolist(),
                    },
                    "model": {"name": envs.model, "sha256": sha},
                    "command": command_line(),
                    "args": dataclasses.asdict(args),
                    "stats": {
                        "samples": int(sum(len(o) for o in data_obs)),
                        "wall_s": time.perf_counter() - started,
                        "iterations": args.iterations,
                    },
                },
            )
        finally:
            csv_file.close()
            expert.close()
            envs.close()
    return path


DESCRIPTION = """\
Train a policy on the lumbar spine by imitating FDAT (DAgger): at every step the server's FDAT
controller (POST /envs/{id}/track) labels the state with its excitations, the policy is fitted
to all labels so far, and from the second iteration on the policy drives the envs more and more
(the expert drives a step with probability BETA_DECAY ** iteration). The policy acts on the 210
muscles; FDAT runs with the project's recommended settings (tau 0.03 s, a 0.4 s approach, the
reward's w_d 1e-3 and w_r 1e-2) at --force-scale. Without --server-url a local server is started.

The run directory gets progress.csv (one row per iteration, with the held-out distances) and
policy.pt, a policy file that `artisynth-rl evaluate` reads and `artisynth-rl train
--init-policy` starts PPO from.
"""


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add the ``imitate`` subcommand to ``sub`` (an argparse subparsers object)."""
    d = ImitateArgs()
    p: argparse.ArgumentParser = sub.add_parser(
        "imitate",
        help="train a policy by imitating FDAT (DAgger with the server's tracking controller)",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--run-dir", default=d.run_dir, help=f"output directory (default: {d.run_dir})")
    p.add_argument(
        "--server-url", action="append", default=[], help="server URL (repeat for a pool); default: start one"
    )
    p.add_argument("--num-servers", type=int, default=d.num_servers, help="local servers to start without --server-url")
    p.add_argument(
        "--num-envs",
        type=int,
        default=d.num_envs,
        help=f"environments, one episode each per iteration (default: {d.num_envs})",
    )
    p.add_argument("--iterations", type=int, default=d.iterations, help=f"DAgger iterations (default: {d.iterations})")
    p.add_argument(
        "--episode-steps", type=int, default=d.episode_steps, help=f"steps per episode (default: {d.episode_steps})"
    )
    p.add_argument(
        "--beta-decay",
        type=float,
        default=d.beta_decay,
        help=f"the expert drives a step with probability BETA_DECAY ** iteration (default: {d.beta_decay})",
    )
    p.add_argument(
        "--force-scale",
        type=float,
        default=d.force_scale,
        help="a multiplier on the task's muscle strength (default: 1, the paper's)",
    )
    p.add_argument(
        "--observation", choices=["full", "paper"], default=d.observation, help="observation mode (default: full)"
    )
    p.add_argument(
        "--actor-hidden",
        type=int,
        nargs="+",
        default=list(d.actor_hidden),
        help="actor's tanh layers (default: 256 256)",
    )
    p.add_argument(
        "--epochs", type=int, default=d.epochs, help=f"passes over the data per iteration (default: {d.epochs})"
    )
    p.add_argument("--minibatch-size", type=int, default=d.minibatch_size, help=f"default: {d.minibatch_size}")
    p.add_argument("--learning-rate", type=float, default=d.learning_rate, help=f"Adam's (default: {d.learning_rate})")
    p.add_argument(
        "--seed", type=int, default=d.seed, help=f"seed of the envs, the mixture and torch (default: {d.seed})"
    )
    p.add_argument("--eval-episodes", type=int, default=d.eval_episodes, help="held-out targets measured per iteration")
    p.add_argument("--eval-seed", type=int, default=d.eval_seed, help="seed of the first held-out target")
    p.add_argument("--eval-max-steps", type=int, default=d.eval_max_steps, help="held-out episode length")
    p.add_argument("--track-threads", type=int, default=d.track_threads, help="concurrent FDAT requests")
    p.add_argument("--torch-threads", type=int, default=d.torch_threads, help="torch's intra-op threads")
    return p


def run_cli(ns: argparse.Namespace) -> int:
    """``artisynth-rl imitate``."""
    fields = {f.name for f in dataclasses.fields(ImitateArgs)}
    values = {k: v for k, v in vars(ns).items() if k in fields}
    values["actor_hidden"] = tuple(values["actor_hidden"])
    try:
        path = imitate(ImitateArgs(**values))
    except ValueError as e:
        print(f"artisynth-rl imitate: error: {e}", file=sys.stderr)
        return 2
    print(path)
    return 0
