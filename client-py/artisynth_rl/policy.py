"""The policy file: what training writes and evaluation and the viewer read.

A policy file is a ``torch.save`` of a plain dict (it loads with ``torch.load(weights_only=True)``)::

    {
      "format": "artisynth-rl-policy", "version": 1,
      "algo": "ppo" | "sb3-ppo",
      "architecture": {"obs_dim", "act_dim", "actor_hidden", "critic_hidden", "activation", "log_std_init"},
      "state_dict": {...},                    # the Agent's weights (torch tensors)
      "obs_rms": {"mean", "var", "count", "clip", "epsilon"} | None,
      "env": {"env_id", "model", "config", "observation", "action", "symmetric_actions",
              "action_low", "action_high", "excitation_low", "excitation_high", "action_names"},
      "model": {"name", "sha256"},            # SHA-256 of the canonical JSON of GET /models/{name}
      "command": "artisynth-rl train ...",    # the training command line
      "args": {...},                          # every training argument
      "created": "2025-01-01T00:00:00+00:00", "package_version": "0.1.0",
      "stats": {...},                         # global step, wall time, last episode statistics
      "train_state": {...} | absent,          # checkpoints only: optimizer, counters, RNG states
    }

:func:`policy_metadata` gives everything of that dict but the weights and statistics, from the
training arguments and the vector env trained on.

``config`` is the effective environment configuration the server reported when training began,
so an evaluation env built from :meth:`Policy.env_kwargs` is the one trained on. The model hash
tells whether a server still serves the same model: :func:`model_sha256` over
:func:`canonical_json` (keys sorted, no spaces, UTF-8, floats as Python's shortest repr).

:meth:`Policy.act` takes raw observations (one or a batch), normalizes them with the saved
statistics, runs the actor and returns **excitations** in the server's action space ([0, 1]),
whatever action mapping training used: give them to an env made without ``symmetric_actions``.

This module imports without torch (:class:`RunningMeanStd`, the model hash, :func:`policy_metadata`),
so that the plain client and FDAT-only evaluation need none; saving and loading a file and
:class:`Policy` import torch (and :mod:`artisynth_rl.agent`) when called.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shlex
import sys
from collections.abc import Mapping, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from . import __version__
from ._http import HttpClient
from .envs import task_config
from .vector import ArtiSynthVectorEnv

if TYPE_CHECKING:
    from .agent import Agent

__all__ = [
    "FORMAT",
    "VERSION",
    "Policy",
    "PolicyFormatError",
    "RunningMeanStd",
    "canonical_json",
    "command_line",
    "fetch_model",
    "load_policy_file",
    "model_sha256",
    "policy_metadata",
    "save_policy_file",
]

#: The ``format`` value of a policy file.
FORMAT = "artisynth-rl-policy"
#: The format version this package writes and reads.
VERSION = 1


class PolicyFormatError(ValueError):
    """A file that is not a policy file of a version this package reads."""


class RunningMeanStd:
    """Running mean and variance of a stream of vectors (Chan et al.'s parallel update).

    The same statistics as gymnasium's ``NormalizeObservation`` and stable-baselines3's
    ``VecNormalize``: ``normalize(x) = clip((x - mean) / sqrt(var + epsilon), -clip, clip)``.

    Args:
        shape: Shape of one vector (``()`` for scalars such as returns).
        epsilon: Initial count (and the variance floor in :meth:`normalize`).
        clip: Bound of the normalized values.
    """

    def __init__(self, shape: tuple[int, ...] = (), epsilon: float = 1e-8, clip: float = 10.0) -> None:
        self.mean: NDArray[np.float64] = np.zeros(shape, dtype=np.float64)
        self.var: NDArray[np.float64] = np.ones(shape, dtype=np.float64)
        self.count = float(epsilon)
        self.epsilon = float(epsilon)
        self.clip = float(clip)

    def update(self, x: NDArray[Any]) -> None:
        """Add a batch ``(N, *shape)`` of samples."""
        x = np.asarray(x, dtype=np.float64)
        batch_mean = x.mean(axis=0)
        batch_var = x.var(axis=0)
        n = float(x.shape[0])
        delta = batch_mean - self.mean
        total = self.count + n
        self.mean = self.mean + delta * n / total
        m2 = self.var * self.count + batch_var * n + np.square(delta) * self.count * n / total
        self.var = m2 / total
        self.count = total

    def normalize(self, x: NDArray[Any]) -> NDArray[np.float32]:
        """``clip((x - mean) / sqrt(var + epsilon))`` as float32."""
        z = (np.asarray(x, dtype=np.float64) - self.mean) / np.sqrt(self.var + self.epsilon)
        out: NDArray[np.float32] = np.clip(z, -self.clip, self.clip).astype(np.float32)
        return out

    def to_dict(self) -> dict[str, Any]:
        """Plain lists and floats (what the policy file stores)."""
        return {
            "mean": self.mean.tolist(),
            "var": self.var.tolist(),
            "count": self.count,
            "clip": self.clip,
            "epsilon": self.epsilon,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RunningMeanStd:
        """The inverse of :meth:`to_dict`."""
        mean = np.asarray(d["mean"], dtype=np.float64)
        rms = cls(mean.shape, epsilon=float(d.get("epsilon", 1e-8)), clip=float(d.get("clip", 10.0)))
        rms.mean = mean
        rms.var = np.asarray(d["var"], dtype=np.float64)
        rms.count = float(d["count"])
        return rms


# -- the model hash -----------------------------------------------------------------------------


def canonical_json(obj: Any) -> bytes:
    """``obj`` as canonical JSON: keys sorted, no whitespace, UTF-8, no NaN (what is hashed)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False).encode()


def model_sha256(detail: Any) -> str:
    """SHA-256 (hex) of the canonical JSON of a model's ``GET /models/{name}`` answer."""
    return hashlib.sha256(canonical_json(detail)).hexdigest()


def fetch_model(base_url: str, name: str, token: str | None = None) -> tuple[dict[str, Any], str]:
    """``GET /models/{name}`` from a server, and its :func:`model_sha256`."""
    with HttpClient(base_url, token=token) as client:
        detail: dict[str, Any] = client.call("GET", f"/models/{name}")
    return detail, model_sha256(detail)


def command_line() -> str:
    """The command that started this process, as one shell-quoted line (what policy and result
    files record); ``python -m artisynth_rl.cli`` is written as ``artisynth-rl``."""
    prog = Path(sys.argv[0]).name if sys.argv else "artisynth-rl"
    if prog in ("cli.py", "__main__.py", "-m", "-c", ""):
        prog = "artisynth-rl"
    return shlex.join([prog, *sys.argv[1:]])


def policy_metadata(args: Any, envs: ArtiSynthVectorEnv, urls: Sequence[str], algo: str) -> dict[str, Any]:
    """Everything of a policy file but the weights and statistics.

    Args:
        args: The training arguments (an :class:`artisynth_rl.ppo.Args`: a dataclass with
            ``env_id``, ``observation``, ``action``, ``symmetric_actions``, ``actor_hidden``,
            ``critic_hidden``, ``log_std_init``).
        envs: The vector env trained on (its spaces and effective configuration).
        urls: Servers; the model hash is fetched from the first.
        algo: The file's ``algo`` (``ppo``, ``sb3-ppo``).
    """
    _, sha = fetch_model(urls[0], envs.model)
    box = envs.single_action_space
    exc = envs.excitation_space
    return {
        "algo": algo,
        "architecture": {
            "obs_dim": int(np.prod(envs.single_observation_space.shape)),
            "act_dim": int(np.prod(box.shape)),
            "actor_hidden": list(args.actor_hidden),
            "critic_hidden": list(args.critic_hidden),
            "activation": "tanh",
            "log_std_init": args.log_std_init,
        },
        "env": {
            "env_id": "artisynth_rl/" + args.env_id,
            "model": envs.model,
            "config": envs.config,
            "observation": envs.config.get("observation", args.observation),
            "action": envs.config.get("action", args.action),
            "symmetric_actions": bool(args.symmetric_actions),
            "action_low": box.low.tolist(),
            "action_high": box.high.tolist(),
            "excitation_low": exc.low.tolist(),
            "excitation_high": exc.high.tolist(),
        },
        "model": {"name": envs.model, "sha256": sha},
        "command": command_line(),
        "args": dataclasses.asdict(args),
    }


# -- save and load ------------------------------------------------------------------------------


def save_policy_file(path: str | os.PathLike[str], data: Mapping[str, Any]) -> Path:
    """Write a policy file atomically (a temporary file renamed over ``path``).

    ``data`` holds every key of the module docstring but ``format``, ``version``, ``created``
    and ``package_version``, which are added here.
    """
    import torch  # lazy: the module imports without torch (see the module docstring)

    for key in ("algo", "architecture", "state_dict", "env", "model"):
        if key not in data:
            raise ValueError(f"policy data lacks {key!r}")
    out = _plain(
        {
            "format": FORMAT,
            "version": VERSION,
            "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "package_version": __version__,
            **data,
        }
    )
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    torch.save(out, tmp)
    os.replace(tmp, p)
    return p


def _plain(obj: Any) -> Any:
    """``obj`` with numpy scalars and arrays turned into Python numbers and lists (tensors kept)."""
    if isinstance(obj, Mapping):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_plain(v) for v in obj]
    if isinstance(obj, tuple):
        return tuple(_plain(v) for v in obj)
    if isinstance(obj, (np.generic, np.ndarray)):
        return obj.tolist()
    return obj


def load_policy_file(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a policy file (``weights_only``: no code is unpickled) and check its format and version."""
    import torch  # lazy: the module imports without torch

    data = torch.load(Path(path), map_location="cpu", weights_only=True)
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise PolicyFormatError(f"{path} is not an {FORMAT} file")
    if int(data.get("version", -1)) != VERSION:
        raise PolicyFormatError(f"{path} has {FORMAT} version {data.get('version')}; this package reads {VERSION}")
    return data


class Policy:
    """A trained policy for evaluation and the viewer: raw observations in, excitations out.

    Args:
        data: A policy file's contents (:func:`load_policy_file`); see also :meth:`load`.

    Attributes:
        data: Everything the file holds.
        agent: The torch :class:`~artisynth_rl.agent.Agent` (evaluation mode).
        obs_rms: The observation statistics, or ``None`` when training did not normalize.
    """

    def __init__(self, data: Mapping[str, Any]) -> None:
        # Lazy: a Policy needs torch; the rest of this module does not (the module docstring).
        import torch

        from .agent import Agent

        self.data: dict[str, Any] = dict(data)
        arch = self.data["architecture"]
        self.agent: Agent = Agent(
            int(arch["obs_dim"]),
            int(arch["act_dim"]),
            actor_hidden=tuple(int(h) for h in arch["actor_hidden"]),
            critic_hidden=tuple(int(h) for h in arch["critic_hidden"]),
            log_std_init=float(arch.get("log_std_init", -1.0)),
        )
        self.agent.load_state_dict(self.data["state_dict"])
        self.agent.eval()
        rms = self.data.get("obs_rms")
        self.obs_rms: RunningMeanStd | None = RunningMeanStd.from_dict(rms) if rms else None
        env = self.data["env"]
        self._low = np.asarray(env["action_low"], dtype=np.float32)
        self._high = np.asarray(env["action_high"], dtype=np.float32)
        self._exc_low = np.asarray(env["excitation_low"], dtype=np.float32)
        self._exc_high = np.asarray(env["excitation_high"], dtype=np.float32)
        self._symmetric = bool(env["symmetric_actions"])
        self._generator = torch.Generator().manual_seed(0)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Policy:
        """Load a policy file (or a checkpoint: its training state is ignored)."""
        return cls(load_policy_file(path))

    # -- what the file says -------------------------------------------------------------------

    @property
    def env_id(self) -> str:
        """The Gymnasium id trained on (``artisynth_rl/LumbarSpine-v0``)."""
        return str(self.data["env"]["env_id"])

    @property
    def model_name(self) -> str:
        """The server model (``lumbar-spine``)."""
        return str(self.data["model"]["name"])

    @property
    def model_hash(self) -> str:
        """SHA-256 of the model's JSON when training began."""
        return str(self.data["model"]["sha256"])

    @property
    def config(self) -> dict[str, Any]:
        """The effective environment configuration trained with."""
        return task_config(self.env_id, self.data["env"]["config"])

    @property
    def observation_mode(self) -> str:
        """``paper`` or ``full``."""
        return str(self.data["env"]["observation"])

    @property
    def action_mode(self) -> str:
        """``muscles``, ``groups`` or ``spans``."""
        return str(self.data["env"]["action"])

    @property
    def command(self) -> str:
        """The training command line."""
        return str(self.data.get("command", ""))

    def env_kwargs(self, **config_overrides: Any) -> dict[str, Any]:
        """``model`` and ``config`` for an env like the training one (with overrides such as ``max_steps``).

        The env must take excitations (no ``symmetric_actions``): that is what :meth:`act` returns.
        """
        return {"model": self.model_name, "config": {**self.config, **config_overrides}}

    def check_model(self, base_url: str, token: str | None = None) -> bool:
        """Whether the server at ``base_url`` serves the model this policy was trained on (same hash)."""
        _, sha = fetch_model(base_url, self.model_name, token)
        return sha == self.model_hash

    # -- acting -------------------------------------------------------------------------------

    def normalize(self, obs: NDArray[Any]) -> NDArray[np.float32]:
        """Observations as the network saw them in training."""
        o = np.asarray(obs, dtype=np.float32)
        return self.obs_rms.normalize(o) if self.obs_rms is not None else o

    def act(self, obs: NDArray[Any], deterministic: bool = True) -> NDArray[np.float32]:
        """Excitations for ``obs`` (shape ``(k,)`` or ``(N, k)``), in the server's action space.

        Args:
            obs: Raw observations from the server.
            deterministic: The Gaussian's mean (evaluation); otherwise a sample, drawn from the
                policy's own generator (seed it with :meth:`seed`).
        """
        import torch  # lazy: see __init__

        o = self.normalize(obs)
        single = o.ndim == 1
        x = torch.as_tensor(o[None] if single else o)
        with torch.no_grad():
            mean = self.agent.actor_mean(x)
            if deterministic:
                a = mean
            else:
                std = torch.exp(self.agent.actor_logstd).expand_as(mean)
                a = mean + std * torch.randn(mean.shape, generator=self._generator)
        act = np.clip(a.numpy().astype(np.float32), self._low, self._high)
        if self._symmetric:
            act = self._exc_low + (act + np.float32(1.0)) * (self._exc_high - self._exc_low) * np.float32(0.5)
        out: NDArray[np.float32] = act[0] if single else act
        return out

    def seed(self, seed: int) -> None:
        """Seed the generator of stochastic actions."""
        self._generator.manual_seed(int(seed))

    def __repr__(self) -> str:
        a = self.data["architecture"]
        return (
            f"<Policy {self.data.get('algo')} {self.model_name} obs={a['obs_dim']} act={a['act_dim']} "
            f"({self.observation_mode}/{self.action_mode})>"
        )
