"""PPO for ArtiSynth-RL, in one file that reads top to bottom like CleanRL's ``ppo_continuous_action.py``:
the arguments, the loss with the paper's stabilizing trick, the loop.

The arguments are a dataclass whose field docstrings are the ``--help`` text (the command line is
:mod:`artisynth_rl.train`). The loss: for samples with a negative advantage the surrogate is

    clip(r, 1 - eps, 1 + beta) A

instead of the standard ``min(r A, clip(r, 1 - eps, 1 + eps) A) = max(r, 1 - eps) A``, which
falls without bound as the ratio r grows (:func:`surrogate_objective`; docs/model.md, PPO as in the paper).
``--no-trick`` (or ``--standard-clip``) gives standard clipped PPO. (For A < 0 this is Dual-clip
PPO's bound, Ye et al. 2020, with c = 1 + beta; their c = 3 gives the default beta = 2.) The
loop: the rollout on the batched vector env, GAE, the update.

The agent (separate actor and critic, a diagonal Gaussian with a learnable log-std) is
:mod:`artisynth_rl.agent`; the run directory and its logs :mod:`artisynth_rl.rundir`; the policy
file and its metadata :mod:`artisynth_rl.policy`; the held-out evaluation
:func:`artisynth_rl.evaluate.evaluate_policy` (the metrics of ``artisynth-rl evaluate``).

Actions: the Gaussian samples unbounded actions; they are clipped to the policy's action Box
before they are sent (the log-probability is that of the unclipped sample, as in CleanRL and
stable-baselines3). By default the Box is the server's excitation space [0, 1] (the paper's
setup: a zero mean is zero excitation); ``--symmetric-actions`` uses [-1, 1] mapped to
``(a + 1) / 2`` instead (what stable-baselines3 uses).

Episodes that end by the step limit (truncation) are bootstrapped: the value of the last
observation, discounted, is added to the last reward, so that the 30-step limit is not a terminal
state.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import itertools
import json
import math
import random
import sys
import textwrap
import time
from collections import deque
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray
from torch import nn

from .agent import Agent, layer_init, mlp
from .envs import task_config
from .evaluate import evaluate_policy
from .policy import (
    Policy,
    RunningMeanStd,
    load_policy_file,
    policy_metadata,
    save_policy_file,
)
from .rundir import CSV_FIELDS, RunLogger, default_run_dir, write_args
from .server import server_urls
from .vector import ArtiSynthVectorEnv

__all__ = [
    "CSV_FIELDS",
    "ENVS",
    "PRESETS",
    "Agent",
    "Args",
    "default_run_dir",
    "env_config",
    "evaluate_policy",
    "evaluate_run",
    "field_docs",
    "init_actor",
    "layer_init",
    "mlp",
    "policy_metadata",
    "resolve_args",
    "servers",
    "surrogate_objective",
    "train",
    "train_ppo",
]
# (CSV_FIELDS, default_run_dir, layer_init, mlp, policy_metadata and evaluate_policy live in their
# own modules now and stay importable from here.)

#: The run logger under its former name (:class:`artisynth_rl.rundir.RunLogger`).
_Logger = RunLogger

# -- the arguments ------------------------------------------------------------------------------

#: Gymnasium ids (without the ``artisynth_rl/`` prefix) and their server models.
ENVS = {"LumbarSpine-v1": "lumbar-spine", "LumbarSpine-v0": "lumbar-spine", "Point2Point-v0": "point2point"}


@dataclass
class Args:
    """Training arguments. The defaults are the paper's (docs/model.md, PPO as in the paper): the spine preset."""

    # -- experiment ---------------------------------------------------------------------------
    env_id: str = "LumbarSpine-v1"
    """environment: LumbarSpine-v1 (the paper's task, 210 muscles), LumbarSpine-v0 (the earlier
    task: MyoTorso strength, +-30 degree targets, literal scale) or Point2Point-v0 (6 muscles)"""
    preset: str = "auto"
    """hyper-parameter preset: paper (the defaults shown here), point2point, or auto (paper for
    LumbarSpine-v1 and -v0, point2point for Point2Point-v0); options given on the command line override it"""
    algo: str = "ppo"
    """ppo (this file, with the stabilizing trick) or sb3 (stable-baselines3's PPO through the
    project's SB3 VecEnv adapter, with the same networks and hyper-parameters where SB3 has them)"""
    seed: int = 1
    """seed of torch, numpy and the environments (environment i is seeded seed + i)"""
    total_timesteps: int = 2_000_000
    """environment steps to train for (all environments together)"""
    run_dir: str = ""
    """directory for the CSV and TensorBoard logs, checkpoints and the policy (default:
    runs/ENV-ALGO-sSEED-TIME)"""
    server_url: list[str] = field(default_factory=list)
    """server URL; give it several times for a pool of servers (environments are spread over
    them). Without it, local servers are started (see --num-servers)"""
    num_servers: int = 1
    """servers to start when no --server-url is given"""
    torch_threads: int = 1
    """torch CPU threads (the server uses the other cores)"""

    # -- environment --------------------------------------------------------------------------
    num_envs: int = 32
    """parallel environments (one batch request per step)"""
    max_steps: int = 0
    """episode length in steps before truncation (0: the server's default, the paper's k = 30)"""
    observation: str = "paper"
    """observation mode: paper (orientations and targets) or full (adds velocities, positions
    and activations: the paper's future work)"""
    action: str = "muscles"
    """action mode: muscles (one excitation per fascicle), groups (one per muscle group and
    side: coupled actions, the paper's future work) or spans (one per muscle group and the
    vertebrae its fascicles span, both sides together)"""
    env_config: str = ""
    """more environment configuration as JSON, merged last (e.g. '{"success_threshold_m": 0.03}')"""
    symmetric_actions: bool = False
    """policy actions in [-1, 1], mapped to excitations (a + 1) / 2; otherwise the policy acts
    in the excitation space [0, 1] directly. Either way actions are clipped to the Box"""

    # -- algorithm ----------------------------------------------------------------------------
    learning_rate: float = 7e-3
    """Adam learning rate (paper: 0.007)"""
    anneal_lr: bool = True
    """decay the learning rate linearly to 0"""
    num_steps: int = 32
    """steps per environment per update (paper: 32)"""
    gamma: float = 0.99
    """discount factor"""
    gae_lambda: float = 0.95
    """GAE lambda (the paper's tau)"""
    num_minibatches: int = 16
    """mini-batches per epoch (paper: 16)"""
    update_epochs: int = 4
    """epochs per update (paper: 4)"""
    norm_adv: bool = True
    """normalize advantages per mini-batch"""
    clip_coef: float = 0.2
    """PPO clip range eps"""
    anneal_clip: bool = True
    """decay the clip range linearly to 0 (as the paper decays it)"""
    trick: bool = True
    """the paper's stabilizing trick: for negative advantages the surrogate is
    clip(r, 1 - eps, 1 + beta) A, bounded as the ratio r grows. --no-trick (or --standard-clip)
    gives standard clipped PPO"""
    beta: float = 2.0
    """upper ratio bound of the trick for negative advantages, clip(r, 1 - eps, 1 + beta) A
    (the paper names no value; 2 is Dual-clip PPO's c = 3). Not decayed"""
    clip_vloss: bool = True
    """clip the value loss as PPO's reference implementation does"""
    ent_coef: float = 0.001
    """entropy bonus coefficient c_s (paper: 0.001)"""
    vf_coef: float = 0.5
    """value loss coefficient c_v (paper: 0.5)"""
    max_grad_norm: float = 0.5
    """gradient norm clip"""
    target_kl: float = 0.0
    """stop an update's epochs early when the approximate KL exceeds it (0: never)"""
    adam_eps: float = 1e-5
    """Adam epsilon"""
    actor_hidden: list[int] = field(default_factory=lambda: [32, 64, 128, 256])
    """actor hidden layers (tanh), then a linear layer to the Gaussian means (paper: 32 64 128 256)"""
    critic_hidden: list[int] = field(default_factory=lambda: [64, 64])
    """critic hidden layers (tanh) (paper: 64 64)"""
    log_std_init: float = -1.0
    """initial log standard deviation of the Gaussian (paper: -1)"""
    schedule_log_std: bool = False
    """schedule the log standard deviation instead of learning it (the paper learns it): linear
    from --log-std-init to --log-std-final over the run, exploration that narrows as the policy
    gets precise"""
    log_std_final: float = -3.0
    """the scheduled log standard deviation at the end of the run (--schedule-log-std)"""
    norm_obs: bool = True
    """normalize observations with running mean and variance (saved in the policy file)"""
    norm_reward: bool = True
    """scale rewards by the running standard deviation of the discounted return (as the paper's
    code, through VecNormalize, did)"""
    clip_obs: float = 10.0
    """bound of normalized observations"""

    # -- logging, checkpoints, evaluation -----------------------------------------------------
    checkpoint_every: int = 50
    """write a checkpoint every N updates (0: only at the end)"""
    resume: str = ""
    """resume from a checkpoint file (its arguments, unless given again here, e.g. a larger
    --total-timesteps)"""
    init_policy: str = ""
    """start the actor (its weights and observation statistics) from a policy file, e.g. one
    written by `artisynth-rl imitate`; the critic and the log-std start fresh. The file's
    observation mode, action mode and actor layers are used unless given here (they must match)"""
    critic_warmup: int = 0
    """updates at the start in which only the critic learns and the actor is held, so that a
    pre-trained actor (--init-policy) is not moved by a fresh critic's advantages"""
    bc_coef: float = 0.0
    """weight of a behaviour-cloning term that holds the actor near the --init-policy actor:
    bc_coef * mean ||mu(s) - mu_0(s)||^2 over each mini-batch's observations (mu_0 the starting
    actor's mean, frozen; 0: off; needs --init-policy)"""
    update_obs_norm: bool = True
    """update the observation statistics during training; --no-update-obs-norm keeps them as they
    start (an --init-policy's), so that fine-tuning does not change the policy's input scaling"""
    tensorboard: bool = True
    """write TensorBoard logs (torch.utils.tensorboard)"""
    progress: bool = True
    """show a progress bar"""
    eval_episodes: int = 0
    """after training, evaluate the deterministic policy on this many held-out targets (0: no)"""
    eval_seed: int = 1_000_000
    """first seed of the held-out evaluation targets (episode i uses eval_seed + i)"""
    eval_max_steps: int = 100
    """evaluation episode length (terminate_on_success is off in evaluation)"""


#: Presets: values that differ from the paper's (the dataclass defaults).
PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    "point2point": {
        "env_id": "Point2Point-v0",
        "num_envs": 16,
        "num_steps": 64,
        "num_minibatches": 8,
        "update_epochs": 10,
        "learning_rate": 3e-3,
        "max_steps": 50,
        "env_config": '{"success_threshold_m": 0.02, "target_half_extent_m": 0.05}',
        "total_timesteps": 150_000,
        "actor_hidden": [64, 64],
        "ent_coef": 0.0,
        "log_std_init": -1.0,
        "eval_max_steps": 50,
    },
}


def field_docs(cls: type = Args) -> dict[str, str]:
    """The docstring under each field of a dataclass (what ``--help`` shows)."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):  # no source (frozen app): help without the texts
        return {}
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for node, nxt in itertools.pairwise(body):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def resolve_args(given: Mapping[str, Any]) -> Args:
    """``Args`` from the preset (chosen by ``given["preset"]`` and the env) updated with ``given``."""
    env_id = str(given.get("env_id", Args.env_id)).removeprefix("artisynth_rl/")
    preset = str(given.get("preset", "auto"))
    if preset == "auto":
        preset = "point2point" if env_id == "Point2Point-v0" else "paper"
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose from {', '.join(PRESETS)} or auto")
    values = {**PRESETS[preset], **given, "env_id": env_id, "preset": preset}
    if given.get("init_policy"):
        init = load_policy_file(str(given["init_policy"]))
        values.setdefault("observation", init["env"]["observation"])
        values.setdefault("action", init["env"]["action"])
        if "actor_hidden" not in given:
            values["actor_hidden"] = [int(h) for h in init["architecture"]["actor_hidden"]]
    args = Args(**values)
    if args.env_id not in ENVS:
        raise ValueError(f"unknown env {args.env_id!r}; choose from {', '.join(ENVS)}")
    if args.algo not in ("ppo", "sb3"):
        raise ValueError(f"unknown algo {args.algo!r}; choose ppo or sb3")
    if args.observation not in ("paper", "full"):
        raise ValueError(f"observation must be paper or full, got {args.observation!r}")
    if args.action not in ("muscles", "groups", "spans"):
        raise ValueError(f"action must be muscles, groups or spans, got {args.action!r}")
    if args.init_policy and args.algo != "ppo":
        raise ValueError("--init-policy works with --algo ppo only")
    if args.init_policy and not args.norm_obs:
        raise ValueError("--init-policy needs --norm-obs (the actor was trained on normalized observations)")
    if args.critic_warmup < 0:
        raise ValueError(f"critic_warmup must be >= 0, got {args.critic_warmup}")
    if args.bc_coef < 0 or not math.isfinite(args.bc_coef):
        raise ValueError(f"bc_coef must be a finite number >= 0, got {args.bc_coef}")
    if args.bc_coef and not args.init_policy:
        raise ValueError("--bc-coef needs --init-policy (the actor it holds the policy near)")
    if (args.num_envs * args.num_steps) % args.num_minibatches:
        raise ValueError("num_envs * num_steps must be a multiple of num_minibatches")
    return args


def env_config(args: Args) -> dict[str, Any]:
    """The environment configuration the arguments ask for."""
    cfg: dict[str, Any] = {"observation": args.observation, "action": args.action}
    if args.max_steps:
        cfg["max_steps"] = args.max_steps
    if args.env_config:
        extra = json.loads(args.env_config)
        if not isinstance(extra, dict):
            raise ValueError("--env-config must be a JSON object")
        cfg.update(extra)
    return task_config(args.env_id, cfg)


@contextmanager
def servers(args: Args) -> Iterator[list[str]]:
    """The server URLs: ``--server-url`` values, or ``--num-servers`` local servers started here."""
    with server_urls(args.server_url, args.num_servers) as urls:
        yield urls


# -- the loss -----------------------------------------------------------------------------------


def surrogate_objective(
    ratio: torch.Tensor, advantages: torch.Tensor, clip_coef: float, beta: float | None
) -> torch.Tensor:
    """The per-sample PPO surrogate objective (to maximize; the policy loss is minus its mean).

    Standard clipped PPO (``beta=None``): ``min(r A, clip(r, 1 - eps, 1 + eps) A)``; for A < 0
    this is ``max(r, 1 - eps) A``, which falls without bound as r grows.

    The paper's stabilizing trick (``beta`` a number): for A < 0 use ``clip(r, 1 - eps, 1 + beta) A``
    instead, bounded below by ``(1 + beta) A``; for A >= 0 nothing changes.
    """
    clipped = torch.clamp(ratio, 1 - clip_coef, 1 + clip_coef)
    objective = torch.min(ratio * advantages, clipped * advantages)
    if beta is not None:  # the stabilizing trick: a few lines
        bounded = torch.clamp(ratio, 1 - clip_coef, 1 + beta) * advantages
        objective = torch.where(advantages < 0, bounded, objective)
    return objective


def scheduled_log_std(args: Args, iteration: int, num_iterations: int) -> float:
    """The log-std of ``--schedule-log-std`` in ``iteration`` (1-based): linear from
    ``log_std_init`` in the first to ``log_std_final`` in the last."""
    done = (iteration - 1) / max(1, num_iterations - 1)
    return args.log_std_init + done * (args.log_std_final - args.log_std_init)


def bc_penalty(mean: torch.Tensor, anchor_mean: torch.Tensor) -> torch.Tensor:
    """The behaviour-cloning term of ``--bc-coef``: ``mean ||mu(s) - mu_0(s)||^2`` over a batch,
    from the actor's means ``mean`` and the starting actor's ``anchor_mean`` (a constant) on the
    same observations."""
    return ((mean - anchor_mean.detach()) ** 2).sum(-1).mean()


# -- the loop -----------------------------------------------------------------------------------


def init_actor(agent: Agent, path: str, meta: Mapping[str, Any], clip_obs: float) -> RunningMeanStd | None:
    """Load the actor's mean network from the policy file ``path`` into ``agent``; returns its
    observation statistics (``None`` if it has none). The critic and the log-std are left as they are.

    Raises:
        ValueError: when the file's observation and action spaces, modes or actor layers differ
            from the run's (``meta``: :func:`policy_metadata`).
    """
    init = load_policy_file(path)
    mine, theirs = meta["architecture"], init["architecture"]
    for key in ("obs_dim", "act_dim", "actor_hidden"):
        if mine[key] != theirs[key]:
            raise ValueError(f"--init-policy {path}: {key} is {theirs[key]}, this run's is {mine[key]}")
    for key in ("observation", "action", "symmetric_actions"):
        if meta["env"][key] != init["env"][key]:
            raise ValueError(f"--init-policy {path}: {key} is {init['env'][key]!r}, this run's is {meta['env'][key]!r}")
    actor = {k.removeprefix("actor_mean."): v for k, v in init["state_dict"].items() if k.startswith("actor_mean.")}
    agent.actor_mean.load_state_dict(actor)
    if not init.get("obs_rms"):
        return None
    rms = RunningMeanStd.from_dict(init["obs_rms"])
    rms.clip = clip_obs
    return rms


def _rng_state() -> dict[str, Any]:
    return {
        "torch": torch.get_rng_state(),
        "numpy": json.dumps(np.random.get_state(legacy=False), default=lambda x: x.tolist()),
        "python": json.dumps(random.getstate()),
    }


def _set_rng_state(state: Mapping[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np_state = json.loads(state["numpy"])
    np.random.set_state(np_state)
    py = json.loads(state["python"])
    random.setstate((py[0], tuple(py[1]), py[2]))


def train_ppo(args: Args) -> Path:
    """This file's PPO; returns the policy file's path."""
    resume = load_policy_file(args.resume) if args.resume else None
    if resume is not None and "train_state" not in resume:
        raise ValueError(f"{args.resume} is a policy file without training state (not a checkpoint)")
    run_dir = Path(args.run_dir) if args.run_dir else default_run_dir(args)
    if resume is not None and not args.run_dir:
        run_dir = Path(resume["train_state"]["run_dir"])
    run_dir.mkdir(parents=True, exist_ok=True)
    write_args(run_dir, args)

    # Seeding (CleanRL's): python, numpy, torch, and the environments' streams.
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.set_num_threads(max(1, args.torch_threads))

    batch_size = args.num_envs * args.num_steps
    minibatch_size = batch_size // args.num_minibatches
    num_iterations = max(1, args.total_timesteps // batch_size)

    with servers(args) as urls:
        envs = ArtiSynthVectorEnv(
            args.num_envs,
            urls,
            ENVS[args.env_id],
            env_config(args),
            seed=args.seed,
            symmetric_actions=args.symmetric_actions,
        )
        logger: RunLogger | None = None
        try:
            meta = policy_metadata(args, envs, urls, "ppo")
            obs_dim = meta["architecture"]["obs_dim"]
            act_dim = meta["architecture"]["act_dim"]
            act_low = torch.as_tensor(envs.single_action_space.low)
            act_high = torch.as_tensor(envs.single_action_space.high)

            agent = Agent(obs_dim, act_dim, args.actor_hidden, args.critic_hidden, args.log_std_init)
            if args.schedule_log_std:
                agent.actor_logstd.requires_grad_(False)  # scheduled, not learned
            optimizer = torch.optim.Adam(agent.parameters(), lr=args.learning_rate, eps=args.adam_eps, foreach=True)
            obs_rms = RunningMeanStd((obs_dim,), clip=args.clip_obs)
            ret_rms = RunningMeanStd(())
            start_iteration, global_step, wall_before = 1, 0, 0.0
            if args.init_policy and resume is None:
                obs_rms = init_actor(agent, args.init_policy, meta, clip_obs=args.clip_obs) or obs_rms
            anchor: nn.Module | None = None
            if args.bc_coef:
                # The starting actor, frozen (on a resume: the checkpoint's init file again).
                initial = Agent(obs_dim, act_dim, args.actor_hidden, args.critic_hidden, args.log_std_init)
                init_actor(initial, args.init_policy, meta, clip_obs=args.clip_obs)
                anchor = initial.actor_mean.requires_grad_(False)
            if resume is not None:
                ts = resume["train_state"]
                agent.load_state_dict(resume["state_dict"])
                optimizer.load_state_dict(ts["optimizer"])
                if resume.get("obs_rms"):
                    obs_rms = RunningMeanStd.from_dict(resume["obs_rms"])
                ret_rms = RunningMeanStd.from_dict(ts["ret_rms"])
                start_iteration = int(ts["iteration"]) + 1
                global_step = int(ts["global_step"])
                wall_before = float(ts["wall_s"])
                _set_rng_state(ts["rng"])

            # Rollout storage.
            obs = torch.zeros((args.num_steps, args.num_envs, obs_dim))
            actions = torch.zeros((args.num_steps, args.num_envs, act_dim))
            logprobs = torch.zeros((args.num_steps, args.num_envs))
            rewards = torch.zeros((args.num_steps, args.num_envs))
            dones = torch.zeros((args.num_steps, args.num_envs))
            values = torch.zeros((args.num_steps, args.num_envs))

            def normalize(o: NDArray[np.float32], update: bool) -> NDArray[np.float32]:
                if not args.norm_obs:
                    return o
                if update and args.update_obs_norm:
                    obs_rms.update(o)
                return obs_rms.normalize(o)

            # Episode statistics of the environments.
            ep_return = np.zeros(args.num_envs)
            ep_length = np.zeros(args.num_envs, dtype=np.int64)
            discounted = np.zeros(args.num_envs)  # for reward scaling
            recent: deque[tuple[float, int, bool, float]] = deque(maxlen=100)

            def checkpoint(path: Path, iteration: int, stats: dict[str, Any]) -> None:
                data = {
                    **meta,
                    "state_dict": agent.state_dict(),
                    "obs_rms": obs_rms.to_dict() if args.norm_obs else None,
                    "stats": stats,
                    "train_state": {
                        "iteration": iteration,
                        "global_step": global_step,
                        "wall_s": wall_before + time.time() - start_time,
                        "optimizer": optimizer.state_dict(),
                        "ret_rms": ret_rms.to_dict(),
                        "rng": _rng_state(),
                        "run_dir": str(run_dir),
                    },
                }
                save_policy_file(path, data)

            logger = RunLogger(
                run_dir, dataclasses.asdict(args), tensorboard=args.tensorboard, append=resume is not None
            )
            # Lazy: tqdm is in the train extra only; the Ray venv (client-py[ray]: torch, no tqdm)
            # imports this module for `artisynth-rl train --help`.
            from tqdm import tqdm

            bar = tqdm(
                total=num_iterations * batch_size,
                initial=global_step,
                unit="step",
                unit_scale=True,
                disable=not args.progress,
                dynamic_ncols=True,
            )
            start_time = time.time()
            first_step = global_step
            reset_seed = args.seed + (start_iteration - 1) * 7919  # a resumed run draws new targets
            next_obs_raw, _ = envs.reset(seed=reset_seed)
            next_obs = torch.as_tensor(normalize(next_obs_raw, update=True))
            next_done = torch.zeros(args.num_envs)
            stats: dict[str, Any] = {}
            iteration = start_iteration - 1

            for iteration in range(start_iteration, num_iterations + 1):
                # Linear decay of the learning rate and the clip range.
                frac = 1.0 - (iteration - 1.0) / num_iterations
                lr_now = frac * args.learning_rate if args.anneal_lr else args.learning_rate
                optimizer.param_groups[0]["lr"] = lr_now
                clip_now = frac * args.clip_coef if args.anneal_clip else args.clip_coef
                if args.schedule_log_std:
                    with torch.no_grad():
                        agent.actor_logstd.fill_(scheduled_log_std(args, iteration, num_iterations))

                # -- rollout --
                finished: list[tuple[float, int, bool, float]] = []
                t_rollout = time.perf_counter()
                env_s = 0.0
                for step in range(args.num_steps):
                    global_step += args.num_envs
                    obs[step] = next_obs
                    dones[step] = next_done
                    with torch.no_grad():
                        action, logprob, _, value = agent.get_action_and_value(next_obs)
                        values[step] = value.flatten()
                    actions[step] = action
                    logprobs[step] = logprob
                    env_action = torch.clamp(action, act_low, act_high).numpy()

                    t_env = time.perf_counter()
                    envs.step_async(env_action)
                    b = envs.step_wait_batch()
                    env_s += time.perf_counter() - t_env
                    reward = b.rewards.copy()
                    ended = b.terminated | b.truncated
                    ep_return += reward
                    ep_length += 1
                    if args.norm_reward:
                        discounted = discounted * args.gamma + reward
                        ret_rms.update(discounted)
                        reward = reward / math.sqrt(float(ret_rms.var) + 1e-8)
                        discounted[ended] = 0.0
                    if b.final.size:
                        # Bootstrap episodes cut by the step limit from their last observation.
                        cut_rows = np.flatnonzero(b.truncated[b.final] & ~b.terminated[b.final])
                        if cut_rows.size:
                            cut = b.final[cut_rows]
                            last = torch.as_tensor(normalize(b.final_observations[cut_rows], update=False))
                            with torch.no_grad():
                                reward[cut] += args.gamma * agent.get_value(last).flatten().numpy()
                        for i in b.final.tolist():
                            finished.append(
                                (
                                    float(ep_return[i]),
                                    int(ep_length[i]),
                                    bool(b.step_infos["success"][i]),
                                    float(b.step_infos["distance"][i]),
                                )
                            )
                        ep_return[b.final] = 0.0
                        ep_length[b.final] = 0
                    rewards[step] = torch.as_tensor(reward, dtype=torch.float32)
                    next_obs = torch.as_tensor(normalize(b.observations, update=True))
                    next_done = torch.as_tensor(ended, dtype=torch.float32)

                rollout_s = time.perf_counter() - t_rollout
                t_update = time.perf_counter()

                # -- GAE --
                with torch.no_grad():
                    next_value = agent.get_value(next_obs).reshape(1, -1)
                    advantages = torch.zeros_like(rewards)
                    lastgaelam = torch.zeros(args.num_envs)
                    for t in reversed(range(args.num_steps)):
                        if t == args.num_steps - 1:
                            nextnonterminal = 1.0 - next_done
                            nextvalues = next_value
                        else:
                            nextnonterminal = 1.0 - dones[t + 1]
                            nextvalues = values[t + 1]
                        delta = rewards[t] + args.gamma * nextvalues * nextnonterminal - values[t]
                        lastgaelam = delta + args.gamma * args.gae_lambda * nextnonterminal * lastgaelam
                        advantages[t] = lastgaelam
                    returns = advantages + values

                # -- update --
                b_obs = obs.reshape((-1, obs_dim))
                b_logprobs = logprobs.reshape(-1)
                b_actions = actions.reshape((-1, act_dim))
                b_advantages = advantages.reshape(-1)
                b_returns = returns.reshape(-1)
                b_values = values.reshape(-1)

                b_anchor = None
                if anchor is not None:  # the starting actor's means, once per batch
                    with torch.no_grad():
                        b_anchor = anchor(b_obs)
                b_inds = np.arange(batch_size)
                clipfracs: list[float] = []
                pg_loss = v_loss = entropy_loss = approx_kl = torch.zeros(())
                for _epoch in range(args.update_epochs):
                    np.random.shuffle(b_inds)
                    for start in range(0, batch_size, minibatch_size):
                        mb_inds = b_inds[start : start + minibatch_size]
                        _, newlogprob, entropy, newvalue = agent.get_action_and_value(
                            b_obs[mb_inds], b_actions[mb_inds]
                        )
                        logratio = newlogprob - b_logprobs[mb_inds]
                        ratio = logratio.exp()
                        with torch.no_grad():
                            approx_kl = ((ratio - 1) - logratio).mean()
                            clipfracs.append(float(((ratio - 1.0).abs() > clip_now).float().mean()))

                        mb_advantages = b_advantages[mb_inds]
                        if args.norm_adv:
                            mb_advantages = (mb_advantages - mb_advantages.mean()) / (mb_advantages.std() + 1e-8)

                        # Policy loss: clipped surrogate, with the stabilizing trick unless --no-trick.
                        beta = args.beta if args.trick else None
                        pg_loss = -surrogate_objective(ratio, mb_advantages, clip_now, beta).mean()

                        # Value loss.
                        newvalue = newvalue.view(-1)
                        if args.clip_vloss:
                            v_loss_unclipped = (newvalue - b_returns[mb_inds]) ** 2
                            v_clipped = b_values[mb_inds] + torch.clamp(
                                newvalue - b_values[mb_inds], -clip_now, clip_now
                            )
                            v_loss_clipped = (v_clipped - b_returns[mb_inds]) ** 2
                            v_loss = 0.5 * torch.max(v_loss_unclipped, v_loss_clipped).mean()
                        else:
                            v_loss = 0.5 * ((newvalue - b_returns[mb_inds]) ** 2).mean()

                        entropy_loss = entropy.mean()
                        if iteration <= args.critic_warmup:
                            loss = v_loss * args.vf_coef  # the actor is held while the critic learns
                        else:
                            loss = pg_loss - args.ent_coef * entropy_loss + v_loss * args.vf_coef
                        if b_anchor is not None:
                            mean = agent.actor_mean(b_obs[mb_inds])
                            loss = loss + args.bc_coef * bc_penalty(mean, b_anchor[mb_inds])

                        optimizer.zero_grad()
                        loss.backward()  # type: ignore[no-untyped-call]
                        nn.utils.clip_grad_norm_(agent.parameters(), args.max_grad_norm)
                        optimizer.step()

                    if args.target_kl and float(approx_kl) > args.target_kl:
                        break

                update_s = time.perf_counter() - t_update
                y_pred, y_true = b_values.numpy(), b_returns.numpy()
                var_y = np.var(y_true)
                explained_var = np.nan if var_y == 0 else 1 - np.var(y_true - y_pred) / var_y

                # -- logging --
                recent.extend(finished)
                elapsed = time.time() - start_time
                sps = (global_step - first_step) / max(elapsed, 1e-9)
                stats = {
                    "update": iteration,
                    "global_step": global_step,
                    "wall_s": round(wall_before + elapsed, 3),
                    "episodes": len(finished),
                    "learning_rate": lr_now,
                    "clip_coef": clip_now,
                    "policy_loss": pg_loss.item(),
                    "value_loss": v_loss.item(),
                    "entropy": entropy_loss.item(),
                    "approx_kl": approx_kl.item(),
                    "clipfrac": float(np.mean(clipfracs)) if clipfracs else 0.0,
                    "explained_variance": float(explained_var),
                    "action_std": torch.exp(agent.actor_logstd).mean().item(),
                    "sps": round(sps, 1),
                    # Where this iteration's time went (docs/training.md, where the time goes):
                    # the whole rollout, the part of it waiting on the servers, GAE + update.
                    "rollout_s": round(rollout_s, 4),
                    "env_s": round(env_s, 4),
                    "update_s": round(update_s, 4),
                }
                if recent:
                    stats["episodic_return_mean"] = float(np.mean([e[0] for e in recent]))
                    stats["episodic_length_mean"] = float(np.mean([e[1] for e in recent]))
                    stats["success_rate"] = float(np.mean([e[2] for e in recent]))
                    stats["distance_end_mean"] = float(np.mean([e[3] for e in recent]))
                logger.log(stats)
                bar.update(batch_size)
                if recent:
                    bar.set_postfix(
                        ret=f"{stats['episodic_return_mean']:.3f}",
                        succ=f"{stats['success_rate']:.2f}",
                        dist=f"{stats['distance_end_mean']:.3g}",
                        refresh=False,
                    )
                if args.checkpoint_every and iteration % args.checkpoint_every == 0:
                    checkpoint(run_dir / "checkpoints" / f"update_{iteration:06d}.pt", iteration, stats)

            bar.close()
            checkpoint(run_dir / "checkpoints" / "last.pt", iteration, stats)
            policy_path = run_dir / "policy.pt"
            policy_data = {
                **meta,
                "state_dict": agent.state_dict(),
                "obs_rms": obs_rms.to_dict() if args.norm_obs else None,
                "stats": stats,
            }
            save_policy_file(policy_path, policy_data)
        finally:
            if logger is not None:
                logger.close()
            envs.close()

    print(f"policy: {policy_path}", file=sys.stderr)
    return policy_path


# -- after training -------------------------------------------------------------------------------


def evaluate_run(args: Args, policy_path: Path) -> dict[str, Any] | None:
    """The held-out evaluation of a trained policy (``--eval-episodes`` targets from ``--eval-seed``,
    ``--eval-max-steps`` steps), written to ``eval.json`` beside it; ``None`` when not asked for."""
    if not args.eval_episodes:
        return None
    policy = Policy.load(policy_path)
    with servers(args) as urls:
        result = evaluate_policy(
            policy.act,
            urls,
            policy.model_name,
            policy.config,
            episodes=args.eval_episodes,
            seed=args.eval_seed,
            max_steps=args.eval_max_steps,
        )
    (policy_path.parent / "eval.json").write_text(json.dumps(result, indent=2) + "\n")
    print(
        f"evaluation ({args.eval_episodes} held-out targets, {args.eval_max_steps} steps): "
        f"distance mean {result['distance_mean']:.4g}, final {result['distance_final_mean']:.4g} "
        f"+- {result['distance_final_std']:.3g}, success {result['success_rate']:.2f}",
        file=sys.stderr,
    )
    return result


def train(args: Args) -> Path:
    """Train with this file's PPO, then evaluate on held-out targets if asked; returns the policy's path.

    ``--algo sb3`` is trained by :func:`artisynth_rl.train.train` (what ``artisynth-rl train``
    runs), which sits above this module and :mod:`artisynth_rl.train_sb3`.
    """
    if args.algo != "ppo":
        raise ValueError(f"ppo.train trains --algo ppo; --algo {args.algo} is artisynth_rl.train.train")
    policy_path = train_ppo(args)
    evaluate_run(args, policy_path)
    return policy_path
