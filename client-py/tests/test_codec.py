"""The binary batch format (docs/batch-encoding.md), checked byte for byte without a server."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from artisynth_rl.codec import INFO_FIELDS, decode_batch, encode_step, step_prefix
from artisynth_rl.errors import ProtocolError


def make_response(
    obs: np.ndarray,
    rewards: np.ndarray,
    terminated: np.ndarray,
    truncated: np.ndarray,
    infos: np.ndarray,
    final: list[int],
    final_obs: np.ndarray,
    final_infos: np.ndarray,
) -> bytes:
    """A response laid out as the document says (independent of the client's decoder)."""
    n, k = obs.shape
    header = json.dumps({"n": n, "obs_dim": k, "info_fields": list(INFO_FIELDS), "final": final}).encode()
    h = len(header)
    while (8 + h) % 8:
        h += 1
    out = b"ASR1" + struct.pack("<I", h) + header + b" " * (h - len(header))
    out += obs.astype("<f4").tobytes() + rewards.astype("<f8").tobytes()
    out += terminated.astype(np.uint8).tobytes() + truncated.astype(np.uint8).tobytes()
    out += b"\0" * (-len(out) % 8)
    out += infos.astype("<f8").tobytes() + final_obs.astype("<f4").tobytes() + final_infos.astype("<f8").tobytes()
    return out


def test_request_layout() -> None:
    ids = np.array([3, 2**40 + 1], dtype=np.uint64)
    actions = np.array([[0.0, 0.5, 1.0], [0.25, 2.0, -1.0]], dtype=np.float32)
    body = encode_step(ids, actions, autoreset=True)
    assert len(body) == 16 + 8 * 2 + 4 * 2 * 3
    assert body[:4] == b"ASB1"
    assert struct.unpack_from("<III", body, 4) == (2, 3, 1)
    assert struct.unpack_from("<QQ", body, 16) == (3, 2**40 + 1)
    assert np.array_equal(np.frombuffer(body, "<f4", offset=32).reshape(2, 3), actions)
    assert struct.unpack_from("<I", encode_step(ids, actions, autoreset=False), 12) == (0,)


def test_step_prefix_is_the_body_before_the_actions() -> None:
    ids = np.array([7, 1, 2**33], dtype=np.uint64)
    actions = np.arange(12, dtype=np.float32).reshape(3, 4)
    prefix = step_prefix(ids, 4, autoreset=True)
    assert prefix + actions.tobytes() == encode_step(ids, actions, autoreset=True)
    assert step_prefix(ids, 4, autoreset=False) + actions.tobytes() == encode_step(ids, actions, autoreset=False)


def test_views_without_copy() -> None:
    obs = np.ones((2, 3), np.float32)
    body = make_response(obs, np.zeros(2), np.zeros(2, bool), np.ones(2, bool), np.zeros((2, len(INFO_FIELDS))), [],
                         np.zeros((0, 3), np.float32), np.zeros((0, len(INFO_FIELDS))))  # fmt: skip
    r = decode_batch(body, copy=False)
    assert not r.observations.flags.writeable and not r.infos.flags.writeable
    assert np.array_equal(r.observations, obs) and r.truncated.tolist() == [True, True]


def test_repeated_headers_decode_alike_and_keep_their_own_final() -> None:
    """Headers are parsed once per distinct header (cached): each response still gets its own rows."""
    f = len(INFO_FIELDS)
    bodies = []
    for seed, final in [(0, []), (1, [1]), (2, []), (3, [1]), (4, [0, 2])]:
        rng = np.random.default_rng(seed)
        m = len(final)
        obs = rng.random((3, 4), dtype=np.float32)
        body = make_response(obs, rng.standard_normal(3), rng.random(3) < 0.5, rng.random(3) < 0.5,
                             rng.standard_normal((3, f)), final, rng.random((m, 4), dtype=np.float32),
                             rng.standard_normal((m, f)))  # fmt: skip
        bodies.append((body, obs, final))
    for body, obs, final in bodies:
        view = decode_batch(body, copy=False)
        own = decode_batch(body)
        assert np.array_equal(view.observations, obs) and np.array_equal(own.observations, obs)
        assert view.final.tolist() == final and own.final.tolist() == final
        assert not view.final.flags.writeable and own.final.flags.writeable
        own.final[...] = 0  # a copy: the next response with this header is not affected
        own.info_fields.append("x")
        own.header["n"] = -1
    for body, _, final in bodies:
        r = decode_batch(body)
        assert r.final.tolist() == final and r.info_fields == list(INFO_FIELDS) and r.header["n"] == 3


def test_request_shape_mismatch() -> None:
    with pytest.raises(ValueError):
        encode_step(np.zeros(3, np.uint64), np.zeros((2, 4), np.float32), autoreset=False)


@pytest.mark.parametrize("n,k,final", [(1, 6, []), (3, 5, [2]), (4, 40, [0, 3]), (7, 1, [1, 2, 6])])
def test_response_round_trip(n: int, k: int, final: list[int]) -> None:
    rng = np.random.default_rng(n * 100 + k)
    f = len(INFO_FIELDS)
    m = len(final)
    obs = rng.random((n, k), dtype=np.float32)
    rewards = rng.standard_normal(n)
    term = rng.random(n) < 0.5
    trunc = rng.random(n) < 0.5
    infos = rng.standard_normal((n, f))
    fobs = rng.random((m, k), dtype=np.float32)
    finfos = rng.standard_normal((m, f))
    r = decode_batch(make_response(obs, rewards, term, trunc, infos, final, fobs, finfos))
    assert r.observations.dtype == np.float32 and r.observations.flags.writeable
    assert np.array_equal(r.observations, obs)
    assert np.array_equal(r.rewards, rewards)
    assert np.array_equal(r.terminated, term) and r.terminated.dtype == np.bool_
    assert np.array_equal(r.truncated, trunc)
    assert np.array_equal(r.infos, infos)
    assert r.info_fields == list(INFO_FIELDS)
    assert r.final.tolist() == final
    assert np.array_equal(r.final_observations, fobs)
    assert np.array_equal(r.final_infos, finfos)
    assert np.array_equal(r.info_column("step"), infos[:, INFO_FIELDS.index("step")])


def test_malformed_responses_raise_protocol_error() -> None:
    f = len(INFO_FIELDS)
    good = make_response(
        np.zeros((2, 3), np.float32),
        np.zeros(2),
        np.zeros(2, bool),
        np.zeros(2, bool),
        np.zeros((2, f)),
        [],
        np.zeros((0, 3), np.float32),
        np.zeros((0, f)),
    )
    decode_batch(good)
    for bad in (b"", good[:7], b"XXXX" + good[4:], good[:-1], good + b"\0" * 8, good[:8] + b"[" + good[9:]):
        with pytest.raises(ProtocolError):
            decode_batch(bad)
    wrong_final = make_response(
        np.zeros((1, 3), np.float32),
        np.zeros(1),
        np.zeros(1, bool),
        np.zeros(1, bool),
        np.zeros((1, f)),
        [5],
        np.zeros((1, 3), np.float32),
        np.zeros((1, f)),
    )
    with pytest.raises(ProtocolError, match="out of range"):
        decode_batch(wrong_final)


@pytest.mark.parametrize("copy", [True, False])
def test_flags_are_bools_and_other_bytes_are_refused(copy: bool) -> None:
    """The flags are read as bools directly, so a flag byte other than 0 or 1 is an error."""
    f = len(INFO_FIELDS)
    term, trunc = np.array([True, False, True]), np.array([False, False, True])
    body = make_response(np.zeros((3, 2), np.float32), np.zeros(3), term, trunc, np.zeros((3, f)), [],
                         np.zeros((0, 2), np.float32), np.zeros((0, f)))  # fmt: skip
    r = decode_batch(body, copy=copy)
    assert r.terminated.dtype == np.bool_ and r.terminated.tolist() == term.tolist()
    assert r.truncated.tolist() == trunc.tolist()
    assert r.observations.flags.writeable == copy and r.terminated.flags.writeable == copy
    flags_at = body.index(b"\x01\x00\x01\x00\x00\x01")
    for byte in (2, 255):
        bad = bytearray(body)
        bad[flags_at + 4] = byte
        with pytest.raises(ProtocolError, match="flags"):
            decode_batch(bytes(bad), copy=copy)
