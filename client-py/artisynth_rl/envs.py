"""The project's environments: the lumbar spine (the paper's task) and the point2point test task."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, ClassVar

from .base import ArtiSynthBase
from .vector import ArtiSynthVectorEnv

__all__ = [
    "POINT2POINT",
    "SPINE",
    "TASK_V0",
    "Point2PointEnv",
    "Point2PointVectorEnv",
    "SpineEnv",
    "SpineEnvV0",
    "SpineVectorEnv",
    "make_point2point_vec",
    "make_spine_vec",
    "make_spine_vec_v0",
    "task_config",
]

#: Server model name of the lumbar spine.
SPINE = "lumbar-spine"
#: Server model name of point2point.
POINT2POINT = "point2point"

#: Task v0 (``artisynth_rl/LumbarSpine-v0``) in the server's configuration keys: MyoTorso's muscle
#: forces (``force_scale`` multiplies them), flexion targets uniform in +-30 degrees whether they
#: can be held or not, and the literal tracking scale (distance in radians, Delta_t 1 s,
#: ArtiSynth's FDAT QP). Task v1 (``LumbarSpine-v1``, the server's defaults) has the paper's
#: strength, holdable targets in the lumbar range of motion and the degree scale (docs/model.md).
TASK_V0: dict[str, Any] = {
    "strength": "myotorso",
    "target_range": {"flexion_deg": [-30.0, 30.0], "lateral_bending_deg": [0.0, 0.0], "axial_rotation_deg": [0.0, 0.0]},
    "target_sampling": "uniform",
    "tracking_scale": "literal",
    "delta_t": 1.0,
}


def task_config(env_id: str, config: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The server configuration of task ``env_id`` with ``config``'s keys on top.

    ``LumbarSpine-v0`` fills in :data:`TASK_V0` under the given keys, so a v0 policy file's stored
    configuration (``force_scale`` included) keeps its meaning on a v1 server; every other id
    (``LumbarSpine-v1``, ``Point2Point-v0``) passes ``config`` through.
    """
    given = dict(config or {})
    if env_id.removeprefix("artisynth_rl/") == "LumbarSpine-v0":
        return {**TASK_V0, **given}
    return given


class SpineEnv(ArtiSynthBase):
    """Target reaching with the lumbar spine (docs/model.md, The task).

    Paper observation: 40 values in [-1, 1] (L1..L5 orientations and their targets); action: 210
    muscle excitations in [0, 1] (or [-1, 1] with ``symmetric_actions=True``). ``info`` has
    ``distance_deg`` besides the generic ``distance``.
    """

    default_model: ClassVar[str | None] = SPINE

    def __init__(self, base_url: str | None = None, config: dict[str, Any] | None = None, **kwargs: Any) -> None:
        kwargs.setdefault("model", SPINE)
        super().__init__(base_url, config=config, **kwargs)


class SpineEnvV0(SpineEnv):
    """Task v0 of the lumbar spine (``artisynth_rl/LumbarSpine-v0``): :data:`TASK_V0` under ``config``."""

    def __init__(self, base_url: str | None = None, config: dict[str, Any] | None = None, **kwargs: Any) -> None:
        super().__init__(base_url, config=task_config("LumbarSpine-v0", config), **kwargs)


class Point2PointEnv(ArtiSynthBase):
    """A point mass pulled by six muscles to a target point (observation 6, action 6)."""

    default_model: ClassVar[str | None] = POINT2POINT

    def __init__(self, base_url: str | None = None, config: dict[str, Any] | None = None, **kwargs: Any) -> None:
        kwargs.setdefault("model", POINT2POINT)
        super().__init__(base_url, config=config, **kwargs)


class SpineVectorEnv(ArtiSynthVectorEnv):
    """``num_envs`` lumbar-spine environments stepped with one batch request per step."""

    default_model: ClassVar[str | None] = SPINE


class Point2PointVectorEnv(ArtiSynthVectorEnv):
    """``num_envs`` point2point environments stepped with one batch request per step."""

    default_model: ClassVar[str | None] = POINT2POINT


def make_spine_vec(num_envs: int = 1, **kwargs: Any) -> SpineVectorEnv:
    """Vector entry point of ``artisynth_rl/LumbarSpine-v1`` (for ``gymnasium.make_vec``)."""
    kwargs.pop("max_episode_steps", None)  # the server truncates (config.max_steps)
    return SpineVectorEnv(num_envs, **kwargs)


def make_spine_vec_v0(num_envs: int = 1, **kwargs: Any) -> SpineVectorEnv:
    """Vector entry point of ``artisynth_rl/LumbarSpine-v0``: :data:`TASK_V0` under ``config``."""
    kwargs.pop("max_episode_steps", None)
    kwargs["config"] = task_config("LumbarSpine-v0", kwargs.get("config"))
    return SpineVectorEnv(num_envs, **kwargs)


def make_point2point_vec(num_envs: int = 1, **kwargs: Any) -> Point2PointVectorEnv:
    """Vector entry point of ``artisynth_rl/Point2Point-v0`` (for ``gymnasium.make_vec``)."""
    kwargs.pop("max_episode_steps", None)
    return Point2PointVectorEnv(num_envs, **kwargs)
