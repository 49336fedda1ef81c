"""The metrics of the paper's Table 1, in numpy only (no server, no torch).

From the distance ``d`` of the server's ``info.distance_deg`` (the rotation angles of L1..L5 to
their targets, stacked, in degrees) and the fascicle excitations ``a_t`` actually applied (210
values; a ``groups`` policy's 20 values spread to their fascicles by the server's ``action_of``,
see :func:`fascicle_excitations`):

- ``error_c``: the mean of ``d`` over every sample of every trial (and its standard deviation);
- ``error_s``: the standard deviation of ``d`` within each trial, averaged over the trials (the
  paper's "lack of jitter"; with the standard deviation of those per-trial values);
- ``error_t``: ``E||a_t - a_{t-1}||`` over consecutive samples of a trial (99 per trial of 100:
  the jump from the reset's zero excitation to the first action is not counted);
- ``error_e``: ``E||a_t||`` over every sample.

Standard deviations are population ones (``ddof=0``). Both evaluators, the Table 1 one
(:func:`artisynth_rl.evaluate.evaluate`) and the held-out one of training
(:func:`artisynth_rl.evaluate.evaluate_policy`), compute their numbers here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "FLEXION_BINS",
    "PAPER_TABLE1",
    "Stat",
    "breakdown",
    "error_c",
    "error_e",
    "error_s",
    "error_t",
    "fascicle_excitations",
    "format_number",
    "norms",
    "step_norms",
    "summarize",
]

Float = NDArray[np.float64]


def fascicle_excitations(
    actions: ArrayLike, action_of: Sequence[int] | NDArray[np.intp], low: ArrayLike = 0.0, high: ArrayLike = 1.0
) -> Float:
    """The fascicle excitations the server applies for ``actions`` (``(..., act_dim)``, in the
    excitation space): ``clip(actions, low, high)[..., action_of]``, shape ``(..., n_muscles)``.

    ``action_of`` is the server's map (``POST /envs`` and ``GET /envs/{id}/spaces``): for each
    fascicle, the action element that drives it (the identity in ``muscles`` mode).
    """
    a = np.clip(np.asarray(actions, dtype=np.float64), np.asarray(low), np.asarray(high))
    out: Float = a[..., np.asarray(action_of, dtype=np.intp)]
    return out


class Stat(NamedTuple):
    """A metric: its mean and (population) standard deviation."""

    mean: float
    std: float


def _stat(values: Float) -> Stat:
    if values.size == 0:
        return Stat(math.nan, math.nan)
    return Stat(float(np.mean(values)), float(np.std(values)))


def _series(distances: Sequence[ArrayLike] | ArrayLike) -> list[Float]:
    """Per-trial 1-D distance arrays from a 2-D array ``(trials, T)`` or a ragged sequence."""
    return [np.asarray(d, dtype=np.float64).reshape(-1) for d in distances]  # type: ignore[union-attr]


def _excitations(excitations: Sequence[ArrayLike] | ArrayLike) -> list[Float]:
    """Per-trial 2-D excitation arrays ``(T, n)`` from a 3-D array or a ragged sequence."""
    out = []
    for a in excitations:  # type: ignore[union-attr]
        x = np.asarray(a, dtype=np.float64)
        out.append(x.reshape(x.shape[0], -1) if x.size else x.reshape(0, 0))
    return out


def error_c(distances: Sequence[ArrayLike] | ArrayLike) -> Stat:
    """Mean distance to the target over every sample of every trial (and its standard deviation)."""
    d = _series(distances)
    return _stat(np.concatenate(d) if d else np.zeros(0))


def error_s(distances: Sequence[ArrayLike] | ArrayLike) -> Stat:
    """Standard deviation of the distance within each trial, averaged over the trials (and its std)."""
    per_trial = np.array([float(np.std(d)) for d in _series(distances) if d.size])
    return _stat(per_trial)


def step_norms(excitation: ArrayLike) -> Float:
    """``||a_t - a_{t-1}||`` for consecutive samples of one trial (``T - 1`` values)."""
    a = _excitations([excitation])[0]
    if a.shape[0] < 2:
        return np.zeros(0)
    out: Float = np.linalg.norm(np.diff(a, axis=0), axis=1)
    return out


def norms(excitation: ArrayLike) -> Float:
    """``||a_t||`` for every sample of one trial."""
    a = _excitations([excitation])[0]
    if a.shape[0] == 0:
        return np.zeros(0)
    out: Float = np.linalg.norm(a, axis=1)
    return out


def error_t(excitations: Sequence[ArrayLike] | ArrayLike) -> Stat:
    """``E||a_t - a_{t-1}||`` over consecutive samples within each trial (and its std)."""
    parts = [step_norms(a) for a in _excitations(excitations)]
    return _stat(np.concatenate(parts) if parts else np.zeros(0))


def error_e(excitations: Sequence[ArrayLike] | ArrayLike) -> Stat:
    """``E||a_t||`` over every sample of every trial (and its std)."""
    parts = [norms(a) for a in _excitations(excitations)]
    return _stat(np.concatenate(parts) if parts else np.zeros(0))


def summarize(
    distances: Sequence[ArrayLike] | ArrayLike, excitations: Sequence[ArrayLike] | ArrayLike
) -> dict[str, Any]:
    """The four metrics as ``{name: {"mean", "std"}}``, error_c and error_s over the second half of
    each trial (``error_c_second_half``, ``error_s_second_half``), the final distance and sample
    counts."""
    d = _series(distances)
    finals = np.array([x[-1] for x in d if x.size])
    out: dict[str, Any] = {
        name: fn(arg)._asdict()
        for name, fn, arg in (
            ("error_c", error_c, d),
            ("error_s", error_s, d),
            ("error_t", error_t, excitations),
            ("error_e", error_e, excitations),
        )
    }
    # The paper's columns measure the tracking once the model is at the target: error_c and error_s
    # over the second half of each trial, beside the whole-trial figures above.
    half = [x[x.size // 2 :] for x in d]
    out["error_c_second_half"] = error_c(half)._asdict()
    out["error_s_second_half"] = error_s(half)._asdict()
    # The worst trial's second-half mean and standard deviation (the paper's FDAT row holds in every trial).
    per_trial = [(float(np.mean(x)), float(np.std(x))) for x in half if x.size]
    out["error_c_second_half_max"] = max((c for c, _ in per_trial), default=math.nan)
    out["error_s_second_half_max"] = max((s for _, s in per_trial), default=math.nan)
    out["final_distance"] = _stat(finals)._asdict()
    out["final_distance_median"] = float(np.median(finals)) if finals.size else math.nan
    out["trials"] = len(d)
    out["samples"] = int(sum(x.size for x in d))
    return out


#: Target-flexion bins of the breakdown, degrees: (label, low, high).
FLEXION_BINS: tuple[tuple[str, float, float], ...] = (
    ("extension < -15", -math.inf, -15.0),
    ("extension -15..0", -15.0, 0.0),
    ("flexion 0..15", 0.0, 15.0),
    ("flexion > 15", 15.0, math.inf),
)


def breakdown(
    flexion_deg: ArrayLike,
    distances: Sequence[ArrayLike] | ArrayLike,
    threshold_deg: float = 1.0,
    bins: Sequence[tuple[str, float, float]] = FLEXION_BINS,
) -> list[dict[str, Any]]:
    """Per target-flexion bin: trials, ``error_c``, mean final distance, share ending within ``threshold_deg``."""
    f = np.asarray(flexion_deg, dtype=np.float64).reshape(-1)
    d = _series(distances)
    if len(d) != f.size:
        raise ValueError(f"{f.size} targets but {len(d)} distance series")
    rows = []
    for label, lo, hi in bins:
        idx = [i for i in range(f.size) if lo <= f[i] < hi]
        sel = [d[i] for i in idx]
        finals = np.array([x[-1] for x in sel if x.size])
        rows.append(
            {
                "bin": label,
                "low": lo,
                "high": hi,
                "trials": len(idx),
                "error_c": error_c(sel).mean if sel else math.nan,
                "final_distance": float(np.mean(finals)) if finals.size else math.nan,
                "reached": float(np.mean(finals < threshold_deg)) if finals.size else math.nan,
            }
        )
    return rows


# -- the paper ----------------------------------------------------------------------------------

#: The paper's Table 1 (docs/model.md, The task): (method, error_c, error_s, error_t, error_e, time).
PAPER_TABLE1: tuple[dict[str, Any], ...] = (
    {
        "method": "FDAT",
        "error_c": Stat(0.0008, math.nan),
        "error_s": Stat(0.0001, math.nan),
        "error_t": Stat(0.0028, 0.0148),
        "error_e": Stat(1.4854, 2.1091),
        "time": 10.9,
    },
    {
        "method": "RL (PPO)",
        "error_c": Stat(6.8254, math.nan),
        "error_s": Stat(0.0011, math.nan),
        "error_t": Stat(0.0, 0.0),
        "error_e": Stat(9.8065, 2.1651),
        "time": 1.0,
    },
)


def format_number(x: float | None, digits: int = 4) -> str:
    """``digits`` significant digits; scientific notation below 1e-3; a dash for NaN (tables, plots)."""
    if x is None or not math.isfinite(x):
        return "-"
    if x == 0:
        return "0"
    if 1e-3 <= abs(x) < 1e5:
        return f"{x:.{digits}g}"
    return f"{x:.{max(1, digits - 2)}e}"
