"""``ArtiSynthBase``: a Gymnasium environment whose simulation lives on an ArtiSynth-RL server.

The environment is created on the server when the Python object is built; its spaces are read
from the server's declaration; ``reset`` and ``step`` are one HTTP round trip each over a
persistent connection; ``close`` deletes the server environment. The task (target, reward,
termination) is computed by the server; the reward terms it reports in ``info`` (``phi_u``,
``phi_d``, ``phi_r``, ``bonus``) let a subclass compute its own reward by overriding
:meth:`ArtiSynthBase.shape_reward`, as the paper's ``ArtiSynthBase`` design intends.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any, ClassVar, SupportsFloat

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from ._http import HttpClient
from .errors import NotFoundError, ServerUnavailableError
from .spaces import box_from_spec, symmetric_box, to_excitation

__all__ = ["DEFAULT_URL", "ArtiSynthBase", "default_url", "reward_from_terms"]

#: The server address used when none is given and ``ARTISYNTH_URL`` is not set.
DEFAULT_URL = "http://127.0.0.1:8080"

#: Observations and actions are float32 arrays (typed loosely, as gymnasium's Box is).
Obs = NDArray[Any]
Act = NDArray[Any]


def default_url() -> str:
    """``$ARTISYNTH_URL`` or :data:`DEFAULT_URL`."""
    return os.environ.get("ARTISYNTH_URL") or DEFAULT_URL


def reward_from_terms(info: Mapping[str, Any], weights: Mapping[str, Any]) -> float:
    """The paper's reward ``bonus - w_u phi_u - w_d phi_d - w_r phi_r`` from a step's info terms.

    With the server's effective ``config["weights"]`` this is the reward the server reports (up
    to rounding; the server pays 0 for a diverged step).
    """
    return float(
        float(info["bonus"])
        - float(weights["w_u"]) * float(info["phi_u"])
        - float(weights["w_d"]) * float(info["phi_d"])
        - float(weights["w_r"]) * float(info["phi_r"])
    )


class ArtiSynthBase(gym.Env[Obs, Act]):
    """A server-side ArtiSynth-RL environment behind the Gymnasium 1.x API.

    Args:
        base_url: Server address (``http://host:port``); defaults to ``$ARTISYNTH_URL`` or
            :data:`DEFAULT_URL`.
        model: Server model name; defaults to the class's :attr:`default_model`.
        config: Task configuration (``max_steps``, ``weights``, ``observation``, ...); keys left
            out take the server's defaults. The effective configuration is in :attr:`config`.
        seed: Seed of the server environment's random stream at creation. ``reset(seed=...)``
            re-seeds it; ``reset()`` without a seed goes on with the stream.
        symmetric_actions: Expose the action space as [-1, 1] (what stable-baselines3
            recommends) and map it to the server's excitations in [0, 1] as ``(a + 1) / 2``.
        token: Bearer token, if the server requires one.
        timeout: Socket timeout in seconds.
        render_mode: Must be ``None`` (the server renders nothing).

    Attributes:
        env_id: The server's id of this environment (``None`` once closed).
        model: The server model name.
        config: The effective configuration the server reports.
        action_names: Names of the action elements (muscles, or ``GROUP_side``), if reported.
        action_of: For each fascicle, the index of the action element that drives it, if reported.
        excitation_space: The server's action space (excitations, [0, 1]).
        observation_space: The server's observation space (float32 Box).
        action_space: ``excitation_space``, or [-1, 1] with ``symmetric_actions``.
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 (gymnasium declares it so)
    #: Model used when the constructor gets none.
    default_model: ClassVar[str | None] = None

    def __init__(
        self,
        base_url: str | None = None,
        model: str | None = None,
        config: Mapping[str, Any] | None = None,
        *,
        seed: int | None = None,
        symmetric_actions: bool = False,
        token: str | None = None,
        timeout: float = 300.0,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r} is not supported (the server does not render)")
        self.render_mode = None
        self.env_id: int | None = None
        self.symmetric_actions = bool(symmetric_actions)
        self._client = HttpClient(base_url or default_url(), token=token, timeout=timeout)
        body: dict[str, Any] = {}
        model = model or self.default_model
        if model is not None:
            body["model"] = model
        if seed is not None:
            body["seed"] = int(seed)
        if config:
            body["config"] = dict(config)
        try:
            created = self._client.call("POST", "/envs", body)
        except BaseException:
            self._client.close()
            raise
        self.env_id = int(created["id"])
        self._path = f"/envs/{self.env_id}"
        self.model: str = str(created.get("model", model or ""))
        self.config: dict[str, Any] = dict(created.get("config") or {})
        self.action_names: list[str] = [str(x) for x in created.get("action_names") or []]
        self.action_of: list[int] = [int(x) for x in created.get("action_of") or []]
        try:
            self.observation_space = box_from_spec(created["observation_space"], "observation_space")
            self.excitation_space = box_from_spec(created["action_space"], "action_space")
        except BaseException:
            self.close()
            raise
        self.action_space = symmetric_box(self.excitation_space) if self.symmetric_actions else self.excitation_space

    # -- Gymnasium API ------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Obs, dict[str, Any]]:
        """Start an episode: ``seed`` re-seeds the server's stream; ``options`` may hold ``target``."""
        super().reset(seed=seed)
        self._check_open()
        body: dict[str, Any] = {}
        if seed is not None:
            body["seed"] = int(seed)
        if options:
            body["options"] = dict(options)
        r = self._client.call("POST", self._path + "/reset", body)
        obs = np.asarray(r["observation"], dtype=np.float32)
        info: dict[str, Any] = r.get("info") or {}
        return obs, info

    def step(self, action: Act) -> tuple[Obs, SupportsFloat, bool, bool, dict[str, Any]]:
        """One control step with ``action`` (shape of :attr:`action_space`)."""
        self._check_open()
        a = self.excitation(action)
        # float32 -> float64 is exact, and the shortest float64 text parses back to the same value,
        # so the server sees exactly the float32 action (as it does in a binary batch).
        r = self._client.call("POST", self._path + "/step", {"action": a.astype(np.float64)})
        obs = np.asarray(r["observation"], dtype=np.float32)
        info: dict[str, Any] = r.get("info") or {}
        reward = self.shape_reward(float(r["reward"]), info)
        return obs, reward, bool(r["terminated"]), bool(r["truncated"]), info

    def close(self) -> None:
        """Delete the server environment and close the connection (safe to call twice)."""
        if self.env_id is not None:
            try:
                self._client.call("DELETE", self._path)
            except (NotFoundError, ServerUnavailableError):
                pass  # already gone, or the server with it
            finally:
                self.env_id = None
        self._client.close()
        super().close()

    # -- hooks and extras ---------------------------------------------------------------------

    def shape_reward(self, reward: float, info: dict[str, Any]) -> float:
        """The reward returned by :meth:`step`; override to shape it from the info terms.

        (Not called ``compute_reward``: stable-baselines3 takes an env with that method for a
        goal-conditioned ``GoalEnv``.)

        Args:
            reward: The server's reward, ``bonus - w_u phi_u - w_d phi_d - w_r phi_r``.
            info: The step's info: ``distance``, ``phi_u``, ``phi_d``, ``phi_r``, ``bonus``,
                ``success``, ... (see :func:`reward_from_terms`).
        """
        return reward

    def excitation(self, action: Act) -> NDArray[np.float32]:
        """The float32 excitation vector sent for ``action`` (checked against the action space shape)."""
        a = np.asarray(action, dtype=np.float32)
        if a.shape != self.action_space.shape:
            raise ValueError(
                f"action has shape {a.shape}, but the action space of {type(self).__name__} "
                f"({self.model}) has shape {self.action_space.shape}"
            )
        if not np.isfinite(a).all():  # JSON has no NaN or infinity: say so here, not as a parse error
            bad = int(np.flatnonzero(~np.isfinite(a))[0])
            raise ValueError(f"action[{bad}] = {a[bad]} is not a finite number")
        return to_excitation(a, self.excitation_space) if self.symmetric_actions else a

    def _check_open(self) -> None:
        if self.env_id is None:
            raise RuntimeError(f"{type(self).__name__} is closed (its server environment was deleted)")

    @property
    def base_url(self) -> str:
        """The server address."""
        return self._client.base_url

    @property
    def client(self) -> HttpClient:
        """The HTTP client (one persistent connection) this environment uses."""
        return self._client

    def get_state(self) -> dict[str, Any]:
        """The full server-side state snapshot (``GET /envs/{id}/state``)."""
        state: dict[str, Any] = self._client.call("GET", self._path + "/state")
        return state

    def set_state(self, state: Mapping[str, Any]) -> Any:
        """Set body poses (and optionally activations) (``PUT /envs/{id}/state``)."""
        return self._client.call("PUT", self._path + "/state", dict(state))

    def hold(self) -> dict[str, Any]:
        """Whether the muscles can hold the current target at rest at all, whatever the controller
        (``GET /envs/{id}/hold``): ``holdable``, ``residual_nm`` (the least joint-moment residual
        over all activations in [0, 1]), ``worst_joint``, ``activation``. Spine models only; others
        raise :class:`~artisynth_rl.errors.ServerError` (422)."""
        h: dict[str, Any] = self._client.call("GET", self._path + "/hold")
        return h

    def describe(self) -> dict[str, Any]:
        """The server's description of this environment (``GET /envs/{id}``)."""
        d: dict[str, Any] = self._client.call("GET", self._path)
        return d

    def __repr__(self) -> str:
        return f"<{type(self).__name__} id={self.env_id} model={self.model!r} at {self.base_url}>"
