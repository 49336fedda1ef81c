"""``ArtiSynthVectorEnv``: N server environments stepped with one binary batch request per step.

Each step sends the ``(N, d)`` float32 actions as raw bytes (docs/batch-encoding.md) to
``POST /batch/step`` with the server's autoreset on, and reads observations, rewards, flags and
infos back as raw arrays: no JSON on the hot path. The server resets an environment in the same
call that ends its episode (Gymnasium's ``AutoresetMode.SAME_STEP``): the returned observation is
the first of the new episode; the last one is in ``info["final_obs"]`` and the last info in
``info["final_info"]``.

The environments may be spread over several servers (one URL each: a pool of processes on one or
many machines): environment i lives on server ``floor(i * S / N)`` (contiguous blocks), and a
step sends all S requests before reading any answer, so the servers work in parallel.

Seeding follows Gymnasium: ``reset(seed=s)`` seeds environment i with ``s + i``; a reset without
a seed (and every autoreset) goes on with each environment's random stream, so the vector env
gives the same episodes as N single envs seeded ``s + i`` and reset without a seed after each
episode.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from gymnasium.spaces import Box
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numpy.typing import NDArray

from ._http import BATCH, HttpClient, json_dumps
from .base import default_url
from .codec import Arrays, decode_arrays, step_prefix
from .errors import ArtiSynthError, NotFoundError, ProtocolError, ServerUnavailableError
from .spaces import box_from_spec, symmetric_box, to_excitation

__all__ = ["ArtiSynthVectorEnv", "StepBatch"]

Obs = NDArray[np.float32]
Act = NDArray[Any]
#: What a Gymnasium vector step returns.
StepReturn = tuple[Obs, NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]

_F4 = np.dtype("<f4")
_BOOL_FIELDS = frozenset({"success", "diverged", "terminated", "truncated"})
_INT_FIELDS = frozenset({"step", "clipped"})


def _columns(fields: Sequence[str], infos: NDArray[np.float64]) -> dict[str, NDArray[Any]]:
    """The ``(n, f)`` info rows as columns ``name -> (n,)`` in the type the JSON info has (bool,
    int or float; the float ones are views of ``infos``).

    Right after a batch the client's caches are cold and each distinct numpy call costs several
    microseconds, so the columns come from one transpose and only the bool and int ones are cast
    (both casts one code path; a cast to bool is ``column != 0``).
    """
    columns = dict(zip(fields, infos.T, strict=True))
    bools, ints = _casts(tuple(fields))
    for name in bools:
        columns[name] = columns[name].astype(np.bool_)
    for name in ints:
        columns[name] = columns[name].astype(np.int64)
    return columns


@functools.lru_cache(maxsize=64)
def _casts(fields: tuple[str, ...]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The bool and the int fields among ``fields``."""
    return tuple(f for f in fields if f in _BOOL_FIELDS), tuple(f for f in fields if f in _INT_FIELDS)


@functools.lru_cache(maxsize=64)
def _mask_key(name: str) -> str:
    """Gymnasium's name for the mask of info key ``name``."""
    return "_" + name


@dataclass
class StepBatch:
    """One vector step as arrays (what :meth:`ArtiSynthVectorEnv.step_wait_batch` returns).

    Attributes:
        observations: ``(N, k)``; for an environment that autoreset, its new episode's first one.
            Read-only (it may be a view of the response); copy it to change it.
        rewards: ``(N,)`` after :meth:`ArtiSynthVectorEnv.shape_rewards`.
        terminated: ``(N,)``.
        truncated: ``(N,)``.
        infos: Info columns ``name -> (N,)`` as the server reports them for each row.
        step_infos: Info columns of the transition just taken (the ended episode's last info for
            environments that autoreset); the rewards come from these. When no episode ended,
            the same arrays as ``infos``.
        final: Indices of the environments whose episode ended and that autoreset.
        final_observations: ``(len(final), k)`` last observations of those episodes.
    """

    observations: Obs
    rewards: NDArray[np.float64]
    terminated: NDArray[np.bool_]
    truncated: NDArray[np.bool_]
    infos: dict[str, NDArray[Any]]
    step_infos: dict[str, NDArray[Any]]
    final: NDArray[np.intp]
    final_observations: Obs


@dataclass
class _Shard:
    """The environments of one server: a contiguous block of the vector."""

    client: HttpClient
    start: int
    stop: int
    ids: NDArray[np.uint64]
    #: The step request's HTTP head, batch header and ids (the same every step), framed once.
    step_head: bytes = b""


class ArtiSynthVectorEnv(VectorEnv[Obs, Act, NDArray[Any]]):
    """N ArtiSynth-RL environments on one or several servers, one batch request per step.

    Args:
        num_envs: Number of environments.
        base_url: A server URL, or a sequence of them to spread the environments over; defaults
            to ``$ARTISYNTH_URL`` or ``http://127.0.0.1:8080``.
        model: Server model name; defaults to the class's :attr:`default_model`.
        config: Task configuration, the same for every environment.
        seed: Creation seed: environment i's stream starts from ``seed + i``.
        symmetric_actions: Actions in [-1, 1], mapped to excitations ``(a + 1) / 2``.
        token: Bearer token, if the servers require one.
        timeout: Socket timeout in seconds.
        render_mode: Must be ``None``.
        connections_per_server: Split each server's block over this many connections (contiguous
            sub-blocks, one batch request each). With 2, the server steps one half while the
            client encodes or decodes the other, which hides part of the client's time; the
            results are the same (every environment steps on its own). On two cores it did not
            pay reliably (docs/benchmarks-history.md), so the default is 1.
    """

    metadata: dict[str, Any] = {  # noqa: RUF012 (gymnasium declares it so)
        "autoreset_mode": AutoresetMode.SAME_STEP,
        "render_modes": [],
    }
    #: Model used when the constructor gets none.
    default_model: ClassVar[str | None] = None

    def __init__(
        self,
        num_envs: int = 1,
        base_url: str | Sequence[str] | None = None,
        model: str | None = None,
        config: Mapping[str, Any] | None = None,
        *,
        seed: int | None = None,
        symmetric_actions: bool = False,
        token: str | None = None,
        timeout: float = 300.0,
        render_mode: str | None = None,
        connections_per_server: int = 1,
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r} is not supported (the server does not render)")
        if int(num_envs) < 1:
            raise ValueError(f"num_envs must be at least 1, got {num_envs}")
        self.num_envs = int(num_envs)
        self.render_mode = None
        self.symmetric_actions = bool(symmetric_actions)
        urls = [base_url or default_url()] if base_url is None or isinstance(base_url, str) else list(base_url)
        if not urls:
            raise ValueError("base_url: give at least one server URL")
        if int(connections_per_server) < 1:
            raise ValueError(f"connections_per_server must be at least 1, got {connections_per_server}")
        urls = [u for u in urls for _ in range(int(connections_per_server))]
        self.model: str = model or self.default_model or ""
        self.config: dict[str, Any] = {}
        self._shards: list[_Shard] = []
        self._waiting = False
        self._distance_aliases: tuple[str, ...] = ()
        self._reset_keys: frozenset[str] = frozenset({"distance"})
        n, s_count = self.num_envs, len(urls)
        ids: list[int] = []
        spec: dict[str, Any] = {}
        try:
            for s, url in enumerate(urls):
                start, stop = s * n // s_count, (s + 1) * n // s_count
                if start == stop:
                    continue
                client = HttpClient(url, token=token, timeout=timeout)
                shard = _Shard(client, start, stop, np.zeros(0, dtype=np.uint64))
                self._shards.append(shard)
                shard_ids = []
                for i in range(start, stop):
                    body: dict[str, Any] = {}
                    if model or self.default_model:
                        body["model"] = model or self.default_model
                    if seed is not None:
                        body["seed"] = int(seed) + i
                    if config:
                        body["config"] = dict(config)
                    created = client.call("POST", "/envs", body)
                    shard_ids.append(int(created["id"]))
                    shard.ids = np.asarray(shard_ids, dtype=np.uint64)  # so a failure deletes it
                    if not spec:
                        spec = created
                    elif created["observation_space"] != spec["observation_space"] or (
                        created["action_space"] != spec["action_space"]
                    ):
                        first = self._shards[0].client.base_url
                        raise ProtocolError(f"server {url} declared other spaces than {first}")
                ids.extend(shard_ids)
        except BaseException:
            self._delete_all()
            raise
        self.env_ids: list[int] = ids
        self.model = str(spec.get("model", self.model))
        self.config = dict(spec.get("config") or {})
        #: Names of the action elements (muscles, or ``GROUP_side``), if the server reports them.
        self.action_names: list[str] = [str(x) for x in spec.get("action_names") or []]
        #: For each fascicle, the action element that drives it, if the server reports it.
        self.action_of: list[int] = [int(x) for x in spec.get("action_of") or []]
        self.single_observation_space: Box = box_from_spec(spec["observation_space"], "observation_space")
        self.excitation_space: Box = box_from_spec(spec["action_space"], "action_space")
        self.single_action_space: Box = (
            symmetric_box(self.excitation_space) if self.symmetric_actions else self.excitation_space
        )
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)
        self._obs_dim = int(np.prod(self.single_observation_space.shape))
        self._act_shape = (n, *self.single_action_space.shape)
        self._last_obs: Obs = np.zeros((n, self._obs_dim), dtype=np.float32)
        #: All true, copied for the masks of a step's info keys.
        self._everyone = np.ones(n, dtype=bool)
        for shard in self._shards:
            shard.step_head = self._frame_step(shard)

    # -- properties ---------------------------------------------------------------------------

    @property
    def base_urls(self) -> list[str]:
        """The servers, one per block of environments (a server once per connection to it)."""
        return [s.client.base_url for s in self._shards]

    @property
    def env_locations(self) -> list[tuple[str, int]]:
        """Environment i's server URL and its id on that server, in vector order."""
        return [(s.client.base_url, int(e)) for s in self._shards for e in s.ids]

    # -- reset --------------------------------------------------------------------------------

    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[Obs, dict[str, Any]]:
        """Reset the environments; ``seed`` (int) seeds environment i with ``seed + i``.

        ``seed`` may also be a sequence of N seeds (``None`` entries go on with their stream).
        ``options["reset_mask"]`` (N bools) resets only those environments (the others keep
        their last observation); any other option (``target``) is passed to every reset
        environment.
        """
        self._check_idle()
        n = self.num_envs
        seeds: list[int | None]
        if seed is None:
            seeds = [None] * n
        elif isinstance(seed, (int, np.integer)):
            super().reset(seed=int(seed))
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = [None if x is None else int(x) for x in seed]
            if len(seeds) != n:
                raise ValueError(f"seed: expected {n} seeds, got {len(seeds)}")
        opts = dict(options or {})
        mask_opt = opts.pop("reset_mask", None)
        if mask_opt is None:
            mask = np.ones(n, dtype=bool)
        else:
            mask = np.asarray(mask_opt, dtype=bool)
            if mask.shape != (n,):
                raise ValueError(f"options['reset_mask'] must have shape ({n},), got {mask.shape}")
        per_env: list[tuple[int, dict[str, Any]]] = []
        obs = self._last_obs.copy()
        if opts:  # options the batch route does not take: one reset call each
            for shard in self._shards:
                for j, i in enumerate(range(shard.start, shard.stop)):
                    if not mask[i]:
                        continue
                    body: dict[str, Any] = {"options": opts}
                    if seeds[i] is not None:
                        body["seed"] = seeds[i]
                    r = shard.client.call("POST", f"/envs/{int(shard.ids[j])}/reset", body)
                    obs[i] = np.asarray(r["observation"], dtype=np.float32)
                    per_env.append((i, r.get("info") or {}))
        else:
            sent: list[tuple[_Shard, list[int]]] = []
            try:
                for shard in self._shards:
                    rows = [i for i in range(shard.start, shard.stop) if mask[i]]
                    if not rows:
                        continue
                    body = {"ids": [int(shard.ids[i - shard.start]) for i in rows]}
                    if any(seeds[i] is not None for i in rows):
                        body["seeds"] = [seeds[i] for i in rows]
                    shard.client.send("POST", "/batch/reset", json_dumps(body))
                    sent.append((shard, rows))
            except BaseException:
                for shard, _ in sent:
                    shard.client.close()
                raise
            error: BaseException | None = None
            for shard, rows in sent:
                try:
                    r = shard.client.parse_json("POST", "/batch/reset", shard.client.receive())
                except ArtiSynthError as e:
                    error = error or e
                    continue
                observations = np.asarray(r["observations"], dtype=np.float32).reshape(len(rows), self._obs_dim)
                infos = r.get("infos") or [{} for _ in rows]
                for k, i in enumerate(rows):
                    obs[i] = observations[k]
                    per_env.append((i, infos[k] or {}))
            if error is not None:
                raise error
        if not self._distance_aliases and per_env:
            self._distance_aliases = tuple(k for k in ("distance_deg", "distance_m") if k in per_env[0][1])
            self._reset_keys = frozenset({"distance", *self._distance_aliases})
        self._last_obs = obs
        return obs.copy(), _merge_infos(n, per_env)

    # -- step ---------------------------------------------------------------------------------

    def step(self, actions: Act) -> StepReturn:
        """Step every environment with ``actions`` (shape ``(N, d)``); autoreset in the same step."""
        self.step_async(actions)
        return self.step_wait()

    def step_async(self, actions: Act) -> None:
        """Send the step requests (to every server) without waiting for the answers."""
        self._check_idle()
        a = np.asarray(actions, dtype=_F4)
        if a.shape != self._act_shape:
            raise ValueError(f"actions have shape {a.shape}, expected {self._act_shape} (num_envs, action size)")
        if self.symmetric_actions:
            a = np.asarray(to_excitation(a, self.excitation_space), dtype=_F4)
        sent: list[_Shard] = []
        one = len(self._shards) == 1
        try:
            for shard in self._shards:
                rows = (a if one else a[shard.start : shard.stop]).tobytes()  # float32, row-major
                shard.client.send_parts("POST", (shard.step_head, rows))
                sent.append(shard)
        except BaseException:
            for shard in sent:  # their answers would be out of step with the next request
                shard.client.close()
            raise
        self._waiting = True

    def _frame_step(self, shard: _Shard) -> bytes:
        """The HTTP head, batch header and ids of ``shard``'s step requests (docs/batch-encoding.md)."""
        prefix = step_prefix(shard.ids, self._act_shape[1], autoreset=True)
        length = len(prefix) + 4 * len(shard.ids) * self._act_shape[1]
        return shard.client.head("POST", "/batch/step", length, content_type=BATCH, accept=BATCH) + prefix

    def step_wait_batch(self) -> StepBatch:
        """Read the answers to :meth:`step_async` as arrays."""
        if not self._waiting:
            raise RuntimeError("step_wait called without step_async")
        self._waiting = False
        results: list[tuple[_Shard, Arrays]] = []
        error: BaseException | None = None
        one = len(self._shards) == 1
        for shard in self._shards:
            try:
                resp = shard.client.receive()
                if resp.status >= 400:
                    raise shard.client.error("POST", "/batch/step", resp)
                if not resp.content_type.startswith(BATCH):
                    raise ProtocolError(f"POST /batch/step answered {resp.content_type!r}, expected {BATCH!r}")
                # One server: its decoded arrays are handed on as they are (views of one copy of
                # the body); several: they are views of the body, copied into the vector's arrays.
                results.append((shard, decode_arrays(resp.body, copy=one)))
            except ArtiSynthError as e:
                error = error or e
        if error is not None:
            raise error
        batch = _concat(results, self.num_envs, self._obs_dim)
        for alias in self._distance_aliases:
            batch.infos[alias] = batch.infos["distance"]
            batch.step_infos[alias] = batch.step_infos["distance"]
        batch.rewards = np.asarray(self.shape_rewards(batch.rewards, batch.step_infos), dtype=np.float64)
        self._last_obs = batch.observations
        return batch

    def step_wait(self) -> StepReturn:
        """Read the answers to :meth:`step_async` in Gymnasium's form."""
        b = self.step_wait_batch()
        n = self.num_envs
        everyone = self._everyone.copy()
        if b.final.size:
            ended = np.zeros(n, dtype=bool)
            ended[b.final] = True
            # As in SyncVectorEnv's same-step mode, an environment that autoreset shows its
            # reset's info (the server reports its distance) and not the step-only keys.
            step_only = ~ended
        else:  # no episode ended (the usual step): every key is everyone's
            step_only = everyone
        infos: dict[str, Any] = {}
        for name, col in b.infos.items():
            infos[name] = col
            infos[_mask_key(name)] = everyone if name in self._reset_keys else step_only
        if b.final.size:
            final_obs = np.full(n, None, dtype=object)
            for j, i in enumerate(b.final):
                final_obs[i] = b.final_observations[j]
            final_info: dict[str, Any] = {}
            for name, col in b.step_infos.items():
                final_info[name] = np.where(ended, col, np.zeros_like(col))
                final_info["_" + name] = ended
            infos["final_obs"] = final_obs
            infos["_final_obs"] = ended
            infos["final_info"] = final_info
            infos["_final_info"] = ended
        return b.observations.copy(), b.rewards, b.terminated, b.truncated, infos

    def shape_rewards(self, rewards: NDArray[np.float64], infos: dict[str, NDArray[Any]]) -> NDArray[np.float64]:
        """The rewards :meth:`step` returns; override to shape them from the info terms.

        Args:
            rewards: The server's ``(N,)`` rewards.
            infos: The info columns of the transitions just taken (``phi_u``, ``phi_d``,
                ``phi_r``, ``bonus``, ``distance``, ...; the last info of an ended episode).
        """
        return rewards

    # -- teardown -----------------------------------------------------------------------------

    def close_extras(self, **kwargs: Any) -> None:
        """Delete the server environments and close the connections."""
        self._delete_all()

    def _delete_all(self) -> None:
        for shard in self._shards:
            client = shard.client
            if self._waiting or client.in_flight:
                # Drop an unread answer (also one cut short by a signal, e.g. SIGTERM mid-step).
                client.close()
            for env_id in shard.ids.tolist():
                with contextlib.suppress(NotFoundError, ServerUnavailableError):
                    client.call("DELETE", f"/envs/{int(env_id)}")
            client.close()
        self._waiting = False
        self._shards = []

    def _check_idle(self) -> None:
        if self.closed:
            raise RuntimeError("the vector env is closed")
        if self._waiting:
            raise RuntimeError("a step is in flight: call step_wait() first")

    def __repr__(self) -> str:
        return f"<{type(self).__name__} num_envs={self.num_envs} model={self.model!r} servers={self.base_urls}>"


def _concat(results: list[tuple[_Shard, Arrays]], n: int, k: int) -> StepBatch:
    """Put the per-server results together in vector order, as typed info columns."""
    if len(results) == 1:  # decoded with copy=True: the arrays are the vector's own
        lay, obs, rewards, flags, rows, final_obs, final_infos = results[0][1]
        obs.flags.writeable = False  # also the vector's last observations (StepBatch's contract)
        infos = _columns(lay.fields, rows)
        if lay.final.size:
            step_arr = rows.copy()
            step_arr[lay.final] = final_infos
            step_infos = _columns(lay.fields, step_arr)
        else:  # no episode ended: the transitions' infos are the rows' infos
            step_infos = dict(infos)
        return StepBatch(
            observations=obs,
            rewards=rewards,
            terminated=flags[:n],
            truncated=flags[n:],
            infos=infos,
            step_infos=step_infos,
            final=lay.final.copy() if lay.final.size else lay.final,
            final_observations=final_obs,
        )
    fields = results[0][1][0].fields
    for _, (lay, *_rest) in results[1:]:
        if lay.fields != fields:
            raise ProtocolError(f"servers report different info fields: {list(fields)} and {list(lay.fields)}")
    obs = np.empty((n, k), dtype=np.float32)
    rewards = np.empty(n, dtype=np.float64)
    terminated = np.empty(n, dtype=bool)
    truncated = np.empty(n, dtype=bool)
    infos_arr = np.empty((n, len(fields)), dtype=np.float64)
    finals: list[NDArray[np.intp]] = []
    final_obs_parts: list[Obs] = []
    for shard, (lay, s_obs, s_rewards, s_flags, s_infos, s_final_obs, _) in results:
        sl = slice(shard.start, shard.stop)
        m = shard.stop - shard.start
        obs[sl] = s_obs
        rewards[sl] = s_rewards
        terminated[sl] = s_flags[:m]
        truncated[sl] = s_flags[m:]
        infos_arr[sl] = s_infos
        if lay.final.size:
            finals.append(lay.final + shard.start)
            final_obs_parts.append(s_final_obs)
    step_arr = infos_arr.copy()
    final = np.concatenate(finals) if finals else np.zeros(0, dtype=np.intp)
    for shard, (lay, *_rest, s_final_infos) in results:
        if lay.final.size:
            step_arr[lay.final + shard.start] = s_final_infos
    return StepBatch(
        observations=obs,
        rewards=rewards,
        terminated=terminated,
        truncated=truncated,
        infos=_columns(fields, infos_arr),
        step_infos=_columns(fields, step_arr),
        final=final,
        final_observations=np.concatenate(final_obs_parts) if final_obs_parts else np.zeros((0, k), dtype=np.float32),
    )


def _merge_infos(n: int, per_env: list[tuple[int, dict[str, Any]]]) -> dict[str, Any]:
    """Gymnasium's vector info: each key an ``(N,)`` array, with a ``_key`` mask of who has it."""
    out: dict[str, Any] = {}
    keys: list[str] = []
    for _, info in per_env:
        keys.extend(k for k in info if k not in keys)
    for key in keys:
        present = [(i, info[key]) for i, info in per_env if key in info]
        mask = np.zeros(n, dtype=bool)
        for i, _ in present:
            mask[i] = True
        values = [v for _, v in present]
        array: Any
        if all(isinstance(v, dict) for v in values):
            array = _merge_infos(n, [(i, v) for i, v in present])
        elif all(isinstance(v, bool) for v in values):
            array = np.zeros(n, dtype=bool)
        elif all(isinstance(v, int) and not isinstance(v, bool) for v in values):
            array = np.zeros(n, dtype=np.int64)
        elif all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            array = np.zeros(n, dtype=np.float64)
        else:
            array = np.full(n, None, dtype=object)
        if not isinstance(array, dict):
            for i, v in present:
                array[i] = np.asarray(v) if isinstance(v, list) else v
        out[key] = array
        out["_" + key] = mask
    return out
