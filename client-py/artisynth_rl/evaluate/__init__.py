"""The evaluation of the paper's Table 1: a trained policy against FDAT on fixed target-reaching trials.

``artisynth-rl evaluate --policy runs/RUN/policy.pt --fdat`` (or ``python -m
artisynth_rl.evaluate ...``) runs ``--trials`` (60) seeded trials of ``--steps`` (100) samples
each for every controller, on identical targets (trial i is reset with seed ``--seed + i``; the
reset infos are checked to agree), and writes to ``--out``:

- ``results.md``: the metrics table with the paper's Table 1 beside it, and the flexion/extension
  breakdown;
- ``metrics.json``: the same numbers, the settings, the machine;
- ``trials.json``: every trial, in the viewer's episode-file format (``server/viewer/replay.js``):
  ``{"format": "artisynth-rl-episode", "version": 1, "model", "timestep", "config", "controllers",
  "trials": [{"name", "controller", "trial", "seed", "target", "metrics", "series", "steps":
  [frame, ...]}]}``, where a frame is the server's state snapshot (``GET /envs/{id}/state``,
  numbers rounded as the server's event stream rounds them) plus ``episode``, ``info``,
  ``reward``, ``terminated``, ``truncated``, ``action`` (and ``fdat`` for FDAT). ``series`` holds
  the full-resolution per-sample data whatever ``--state-every`` thins the frames to;
- ``distance.png``, ``excitation_heatmap.png``, ``metrics.png``, ``flexion_extension.png``.

The package's parts, each importing only those before it:

- :mod:`~artisynth_rl.evaluate.metrics`: ``error_c``, ``error_s``, ``error_t``, ``error_e`` and the
  paper's Table 1 (numpy only; the definitions are in its docstring);
- :mod:`~artisynth_rl.evaluate.trials`: the controllers, the FDAT settings
  (:data:`FDAT_RECOMMENDED`), the Table 1 runner :func:`evaluate` and the held-out runner of
  training :func:`evaluate_policy`;
- :mod:`~artisynth_rl.evaluate.plots` and :mod:`~artisynth_rl.evaluate.writers`: the figures and
  the files;
- :mod:`~artisynth_rl.evaluate.cli`: the command line.

Time per action: FDAT's ``solve_time_us`` as the server measures it (linearization and QP),
against the policy's forward pass timed in Python around :meth:`Policy.act` (one observation at a
time, after a warm-up, over every observation the policy saw in the trials); both are medians and
exclude HTTP.

The package imports without torch and matplotlib: FDAT-only evaluations need no torch, and only
the plots need matplotlib.
"""

from __future__ import annotations

from .cli import ALGO_NAMES, DESCRIPTION, EPILOG, add_parser, main, run_cli
from .metrics import (
    FLEXION_BINS,
    PAPER_TABLE1,
    Stat,
    breakdown,
    error_c,
    error_e,
    error_s,
    error_t,
    fascicle_excitations,
    format_number,
    norms,
    step_norms,
    summarize,
)
from .plots import plot_all, plot_breakdown, plot_distance, plot_heatmaps, plot_metrics
from .trials import (
    FDAT_DEFAULT,
    FDAT_RECOMMENDED,
    Controller,
    Evaluation,
    Trial,
    action_map,
    evaluate,
    evaluate_policy,
    fdat_step,
    holdable_summary,
    round_state,
    run_trial,
    spread_index,
    time_actor,
    time_policy,
    write_trials_json,
)
from .writers import machine, markdown_table, write_example, write_results

__all__ = [
    "ALGO_NAMES",
    "DESCRIPTION",
    "EPILOG",
    "FDAT_DEFAULT",
    "FDAT_RECOMMENDED",
    "FLEXION_BINS",
    "PAPER_TABLE1",
    "Controller",
    "Evaluation",
    "Stat",
    "Trial",
    "action_map",
    "add_parser",
    "breakdown",
    "error_c",
    "error_e",
    "error_s",
    "error_t",
    "evaluate",
    "evaluate_policy",
    "fascicle_excitations",
    "fdat_step",
    "format_number",
    "holdable_summary",
    "machine",
    "main",
    "markdown_table",
    "norms",
    "plot_all",
    "plot_breakdown",
    "plot_distance",
    "plot_heatmaps",
    "plot_metrics",
    "round_state",
    "run_cli",
    "run_trial",
    "spread_index",
    "step_norms",
    "summarize",
    "time_actor",
    "time_policy",
    "write_example",
    "write_results",
    "write_trials_json",
]
