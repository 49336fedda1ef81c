"""The evaluation's files: ``results.md`` (the table beside the paper's), ``metrics.json`` and the
small ``--example`` viewer file cut from ``trials.json``; :func:`write_results` also draws the
plots (:mod:`artisynth_rl.evaluate.plots`). ``trials.json`` itself is written by the trials'
runner as they finish (:func:`artisynth_rl.evaluate.trials.write_trials_json`).
"""

from __future__ import annotations

import json
import math
import os
import platform
from collections.abc import Mapping, Sequence
from contextlib import suppress
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from .._http import json_dumps, json_loads
from .metrics import FLEXION_BINS, PAPER_TABLE1, Stat, format_number
from .plots import plot_all
from .trials import Evaluation

__all__ = [
    "machine",
    "markdown_table",
    "write_example",
    "write_results",
]

_fmt = format_number


def write_example(
    src: Path, dst: Path, trials: Sequence[int] = (0,), every: int = 5, controllers: Sequence[str] | None = None
) -> Path:
    """A small viewer file from ``trials.json``: the given trials (0-based) of the given controllers (default:
    all), every ``every``-th step (and the last)."""
    doc = json_loads(src.read_bytes())
    keep = []
    for t in doc["trials"]:
        if int(t["trial"]) in trials and (not controllers or t["controller"] in controllers):
            steps = t["steps"]
            thin = [f for k, f in enumerate(steps) if int(f.get("step", k)) % every == 0 or k == len(steps) - 1]
            keep.append({**t, "steps": thin, "state_every": every})
    doc["trials"] = keep
    doc["settings"] = {**doc.get("settings", {}), "example_of": src.name, "example_every": every}
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(json_dumps(doc))
    return dst


def _pm(s: Mapping[str, float] | Stat) -> str:
    mean, std = (s.mean, s.std) if isinstance(s, Stat) else (s["mean"], s["std"])
    if std is None or math.isnan(std):
        return _fmt(mean)
    return f"{_fmt(mean)} ± {_fmt(std)}"


def _us(x: float) -> str:
    return f"{x:.1f} us" if math.isfinite(x) else "-"


def _rel(x: float) -> str:
    return f"{x:.1f}" if math.isfinite(x) else "-"


def markdown_table(ev: Evaluation) -> str:
    """The metrics table (this run, then the paper's Table 1) and the flexion/extension breakdown, as Markdown."""
    lines = [
        "| | method | error_c (deg) | error_s (deg) | worst trial: error_c / error_s | whole trial: error_c | "
        "error_s | error_t | error_e | time per action | time (relative) | final distance (deg) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in ev.controllers:
        m = ev.metrics[c.name]
        half_c, half_s = m.get("error_c_second_half"), m.get("error_s_second_half")
        worst_c = _fmt(m.get("error_c_second_half_max", math.nan))
        worst = f"{worst_c} / {_fmt(m.get('error_s_second_half_max', math.nan))}"
        lines.append(
            f"| this run | {c.label} | {_pm(half_c) if half_c else '-'} | {_pm(half_s) if half_s else '-'} | {worst} | "
            f"{_pm(m['error_c'])} | {_pm(m['error_s'])} | {_pm(m['error_t'])} | "
            f"{_pm(m['error_e'])} | {_us(m['time_us'])} | {_rel(m['time_relative'])} | {_pm(m['final_distance'])} |"
        )
    for p in PAPER_TABLE1:
        lines.append(
            f"| paper | {p['method']} | {_pm(p['error_c'])} | {_pm(p['error_s'])} | - | - | - | {_pm(p['error_t'])} | "
            f"{_pm(p['error_e'])} | - | {p['time']:.1f} | - |"
        )
    lines.append("")
    lines.append(
        "error_c and error_s are the paper's columns: over the second half of each trial (samples 51-100 of 100), "
        "once the model is at the target; the worst trial's second-half mean and standard deviation beside them; "
        "the whole-trial figures (the approach from upright included) after."
    )
    out = "\n".join(lines) + "\n"
    thr = ev.success_threshold_deg
    bl = [
        "",
        f"Breakdown by target flexion (negative: extension): error_c, mean final distance, and the share of "
        f"trials that end within {thr:g} deg.",
        "",
        "| method | " + " | ".join(f"{b[0]} deg" for b in FLEXION_BINS) + " |",
        "|---|" + "---|" * len(FLEXION_BINS),
    ]
    for c in ev.controllers:
        cells = []
        for row in ev.metrics[c.name]["breakdown"]:
            if not row["trials"]:
                cells.append("-")
                continue
            cells.append(
                f"{row['trials']} trials: {_fmt(row['error_c'], 3)} / {_fmt(row['final_distance'], 3)} deg, "
                f"{row['reached'] * 100:.0f} %"
            )
        bl.append(f"| {c.label} | " + " | ".join(cells) + " |")
    hl = [
        "",
        "On the targets each controller's muscles can hold at rest at all (`GET /envs/{id}/hold`; the others no "
        "controller can reach): all samples, then the second half of each trial (after arrival).",
        "",
        "| method | holdable trials | error_c (deg) | final distance (deg), mean / max | second half: error_c "
        "| error_s | error_t | error_e |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for c in ev.controllers:
        h = ev.metrics[c.name]["holdable"]
        if not h.get("trials"):
            hl.append(f"| {c.label} | 0 of {h['of']} | - | - | - | - | - | - |")
            continue
        a, st = h["all"], h["steady"]
        hl.append(
            f"| {c.label} | {h['trials']} of {h['of']} | {_pm(a['error_c'])} | "
            f"{_fmt(a['final_distance']['mean'], 3)} / {_fmt(h['final_distance_max'], 3)} | {_pm(st['error_c'])} | "
            f"{_fmt(st['error_s']['mean'], 3)} | {_pm(st['error_t'])} | {_pm(st['error_e'])} |"
        )
    return out + "\n".join(bl) + "\n" + "\n".join(hl) + "\n"


def machine() -> dict[str, Any]:
    """The machine this ran on: CPU model, cores, OS, Python, numpy, torch."""
    model = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info: dict[str, Any] = {
        "cpu": model,
        "cores": os.cpu_count(),
        "system": f"{platform.system()} {platform.release()}",
        "python": platform.python_version(),
        "numpy": np.__version__,
    }
    with suppress(OSError):
        info["load_average"] = [round(x, 2) for x in os.getloadavg()]
    try:
        import torch  # lazy and optional: only to name its version (FDAT-only runs need no torch)

        info["torch"] = torch.__version__
    except ImportError:
        pass
    return info


def _json_safe(obj: Any) -> Any:
    """``obj`` with NaN and infinities as ``null`` and numpy numbers as Python ones (strict JSON)."""
    if isinstance(obj, Mapping):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json_safe(obj.tolist())
    if isinstance(obj, np.generic):
        return _json_safe(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_results(ev: Evaluation, out_dir: Path, command: str) -> dict[str, Path]:
    """``results.md``, ``metrics.json`` and the plots in ``out_dir``; returns what was written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    mach = {**machine(), **ev.settings.get("machine", {})}
    stamp = datetime.now(timezone.utc).isoformat(timespec="seconds")
    doc = {
        "command": command,
        "date": stamp,
        "machine": mach,
        "settings": ev.settings,
        "controllers": {c.name: {"label": c.label, "kind": c.kind, "source": c.source} for c in ev.controllers},
        "metrics": ev.metrics,
        "paper_table1": [{k: (v._asdict() if isinstance(v, Stat) else v) for k, v in p.items()} for p in PAPER_TABLE1],
        "targets": [t.target for t in ev.trials[ev.controllers[0].name]],
    }
    paths = {"metrics": out_dir / "metrics.json"}
    paths["metrics"].write_text(json.dumps(_json_safe(doc), indent=1, allow_nan=False) + "\n")
    md = [
        "# Evaluation: trained policy against FDAT (the paper's Table 1)",
        "",
        f"{ev.settings['trials']} trials of {ev.settings['steps']} samples, target i reset with seed "
        f"{ev.settings['seed']} + i, the same targets for every controller. Distances in degrees (L1..L5 "
        "rotations to their targets, stacked); error_t and error_e on the 210 applied fascicle excitations.",
        "",
        markdown_table(ev),
        "",
        f"Command: `{command}`",
        "",
        f"Machine: {mach.get('cpu', '?')}, {mach.get('cores', '?')} cores, {mach.get('system', '')}; "
        f"Python {mach.get('python', '')}, torch {mach.get('torch', '-')}; load average at the end "
        f"{mach.get('load_average', '?')}. Date: {stamp}.",
        "",
    ]
    for c in ev.controllers:
        m = ev.metrics[c.name]
        extra = f"; the actor network alone: {m['actor_only_time_us']:.1f} us" if "actor_only_time_us" in m else ""
        md.append(f"- {c.label}: time per action = {m['time_what']}{extra}.")
    paths["results"] = out_dir / "results.md"
    paths["results"].write_text("\n".join(md) + "\n")
    paths.update(plot_all(ev, out_dir))
    return paths
