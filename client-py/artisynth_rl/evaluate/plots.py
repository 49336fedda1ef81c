"""The evaluation's figures (PNG): distance over time, the excitation heat maps, the metrics beside
the paper's, and the flexion/extension breakdown.

matplotlib is imported when a figure is drawn (:func:`_plt`), not with the module: the package
imports without it (the metrics and trials need none).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .metrics import FLEXION_BINS, PAPER_TABLE1, Stat, format_number
from .trials import Controller, Evaluation, Trial

__all__ = ["plot_all", "plot_breakdown", "plot_distance", "plot_heatmaps", "plot_metrics"]

Float = NDArray[np.float64]
_fmt = format_number


#: Plot colours per controller kind, in order.
_COLOURS = ("#1f77b4", "#d62728", "#ff7f0e", "#2ca02c", "#9467bd")
#: Fixed colours of the usual controllers (the same in every figure and every run).
_NAMED_COLOURS = {"policy": "#1f77b4", "fdat": "#d62728", "fdat-default": "#ff7f0e", "zero": "#8c564b"}


def _colour(c: Controller, k: int) -> str:
    return _NAMED_COLOURS.get(c.name, _COLOURS[(k + 3) % len(_COLOURS)])


def _plt() -> Any:
    # Lazy: matplotlib is optional (the train extra); only drawing needs it (the module docstring).
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=90)
    _plt().close(fig)
    return path


def plot_all(ev: Evaluation, out_dir: Path) -> dict[str, Path]:
    """Every figure (PNG) into ``out_dir``."""
    return {
        "distance": plot_distance(ev, out_dir / "distance.png"),
        "heatmap": plot_heatmaps(ev, out_dir / "excitation_heatmap.png"),
        "metrics_plot": plot_metrics(ev, out_dir / "metrics.png"),
        "breakdown": plot_breakdown(ev, out_dir / "flexion_extension.png"),
    }


def plot_distance(ev: Evaluation, path: Path) -> Path:
    """Distance to the target over time: every trial (coloured by target flexion) and the median, per controller."""
    plt = _plt()
    n = len(ev.controllers)
    cols = min(n, 3)
    rows = -(-n // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(4.0 * cols + 0.8, 3.0 * rows + 0.4), sharey=True, squeeze=False, layout="constrained"
    )
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    dt = float(ev.settings.get("timestep", 0.01))
    cmap = plt.get_cmap("coolwarm")
    lim = max(1.0, max(abs(t.flexion_deg) for ts in ev.trials.values() for t in ts if not math.isnan(t.flexion_deg)))
    for ax, c in zip(axes.ravel()[:n], ev.controllers, strict=True):
        ts = ev.trials[c.name]
        for t in ts:
            x = np.arange(1, t.distance.size + 1) * dt
            ax.plot(x, np.maximum(t.distance, 1e-5), color=cmap(0.5 + 0.5 * t.flexion_deg / lim), lw=0.6, alpha=0.7)
        longest = max((t.distance.size for t in ts), default=0)
        if longest:
            grid = np.full((len(ts), longest), np.nan)
            for k, t in enumerate(ts):
                grid[k, : t.distance.size] = t.distance
            ax.plot(
                np.arange(1, longest + 1) * dt,
                np.maximum(np.nanmedian(grid, axis=0), 1e-5),
                color="k",
                lw=2,
                label="median",
            )
        ax.axhline(ev.success_threshold_deg, color="grey", ls="--", lw=0.8, label=f"{ev.success_threshold_deg:g} deg")
        ax.set_yscale("log")
        ax.set_title(c.label, fontsize=9)
        ax.set_xlabel("time (s)")
        ax.grid(True, which="major", alpha=0.3)
    for r in range(rows):
        axes[r][0].set_ylabel("distance to target (deg)")
    axes[0][0].legend(fontsize=7, loc="lower left")
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(-lim, lim))
    fig.colorbar(sm, ax=axes.ravel().tolist(), label="target flexion (deg)", fraction=0.03, pad=0.01)
    return _save(fig, path)


def _group_means(t: Trial, groups: Sequence[str], group_of: Sequence[str]) -> Float:
    gi = np.array([groups.index(g) if g in groups else -1 for g in group_of])
    out: Float = (
        np.stack([t.excitation[:, gi == k].mean(axis=1) for k in range(len(groups))])
        if t.excitation.size
        else np.zeros((len(groups), 0))
    )
    return out


def plot_heatmaps(ev: Evaluation, path: Path) -> Path:
    """Mean excitation of each muscle group over time, per controller, for flexion and for extension targets."""
    plt = _plt()
    n = len(ev.controllers)
    fig, axes = plt.subplots(n, 2, figsize=(10, 0.6 + 2.0 * n), squeeze=False, sharex=True, layout="constrained")
    dt = float(ev.settings.get("timestep", 0.01))
    groups, group_of = ev.muscle_groups, ev.muscle_group_of
    image = None
    for r, c in enumerate(ev.controllers):
        ts = ev.trials[c.name]
        for col, (label, sel) in enumerate(
            (
                ("flexion targets", [t for t in ts if t.flexion_deg >= 0]),
                ("extension targets", [t for t in ts if t.flexion_deg < 0]),
            )
        ):
            ax = axes[r][col]
            if sel:
                longest = max(t.excitation.shape[0] for t in sel)
                acc = np.zeros((len(groups), longest))
                cnt = np.zeros(longest)
                for t in sel:
                    g = _group_means(t, groups, group_of)
                    acc[:, : g.shape[1]] += g
                    cnt[: g.shape[1]] += 1
                mean = acc / np.maximum(cnt, 1)
                image = ax.imshow(
                    mean,
                    aspect="auto",
                    origin="upper",
                    vmin=0,
                    vmax=1,
                    cmap="magma",
                    extent=(0.5 * dt, (longest + 0.5) * dt, len(groups) - 0.5, -0.5),
                    interpolation="nearest",
                )
            ax.set_yticks(range(len(groups)))
            ax.set_yticklabels(groups, fontsize=7)
            ax.set_title(f"{c.name}: {label} ({len(sel)} trials)", fontsize=8)
            if r == n - 1:
                ax.set_xlabel("time (s)")
    if image is not None:
        fig.colorbar(image, ax=axes.ravel().tolist(), label="mean excitation", fraction=0.025, pad=0.01)
    return _save(fig, path)


def plot_metrics(ev: Evaluation, path: Path) -> Path:
    """The four metrics and the relative time per action: this run's controllers beside the paper's (log scale)."""
    plt = _plt()
    keys = ("error_c", "error_s", "error_t", "error_e", "time")
    titles = ("error_c (deg)", "error_s (deg)", "error_t", "error_e", "time (relative)")
    fig, axes = plt.subplots(1, len(keys), figsize=(13, 3.6))
    rows: list[tuple[str, str, dict[str, Stat]]] = []
    for k, c in enumerate(ev.controllers):
        m = ev.metrics[c.name]
        vals = {key: Stat(m[key]["mean"], m[key]["std"]) for key in keys[:4]}
        vals["time"] = Stat(m["time_relative"], math.nan)
        rows.append((c.name, _colour(c, k), vals))
    for p, colour in zip(PAPER_TABLE1, ("#7f7f7f", "#bcbcbc"), strict=True):
        vals = {key: p[key] for key in keys[:4]}
        vals["time"] = Stat(float(p["time"]), math.nan)
        rows.append((f"paper {p['method']}", colour, vals))
    for ax, key, title in zip(axes, keys, titles, strict=True):
        x = np.arange(len(rows))
        means = np.array([r[2][key].mean for r in rows])
        stds = np.array([r[2][key].std for r in rows])
        ok = np.isfinite(means) & (means > 0)
        shown = np.where(ok, means, np.nan)
        bars = ax.bar(x, np.nan_to_num(shown, nan=0.0), color=[r[1] for r in rows], edgecolor="k", linewidth=0.5)
        for b, r in zip(bars, rows, strict=True):
            if r[0].startswith("paper"):
                b.set_hatch("//")
        up = np.where(np.isfinite(stds) & ok, stds, 0.0)
        ax.errorbar(x[ok], shown[ok], yerr=[np.zeros(int(ok.sum())), up[ok]], fmt="none", ecolor="k", elinewidth=0.8)
        for xi, v, good in zip(x, means, ok, strict=True):
            ax.annotate(
                _fmt(float(v), 3),
                (xi, v if good else 0.01),
                xytext=(0, 2),
                textcoords="offset points",
                ha="center",
                va="bottom",
                fontsize=6,
                xycoords=("data", "data") if good else ("data", "axes fraction"),
            )
        ax.set_yscale("log")
        ax.set_title(title, fontsize=9)
        ax.set_xticks(x)
        ax.set_xticklabels([r[0] for r in rows], rotation=45, ha="right", fontsize=7)
        ax.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)


def plot_breakdown(ev: Evaluation, path: Path) -> Path:
    """Where each controller fails: final and mean distance against the target flexion, and the per-bin means."""
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for k, c in enumerate(ev.controllers):
        ts = ev.trials[c.name]
        colour = _colour(c, k)
        f = np.array([t.flexion_deg for t in ts])
        final = np.array([t.distance[-1] if t.distance.size else math.nan for t in ts])
        mean = np.array([t.distance.mean() if t.distance.size else math.nan for t in ts])
        a1.scatter(f, np.maximum(final, 1e-5), s=14, color=colour, label=f"{c.name}: final")
        a1.scatter(f, np.maximum(mean, 1e-5), s=14, facecolors="none", edgecolors=colour, label=f"{c.name}: mean")
    a1.axhline(ev.success_threshold_deg, color="grey", ls="--", lw=0.8)
    a1.axvspan(-90, -15, color="#dddddd", alpha=0.5, zorder=0)
    lo = min((t.flexion_deg for ts in ev.trials.values() for t in ts), default=-30.0)
    hi = max((t.flexion_deg for ts in ev.trials.values() for t in ts), default=30.0)
    a1.set_xlim(min(lo, -15) - 2, hi + 2)
    a1.set_yscale("log")
    a1.set_xlabel("target flexion (deg; negative: extension)")
    a1.set_ylabel("distance (deg)")
    a1.set_title("per trial (shaded: extension beyond 15 deg)", fontsize=9)
    a1.legend(fontsize=6, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.2))
    a1.grid(True, alpha=0.3)
    width = 0.8 / max(1, len(ev.controllers))
    x = np.arange(len(FLEXION_BINS))
    for k, c in enumerate(ev.controllers):
        rows = ev.metrics[c.name]["breakdown"]
        vals = np.array([r["error_c"] for r in rows], dtype=np.float64)
        finals = np.array([r["final_distance"] for r in rows], dtype=np.float64)
        xs = x + (k - (len(ev.controllers) - 1) / 2) * width
        a2.bar(xs, np.where(np.isfinite(vals) & (vals > 0), vals, 0.0), width, color=_colour(c, k), label=c.name)
        good = np.isfinite(finals) & (finals > 0)
        a2.scatter(xs[good], finals[good], marker="_", s=120, color="k", zorder=3, label="final" if k == 0 else None)
    a2.set_xticks(x)
    a2.set_xticklabels(
        [
            f"{b[0]}\n({r['trials']})"
            for b, r in zip(FLEXION_BINS, ev.metrics[ev.controllers[0].name]["breakdown"], strict=True)
        ],
        fontsize=7,
    )
    a2.set_yscale("log")
    a2.set_ylabel("distance (deg)")
    a2.set_title("by target flexion (trials): error_c (bars), mean final distance (black)", fontsize=9)
    a2.legend(fontsize=7)
    a2.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)
