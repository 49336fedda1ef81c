"""The binary batch encoding ``application/x-artisynth-batch`` (docs/batch-encoding.md, version 1).

Encoding a 64 x 210 batch as JSON costs more than stepping it (docs/benchmarks.md, "Peers and what
an HTTP client costs"); as raw little-endian arrays it costs a few microseconds:
``ndarray.tobytes`` one way, ``np.frombuffer`` the other.
"""

from __future__ import annotations

import functools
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
    obs: int
    rewards: int
    flags: int
    infos: int
    final_obs: int
    final_infos: int
    total: int


@functools.lru_cache(maxsize=256)
def _layout(head: bytes) -> _Layout:
    """Parse and check a response header (``head``: the bytes after the 8-byte prefix).

    Cached by the header's bytes: a vector env's steps repeat a few headers (the ``final`` list
    differs only when episodes end), so most responses skip the JSON and the checks.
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
    return _Layout(header, n, k, fields, final, off, obs_end, rew_end, infos_off, infos_end, fobs_end, total)


def decode_batch(buf: bytes, copy: bool = True) -> BatchResult:
    """Decode a binary batch response.

    Args:
        buf: The response body.
        copy: Return writable arrays that own their memory (otherwise read-only views of ``buf``,
            and a read-only ``final`` shared with other results of the same header).

    Raises:
        ProtocolError: for a wrong magic, a malformed header or a length that does not match.
    """
    if len(buf) < 8:
        raise ProtocolError(f"batch response too short ({len(buf)} bytes)")
    magic, hlen = _RESP_PREFIX.unpack_from(buf, 0)
    if magic != RESPONSE_MAGIC:
        raise ProtocolError(f"batch response magic {magic!r}, expected {RESPONSE_MAGIC!r}")
    if 8 + hlen > len(buf):
        raise ProtocolError(f"batch header length {hlen} runs past the body ({len(buf)} bytes)")
    lay = _layout(bytes(buf[8 : 8 + hlen]))
    n, k, f, m = lay.n, lay.k, len(lay.fields), int(lay.final.shape[0])
    if lay.total != len(buf):
        raise ProtocolError(f"batch response is {len(buf)} bytes, expected {lay.total} (n={n}, k={k}, f={f}, m={m})")

    def arr(dtype: np.dtype[np.generic], start: int, count: int) -> NDArray[Any]:
        a = np.frombuffer(buf, dtype=dtype, count=count, offset=start)
        if not _NATIVE:
            return a.astype(dtype.newbyteorder("="))
        return a.copy() if copy else a

    flags = np.frombuffer(buf, dtype=np.uint8, count=2 * n, offset=lay.flags) != 0
    return BatchResult(
        observations=arr(_F4, lay.obs, n * k).reshape(n, k),
        rewards=arr(_F8, lay.rewards, n),
        terminated=flags[:n],
        truncated=flags[n:],
        infos=arr(_F8, lay.infos, n * f).reshape(n, f),
        info_fields=list(lay.fields),
        final=lay.final.copy() if copy else lay.final,
        final_observations=arr(_F4, lay.final_obs, m * k).reshape(m, k),
        final_infos=arr(_F8, lay.final_infos, m * f).reshape(m, f),
        header=dict(lay.header),
    )
