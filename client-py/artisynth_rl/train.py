"""``artisynth-rl train``: the project's PPO (:mod:`artisynth_rl.ppo`) or stable-baselines3's
(:mod:`artisynth_rl.train_sb3`, ``--algo sb3``), then the held-out evaluation.

The command line is built from :class:`artisynth_rl.ppo.Args`: one option per field, each
field's docstring its ``--help`` text. ``python -m artisynth_rl.train ...`` is ``artisynth-rl
train ...``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .policy import load_policy_file
from .ppo import ENVS, PRESETS, Args, evaluate_run, field_docs, resolve_args, train_ppo
from .train_sb3 import train_sb3

__all__ = ["DESCRIPTION", "EPILOG", "add_parser", "main", "run_cli", "train", "train_arguments"]

DESCRIPTION = """\
Train a policy on an ArtiSynth-RL environment with the project's PPO (the paper's stabilizing
trick on by default) or stable-baselines3's PPO (--algo sb3).

Without --server-url a local server is started (target/release/artisynth-server, or
$ARTISYNTH_SERVER_BIN). Defaults are the paper's hyper-parameters (the spine preset); for
Point2Point-v0 the point2point preset applies unless --preset says otherwise, and options given
here override the preset.

The run directory gets progress.csv (one row per update), tb/ (TensorBoard), checkpoints/ (every
--checkpoint-every updates and last.pt, each resumable with --resume) and policy.pt (the policy
file evaluation and the viewer read).
"""

EPILOG = """\
examples:
  artisynth-rl train --env LumbarSpine-v1 --total-timesteps 2000000 --eval-episodes 20
  artisynth-rl train --env LumbarSpine-v1 --observation full --action groups
  artisynth-rl train --env LumbarSpine-v1 --no-trick            # standard clipped PPO
  artisynth-rl train --env Point2Point-v0 --algo sb3
  artisynth-rl train --env LumbarSpine-v1 --server-url http://a:8080 --server-url http://b:8080
  artisynth-rl train --resume runs/RUN/checkpoints/last.pt --total-timesteps 4000000
"""


def train(args: Args) -> Path:
    """Train with PPO (or stable-baselines3's with ``--algo sb3``), evaluate if asked; returns the policy's path."""
    policy_path = train_sb3(args) if args.algo == "sb3" else train_ppo(args)
    evaluate_run(args, policy_path)
    return policy_path


def _fmt(value: Any) -> str:
    if isinstance(value, list):
        return " ".join(str(v) for v in value) or "none"
    if value == "":
        return "none"
    return str(value)


def train_arguments(parser: argparse.ArgumentParser) -> None:
    """Add one option per :class:`~artisynth_rl.ppo.Args` field (defaults suppressed: see :func:`resolve_args`)."""
    docs = field_docs(Args)
    hints = typing.get_type_hints(Args)
    p2p = PRESETS["point2point"]
    groups = {
        "env_id": parser.add_argument_group("experiment"),
        "num_envs": parser.add_argument_group("environment"),
        "learning_rate": parser.add_argument_group("algorithm"),
        "checkpoint_every": parser.add_argument_group("logging, checkpoints, evaluation"),
    }
    group: Any = parser
    for f in dataclasses.fields(Args):
        group = groups.get(f.name, group)
        default: Any = f.default
        if f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        note = f"default: {_fmt(default)}"
        if f.name in p2p and f.name != "env_id":
            note += f"; point2point preset: {_fmt(p2p[f.name])}"
        help_text = f"{docs.get(f.name, '')} ({note})".replace("%", "%%")
        flags = ["--" + f.name.replace("_", "-")]
        if f.name == "env_id":
            flags = ["--env", "--env-id"]
        hint = hints[f.name]
        kwargs: dict[str, Any] = {"dest": f.name, "default": argparse.SUPPRESS, "help": help_text}
        if hint is bool:
            group.add_argument(*flags, action=argparse.BooleanOptionalAction, **kwargs)
            if f.name == "trick":
                group.add_argument(
                    "--standard-clip",
                    dest="trick",
                    action="store_false",
                    default=argparse.SUPPRESS,
                    help="standard clipped PPO (the same as --no-trick)",
                )
        elif hint == list[str]:
            group.add_argument(*flags, action="append", metavar="URL", **kwargs)
        elif hint == list[int]:
            group.add_argument(*flags, nargs="+", type=int, metavar="N", **kwargs)
        elif f.name == "env_id":
            group.add_argument(*flags, choices=list(ENVS), metavar="ENV", **kwargs)
        elif f.name in ("algo", "observation", "action", "preset"):
            choices = {
                "algo": ["ppo", "sb3"],
                "observation": ["paper", "full"],
                "action": ["muscles", "groups", "spans"],
                "preset": ["auto", *PRESETS],
            }[f.name]
            group.add_argument(*flags, choices=choices, **kwargs)
        else:
            group.add_argument(*flags, type=hint, metavar=f.name.upper(), **kwargs)


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``train`` to the ``artisynth-rl`` subparsers."""
    p: argparse.ArgumentParser = sub.add_parser(
        "train",
        help="train a policy (PPO with the paper's stabilizing trick, or stable-baselines3's PPO)",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    train_arguments(p)
    return p


def run_cli(ns: argparse.Namespace) -> int:
    """``artisynth-rl train``."""
    given = {k: v for k, v in vars(ns).items() if k not in ("command", "func")}
    if given.get("env_id"):
        given["env_id"] = str(given["env_id"]).removeprefix("artisynth_rl/")
    if given.get("resume"):
        saved = dict(load_policy_file(given["resume"]).get("args") or {})
        saved.pop("resume", None)
        given = {**saved, **given}
    try:
        args = resolve_args(given)
    except (ValueError, TypeError) as e:
        print(f"artisynth-rl train: error: {e}", file=sys.stderr)
        return 2
    train(args)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m artisynth_rl.train [OPTIONS]``: the same as ``artisynth-rl train [OPTIONS]``."""
    parser = argparse.ArgumentParser(prog="artisynth-rl")
    add_parser(parser.add_subparsers(dest="command", required=True))
    return run_cli(parser.parse_args(["train", *(sys.argv[1:] if argv is None else argv)]))


if __name__ == "__main__":  # pragma: no cover
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
