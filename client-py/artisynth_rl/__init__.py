"""ArtiSynth-RL client: Gymnasium environments whose simulations run on an ArtiSynth-RL server.

>>> import gymnasium as gym, artisynth_rl
>>> env = gym.make("artisynth_rl/LumbarSpine-v1", base_url="http://127.0.0.1:8080")  # doctest: +SKIP

``LumbarSpine-v1`` is the paper's task as the server runs it by default; ``LumbarSpine-v0`` is the
earlier task (MyoTorso strength, +-30 degree targets, the literal tracking scale: ``TASK_V0``).
>>> envs = gym.make_vec("artisynth_rl/Point2Point-v0", num_envs=16,
...                     vectorization_mode="vector_entry_point")  # doctest: +SKIP

``artisynth_rl.sb3`` (stable-baselines3 ``VecEnv`` adapter) needs the ``train`` extra and is
imported on first use of :class:`ArtiSynthVecEnv`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from gymnasium.envs.registration import register, registry

from .base import DEFAULT_URL, ArtiSynthBase, default_url, reward_from_terms
from .envs import (
    POINT2POINT,
    SPINE,
    TASK_V0,
    Point2PointEnv,
    Point2PointVectorEnv,
    SpineEnv,
    SpineEnvV0,
    SpineVectorEnv,
    task_config,
)
from .errors import (
    ArtiSynthError,
    BadRequestError,
    InvalidRequestError,
    NotFoundError,
    PayloadTooLargeError,
    ProtocolError,
    ServerDiedError,
    ServerError,
    ServerUnavailableError,
    TooManyEnvsError,
    UnauthorizedError,
)
from .server import LaunchedServer, find_server_binary, launch_server
from .vector import ArtiSynthVectorEnv, StepBatch
from .wrappers import SymmetricActions

if TYPE_CHECKING:
    from .sb3 import ArtiSynthVecEnv

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_URL",
    "POINT2POINT",
    "SPINE",
    "TASK_V0",
    "ArtiSynthBase",
    "ArtiSynthError",
    "ArtiSynthVecEnv",
    "ArtiSynthVectorEnv",
    "BadRequestError",
    "InvalidRequestError",
    "LaunchedServer",
    "NotFoundError",
    "PayloadTooLargeError",
    "Point2PointEnv",
    "Point2PointVectorEnv",
    "ProtocolError",
    "ServerDiedError",
    "ServerError",
    "ServerUnavailableError",
    "SpineEnv",
    "SpineEnvV0",
    "SpineVectorEnv",
    "StepBatch",
    "SymmetricActions",
    "TooManyEnvsError",
    "UnauthorizedError",
    "default_url",
    "find_server_binary",
    "launch_server",
    "reward_from_terms",
    "task_config",
]

#: Gymnasium ids this package registers (``LumbarSpine-v1`` is the default task).
ENV_IDS = ("artisynth_rl/LumbarSpine-v1", "artisynth_rl/Point2Point-v0", "artisynth_rl/LumbarSpine-v0")


def _register() -> None:
    for env_id, entry, vector_entry in (
        (ENV_IDS[0], "artisynth_rl.envs:SpineEnv", "artisynth_rl.envs:make_spine_vec"),
        (ENV_IDS[1], "artisynth_rl.envs:Point2PointEnv", "artisynth_rl.envs:make_point2point_vec"),
        (ENV_IDS[2], "artisynth_rl.envs:SpineEnvV0", "artisynth_rl.envs:make_spine_vec_v0"),
    ):
        if env_id not in registry:
            # No max_episode_steps: the server truncates after config.max_steps (30 by default).
            register(id=env_id, entry_point=entry, vector_entry_point=vector_entry)


_register()


def __getattr__(name: str) -> Any:
    if name == "ArtiSynthVecEnv":
        from .sb3 import ArtiSynthVecEnv

        return ArtiSynthVecEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
