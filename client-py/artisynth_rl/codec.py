"""The binary batch encoding ``application/x-artisynth-batch`` (docs/batch-encoding.md, version 1).

Encoding a 64 x 210 batch as JSON costs more than stepping it (docs/benchmarks.md, "Peers and what
an HTTP client costs"); as raw little-endian arrays it costs a few microseconds:
``ndarray.tobytes`` one way, ``np.frombuffer`` the other.
"""

from __future__ import annotations

import struct
import sys
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._http import json_loads
from .errors import ProtocolError

__all__ = [
    "INFO_FIELDS",
    "REQUEST_MAGIC",
    "RESPONSE_MAGIC",
    "BatchResult",
    "decode_arrays",
    "decode_batch",
    "encode_batch",
    "encode_step",
    "step_prefix",
]

#: Magic of a binary step request.
REQUEST_MAGIC = b"ASB1"
#: Magic of a binary batch response.
RESPONSE_MAGIC = b"ASR1"
#: The info columns the format documents (the server names them in each response header).
INFO_FIELDS: tuple[str, ...] = (
    "distance",
    "phi_u",
    "phi_d",
    "phi_r",
    "bonus",
    "success",
    "step",
    "time",
    "clipped",
    "diverged",
)

_REQ_HEADER = struct.Struct("<4sIII")
_RESP_PREFIX = struct.Struct("<4sI")
_F4 = np.dtype("<f4")
_F8 = np.dtype("<f8")
_U8 = np.dtype("<u8")
#: The wire's little-endian arrays are the machine's own (views and plain copies suffice).
_NATIVE = sys.byteorder == "little"


@dataclass
class BatchResult:
    """A decoded batch response; rows are in request order.

    Attributes:
        observations: ``(n, k)`` float32; for an environment in ``final`` the first observation of
            its new episode.
        rewards: ``(n,)`` float64 (0 for a reset).
        terminated: ``(n,)`` bool.
        truncated: ``(n,)`` bool.
        infos: ``(n, f)`` float64, columns named by ``info_fields``.
        info_fields: Names of the info columns.
        final: Positions (in request order) of the environments whose episode ended in this call
            and were reset by autoreset.
        final_observations: ``(m, k)`` float32, the last observations of those episodes.
        final_infos: ``(m, f)`` float64, their last infos.
    """

    observations: NDArray[np.float32]
    rewards: NDArray[np.float64]
    terminated: NDArray[np.bool_]
    truncated: NDArray[np.bool_]
    infos: NDArray[np.float64]
    info_fields: list[str]
    final: NDArray[np.intp]
    final_observations: NDArray[np.float32]
    final_infos: NDArray[np.float64]
    header: dict[str, object] = field(default_factory=dict)

    def info_column(self, name: str) -> NDArray[np.float64]:
        """The ``(n,)`` column ``name`` of :attr:`infos`."""
        return self.infos[:, self.info_fields.index(name)]


def step_prefix(ids: NDArray[np.uint64], action_size: int, autoreset: bool) -> bytes:
    """The part of a binary ``POST /batch/step`` body before the actions: header and ids.

    A caller that steps the same environments again and again keeps this and sends the actions
    after it (:func:`encode_step` is the two put together).
    """
    if ids.ndim != 1:
        raise ValueError(f"ids {ids.shape} must be (n,)")
    header = _REQ_HEADER.pack(REQUEST_MAGIC, ids.shape[0], int(action_size), 1 if autoreset else 0)
    return header + np.ascontiguousarray(ids, dtype=_U8).tobytes()


def encode_step(ids: NDArray[np.uint64], actions: NDArray[np.float32], autoreset: bool) -> bytes:
    """A binary ``POST /batch/step`` body: ids ``(n,)`` and actions ``(n, d)``, row-major."""
    if actions.ndim != 2 or ids.ndim != 1 or actions.shape[0] != ids.shape[0]:
        raise ValueError(f"ids {ids.shape} and actions {actions.shape} must be (n,) and (n, d)")
    return step_prefix(ids, actions.shape[1], autoreset) + np.ascontiguousarray(actions, dtype=_F4).tobytes()


# Kept as an alias: the request format has only the step form.
encode_batch = encode_step


def _pad8(x: int) -> int:
    return (x + 7) & ~7


@dataclass(frozen=True)
class _Layout:
    """What a response header says: sizes, info fields, ended episodes and the arrays' offsets."""

    header: dict[str, Any]
    n: int
    k: int
    fields: tuple[str, ...]
    #: Read-only (shared by every response with this header).
    final: NDArray[np.intp]
    #: ``(0, k)`` float32 and ``(0, f)`` float64: the final observations and infos when no
    #: episode ended (no elements, so sharing them is harmless).
    no_final_obs: NDArray[np.float32]
    no_final_infos: NDArray[np.float64]
    obs: int
    rewards: int
    flags: int
    infos: int
    final_obs: int
    final_infos: int
    total: int


def _layout(head: bytes) -> _Layout:
    """Parse and check a response header (``head``: the bytes after the 8-byte prefix).

    Cached by the header's bytes (:func:`_layout_of`): a vector env's steps repeat a few headers
    (the ``final`` list differs only when episodes end), so most responses skip the JSON and the
    checks.
    """
    try:
        header = json_loads(head)
        n = int(header["n"])
        k = int(header["obs_dim"])
        fields = tuple(str(x) for x in header["info_fields"])
        final = np.asarray(header.get("final", []), dtype=np.intp).reshape(-1)
    except (ValueError, KeyError, TypeError) as e:
        raise ProtocolError(f"bad batch header: {head[:200]!r}") from e
    f = len(fields)
    m = int(final.shape[0])
    if m and (final.min() < 0 or final.max() >= n):
        raise ProtocolError(f"batch header `final` {final.tolist()} out of range for n = {n}")
    final.setflags(write=False)
    off = 8 + len(head)
    obs_end = off + 4 * n * k
    rew_end = obs_end + 8 * n
    infos_off = _pad8(rew_end + 2 * n)
    infos_end = infos_off + 8 * n * f
    fobs_end = infos_end + 4 * m * k
    total = fobs_end + 8 * m * f
    no_obs, no_infos = np.zeros((0, k), dtype=np.float32), np.zeros((0, f), dtype=np.float64)
    return _Layout(
        header, n, k, fields, final, no_obs, no_infos, off, obs_end, rew_end, infos_off, infos_end, fobs_end, total
    )


#: Layouts by header bytes (a plain dict: its lookup stays fast when the client's caches are
#: cold, right after a batch). A vector env's steps repeat a few headers.
_LAYOUTS: dict[bytes, _Layout] = {}


def _layout_of(head: bytes) -> _Layout:
    lay = _LAYOUTS.get(head)
    if lay is None:
        if len(_LAYOUTS) >= 256:
            _LAYOUTS.clear()
        lay = _LAYOUTS[head] = _layout(head)
    return lay


def decode_batch(buf: bytes, copy: bool = True) -> BatchResult:
    """Decode a binary batch response.

    Args:
        buf: The response body.
        copy: Return writable arrays that do not share memory with ``buf`` (views of one copy of
            it) instead of read-only views of ``buf``, and a ``final`` of the result's own
            instead of a read-only one shared with other results of the same header.

    Raises:
        ProtocolError: for a wrong magic, a malformed header, a flag other than 0 or 1 or a length
            that does not match.
    """
    lay, obs, rewards, flags, infos, final_obs, final_infos = decode_arrays(buf, copy)
    n = lay.n
    return BatchResult(
        observations=obs,
        rewards=rewards,
        terminated=flags[:n],
        truncated=flags[n:],
        infos=infos,
        info_fields=list(lay.fields),
        final=lay.final.copy() if copy else lay.final,
        final_observations=final_obs,
        final_infos=final_infos,
        header=dict(lay.header),
    )


#: What :func:`decode_arrays` returns: the layout, then observations ``(n, k)``, rewards ``(n,)``,
#: flags ``(2 n,)`` (terminated, then truncated), infos ``(n, f)``, final observations ``(m, k)``
#: and final infos ``(m, f)``.
Arrays = tuple[
    _Layout,
    NDArray[np.float32],
    NDArray[np.float64],
    NDArray[np.bool_],
    NDArray[np.float64],
    NDArray[np.float32],
    NDArray[np.float64],
]


def decode_arrays(buf: bytes, copy: bool) -> Arrays:
    """:func:`decode_batch`'s arrays without the result object (the vector env's step).

    Few numpy calls on purpose: right after a batch the client's caches are cold, and each
    distinct call costs several microseconds (docs/benchmarks.md). ``layout.final`` is read-only
    and shared by every response with the same header.
    """
    if len(buf) < 8:
        raise ProtocolError(f"batch response too short ({len(buf)} bytes)")
    magic, hlen = _RESP_PREFIX.unpack_from(buf, 0)
    if magic != RESPONSE_MAGIC:
        raise ProtocolError(f"batch response magic {magic!r}, expected {RESPONSE_MAGIC!r}")
    if 8 + hlen > len(buf):
        raise ProtocolError(f"batch header length {hlen} runs past the body ({len(buf)} bytes)")
    lay = _layout_of(bytes(buf[8 : 8 + hlen]))
    n, k, f, m = lay.n, lay.k, len(lay.fields), int(lay.final.shape[0])
    if lay.total != len(buf):
        raise ProtocolError(f"batch response is {len(buf)} bytes, expected {lay.total} (n={n}, k={k}, f={f}, m={m})")
    # The flags are bytes 0 or 1 (checked without numpy), so they are read as bools directly.
    if bytes(buf[lay.flags : lay.flags + 2 * n]).strip(b"\x00\x01"):
        raise ProtocolError("batch response flags must be 0 or 1")
    src: Any = bytearray(buf) if copy else buf

    def arr(shape: tuple[int, ...], dtype: np.dtype[Any], start: int) -> NDArray[Any]:
        if _NATIVE:
            view: NDArray[Any] = np.ndarray(shape, dtype, buffer=src, offset=start)
            return view
        count = int(np.prod(shape))
        a: NDArray[Any] = np.frombuffer(src, dtype=dtype, count=count, offset=start)
        return a.astype(dtype.newbyteorder("=")).reshape(shape)

    return (
        lay,
        arr((n, k), _F4, lay.obs),
        arr((n,), _F8, lay.rewards),
        np.ndarray((2 * n,), np.bool_, buffer=src, offset=lay.flags),
        arr((n, f), _F8, lay.infos),
        arr((m, k), _F4, lay.final_obs) if m else lay.no_final_obs,
        arr((m, f), _F8, lay.final_infos) if m else lay.no_final_infos,
    )
