"""``artisynth-rl evaluate`` (and ``python -m artisynth_rl.evaluate``): the command line of the
Table 1 evaluation; :func:`add_parser` and :func:`run_cli` are what :mod:`artisynth_rl.cli`
registers.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from ..policy import Policy, command_line
from ..server import launch_server
from .trials import FDAT_DEFAULT, FDAT_RECOMMENDED, Controller, _log, evaluate
from .writers import markdown_table, write_example, write_results

__all__ = ["ALGO_NAMES", "DESCRIPTION", "EPILOG", "add_parser", "main", "run_cli"]

DESCRIPTION = """\
Evaluate a trained policy against FDAT as the paper's Table 1 does: --trials seeded
target-reaching trials of --steps samples (terminate_on_success off), the same targets for every
controller, the policy acting deterministically (its mean).

--fdat adds FDAT as the project recommends it (the task's strength, force scale 1, tau 0.03, a
0.4 s approach, the reward's w_d 1e-3 and w_r 1e-2; change them with --force-scale and --fdat-*);
--fdat-default adds FDAT with the server's defaults (the reward weights, force scale 1); --zero
adds zero excitation (the passive spine) as a reference. Give --policy several times for one row
per policy. Each policy runs with the configuration it was trained with (max_steps and
terminate_on_success replaced); FDAT and zero excitation run on the first policy's task
configuration.

Writes to --out: results.md (the table beside the paper's), metrics.json, trials.json (every
trial, the per-step state in the server's state schema: a viewer replay file), and PNG plots.
Without --server-url a local server is started.
"""

EPILOG = """\
examples:
  artisynth-rl evaluate --policy runs/RUN/policy.pt --fdat --fdat-default --out out/eval
  artisynth-rl evaluate --fdat --trials 10 --steps 50 --out out/fdat-only
  artisynth-rl evaluate --policy runs/RUN/policy.pt --fdat --state-every 5 --example docs/example.json
"""


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``evaluate`` to the ``artisynth-rl`` subparsers."""
    p: argparse.ArgumentParser = sub.add_parser(
        "evaluate",
        help="evaluate a policy against FDAT (the paper's Table 1): table, trial JSON, plots",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--policy",
        action="append",
        metavar="PATH",
        help="policy file (policy.pt or a checkpoint); several: one row each (FDAT runs on the first one's task)",
    )
    p.add_argument(
        "--policy-label", action="append", metavar="TEXT", help="a policy's name in the table, in --policy order"
    )
    p.add_argument(
        "--fdat", action="store_true", help="evaluate FDAT (recommended settings, see --force-scale, --fdat-*)"
    )
    p.add_argument(
        "--fdat-default",
        action="store_true",
        help="also evaluate FDAT with the server's defaults (reward weights, force scale 1)",
    )
    p.add_argument(
        "--zero", action="store_true", help="also evaluate zero excitation (the passive spine), a reference row"
    )
    p.add_argument("--trials", type=int, default=60, help="number of trials (default: 60)")
    p.add_argument("--steps", type=int, default=100, help="samples per trial (max_steps; default: 100)")
    p.add_argument("--seed", type=int, default=1_000_000, help="trial i is reset with seed SEED + i (default: 1000000)")
    p.add_argument(
        "--server-url",
        action="append",
        default=[],
        metavar="URL",
        help="server; several: trials spread over them (default: start one)",
    )
    p.add_argument(
        "--token", default=os.environ.get("ARTISYNTH_TOKEN"), help="bearer token (default: $ARTISYNTH_TOKEN)"
    )
    p.add_argument("--out", default="out/evaluate", metavar="DIR", help="output directory (default: out/evaluate)")
    rec = FDAT_RECOMMENDED["fdat"]
    p.add_argument(
        "--force-scale",
        type=float,
        default=FDAT_RECOMMENDED["force_scale"],
        help="FDAT's force_scale, a multiplier on the task's strength (default: 1)",
    )
    p.add_argument("--fdat-tau", type=float, default=rec["tau"], help=f"FDAT's tau, s (default: {rec['tau']})")
    p.add_argument(
        "--fdat-approach-time",
        type=float,
        default=rec["approach_time"],
        help=f"FDAT's minimum-jerk approach to the target, s; 0: none (default: {rec['approach_time']})",
    )
    p.add_argument(
        "--fdat-w-u", type=float, default=rec["w_u"], help="FDAT's tracking weight (default: the reward's w_u)"
    )
    p.add_argument("--fdat-w-d", type=float, default=rec["w_d"], help=f"FDAT's w_d (default: {rec['w_d']:g})")
    p.add_argument("--fdat-w-r", type=float, default=rec["w_r"], help=f"FDAT's w_r (default: {rec['w_r']:g})")
    p.add_argument(
        "--state-every",
        type=int,
        default=1,
        metavar="N",
        help="keep every N-th state in trials.json (0: none; default: 1)",
    )
    p.add_argument(
        "--example",
        metavar="PATH",
        help="also write a small viewer file: trial 1 of every controller (see --example-trials)",
    )
    p.add_argument(
        "--example-trials",
        type=int,
        nargs="+",
        default=[1],
        metavar="I",
        help="trials (1-based) in --example (default: 1)",
    )
    p.add_argument(
        "--example-every", type=int, default=5, metavar="N", help="every N-th step in --example (default: 5)"
    )
    p.add_argument(
        "--example-controllers",
        nargs="+",
        metavar="NAME",
        help="controllers in --example (policy, policy-2, fdat, fdat-default, zero; default: all)",
    )
    p.add_argument("--torch-threads", type=int, default=1, help="torch threads while timing the policy (default: 1)")
    p.add_argument(
        "--task",
        choices=["trained", "v1"],
        default="trained",
        help="the task every controller runs: trained (the first policy's, each policy its own: the "
        "default) or v1 (task v1's defaults for all, each policy keeping only its observation and "
        "action modes: re-evaluates policies of an earlier task on the faithful one)",
    )
    return p


#: The configuration keys that make a policy's interface (what it sees and what it drives), kept by
#: ``--task v1``; every other key (strength, targets, scale, weights) takes task v1's default.
INTERFACE_KEYS = ("observation", "action")

#: How a policy file's ``algo`` is named in the table.
ALGO_NAMES = {"ppo": "PPO", "sb3-ppo": "SB3 PPO", "dagger-fdat": "DAgger on FDAT"}


def _controllers(ns: argparse.Namespace, steps: int) -> list[Controller]:
    task = {"max_steps": steps, "terminate_on_success": False}
    out: list[Controller] = []
    base: dict[str, Any] = {}
    model = "lumbar-spine"
    labels = list(ns.policy_label or [])
    for k, path in enumerate(ns.policy or []):
        policy = Policy.load(path)
        if policy.model_name != "lumbar-spine":
            raise ValueError(f"{path} was trained on {policy.model_name!r}; evaluate compares on the lumbar spine")
        kw = policy.env_kwargs(**task)
        if ns.task == "v1":
            kept = {key: policy.config[key] for key in INTERFACE_KEYS if key in policy.config}
            kw = {"model": kw["model"], "config": {**kept, **task}}
        if k == 0:  # FDAT runs on the first policy's task
            model = str(kw["model"])
            base = dict(policy.config) if ns.task == "trained" else {}
        where = Path(path)
        shown = f"{where.parent.name}/{where.name}" if where.parent.name else where.name
        algo = ALGO_NAMES.get(str(policy.data.get("algo")), str(policy.data.get("algo")))
        label = labels[k] if k < len(labels) else f"{algo} ({shown}, {policy.observation_mode}/{policy.action_mode})"
        name = "policy" if k == 0 else f"policy-{k + 1}"
        out.append(Controller(name, label, "policy", dict(kw["config"]), str(kw["model"]), policy, str(path)))
    fdat_task = {k: v for k, v in base.items() if k not in ("force_scale", "fdat", "action", "observation")}
    fdat_task.update(task)
    if ns.fdat:
        fd = {
            "tau": ns.fdat_tau,
            "approach_time": ns.fdat_approach_time,
            "w_u": ns.fdat_w_u,
            "w_d": ns.fdat_w_d,
            "w_r": ns.fdat_w_r,
        }
        cfg = {**fdat_task, "force_scale": ns.force_scale, "fdat": fd}
        parts = [f"tau {ns.fdat_tau:g}", f"approach {ns.fdat_approach_time:g} s"] + [
            f"{k} {v:g}" for k, v in fd.items() if k not in ("tau", "approach_time") and v is not None
        ]
        label = f"FDAT (force scale {ns.force_scale:.3g}, {', '.join(parts)})"
        out.append(Controller("fdat", label, "fdat", cfg, model, source="server FDAT"))
    if ns.fdat_default:
        cfg = {**fdat_task, **FDAT_DEFAULT}
        out.append(
            Controller(
                "fdat-default",
                "FDAT (defaults: reward weights, force scale 1)",
                "fdat",
                cfg,
                model,
                source="server FDAT",
            )
        )
    if ns.zero:
        cfg = {**fdat_task, "force_scale": float(base.get("force_scale", 1.0))}
        out.append(Controller("zero", "zero excitation (passive spine)", "zero", cfg, model, source="constant 0"))
    return out


def run_cli(ns: argparse.Namespace) -> int:
    """``artisynth-rl evaluate``."""

    def fail(msg: str) -> int:
        print(f"artisynth-rl evaluate: error: {msg}", file=sys.stderr)
        return 2

    if not (ns.policy or ns.fdat or ns.fdat_default or ns.zero):
        return fail("give --policy, --fdat or both")
    if ns.trials < 1 or ns.steps < 1 or ns.state_every < 0:
        return fail("--trials and --steps must be at least 1, --state-every at least 0")
    try:
        controllers = _controllers(ns, ns.steps)
    except (OSError, ValueError) as e:
        return fail(str(e))
    out_dir = Path(ns.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    command = command_line()
    with ExitStack() as stack:
        urls = list(ns.server_url)
        if not urls:
            server = stack.enter_context(launch_server())
            urls = [server.url]
            _log(f"started a server at {server.url}")
        for c in controllers:
            if c.policy is not None and not c.policy.check_model(urls[0], ns.token):
                _log(f"warning: the server's {c.model} model differs from the one {c.source} was trained on (hash)")
        _log(
            f"evaluating {', '.join(c.name for c in controllers)}: {ns.trials} trials x {ns.steps} samples, "
            f"seeds {ns.seed}..{ns.seed + ns.trials - 1}"
        )
        ev = evaluate(
            controllers,
            urls,
            trials=ns.trials,
            steps=ns.steps,
            seed=ns.seed,
            state_every=ns.state_every,
            out_dir=out_dir,
            token=ns.token,
            torch_threads=ns.torch_threads,
            settings={"machine": {"load_average_start": [round(x, 2) for x in os.getloadavg()]}},
        )
    paths = write_results(ev, out_dir, command)
    if ns.example and ev.trials_file is not None:
        paths["example"] = write_example(
            ev.trials_file,
            Path(ns.example),
            [i - 1 for i in ns.example_trials],
            ns.example_every,
            ns.example_controllers,
        )
    if ev.trials_file is not None:
        paths["trials"] = ev.trials_file
    print(markdown_table(ev))
    for name, p in paths.items():
        print(f"{name}: {p} ({p.stat().st_size / 1024:.0f} KiB)")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m artisynth_rl.evaluate [OPTIONS]``: the same as ``artisynth-rl evaluate [OPTIONS]``."""
    parser = argparse.ArgumentParser(prog="artisynth-rl")
    add_parser(parser.add_subparsers(dest="command", required=True))
    ns = parser.parse_args(["evaluate", *(sys.argv[1:] if argv is None else argv)])
    return run_cli(ns)
