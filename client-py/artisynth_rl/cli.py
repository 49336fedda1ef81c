"""The ``artisynth-rl`` command line.

Subcommands register themselves in :data:`COMMANDS` (name -> (build parser, run)); ``train`` is
here, built from :class:`artisynth_rl.ppo.Args` (each field's docstring is its ``--help`` text).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import typing
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["COMMANDS", "build_parser", "main", "train_arguments"]

TRAIN_DESCRIPTION = """\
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

TRAIN_EPILOG = """\
examples:
  artisynth-rl train --env LumbarSpine-v0 --total-timesteps 2000000 --eval-episodes 20
  artisynth-rl train --env LumbarSpine-v0 --observation full --action groups
  artisynth-rl train --env LumbarSpine-v0 --no-trick            # standard clipped PPO
  artisynth-rl train --env Point2Point-v0 --algo sb3
  artisynth-rl train --env LumbarSpine-v0 --server-url http://a:8080 --server-url http://b:8080
  artisynth-rl train --resume runs/RUN/checkpoints/last.pt --total-timesteps 4000000
"""


def _fmt(value: Any) -> str:
    if isinstance(value, list):
        return " ".join(str(v) for v in value) or "none"
    if value == "":
        return "none"
    return str(value)


def train_arguments(parser: argparse.ArgumentParser) -> None:
    """Add one option per :class:`~artisynth_rl.ppo.Args` field (defaults suppressed: see :func:`resolve_args`)."""
    from .ppo import PRESETS, Args, field_docs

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
            envs = ["LumbarSpine-v1", "LumbarSpine-v0", "Point2Point-v0"]
            group.add_argument(*flags, choices=envs, metavar="ENV", **kwargs)
        elif f.name in ("algo", "observation", "action", "preset"):
            choices = {
                "algo": ["ppo", "sb3"],
                "observation": ["paper", "full"],
                "action": ["muscles", "groups"],
                "preset": ["auto", *PRESETS],
            }[f.name]
            group.add_argument(*flags, choices=choices, **kwargs)
        else:
            group.add_argument(*flags, type=hint, metavar=f.name.upper(), **kwargs)


def run_train(ns: argparse.Namespace) -> int:
    """``artisynth-rl train``."""
    from .ppo import resolve_args, train

    given = {k: v for k, v in vars(ns).items() if k not in ("command", "func")}
    if given.get("env_id"):
        given["env_id"] = str(given["env_id"]).removeprefix("artisynth_rl/")
    if given.get("resume"):
        from .policy import load_policy_file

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


def _build_train(sub: Any) -> argparse.ArgumentParser:
    p: argparse.ArgumentParser = sub.add_parser(
        "train",
        help="train a policy (PPO with the paper's stabilizing trick, or stable-baselines3's PPO)",
        description=TRAIN_DESCRIPTION,
        epilog=TRAIN_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    train_arguments(p)
    return p


def _build_evaluate(sub: Any) -> argparse.ArgumentParser:
    from .evaluate import add_parser

    return add_parser(sub)


def _build_imitate(sub: Any) -> argparse.ArgumentParser:
    from .imitate import add_parser

    return add_parser(sub)


def run_imitate(ns: argparse.Namespace) -> int:
    """``artisynth-rl imitate`` (:mod:`artisynth_rl.imitate`)."""
    from .imitate import run_cli

    return run_cli(ns)


def run_evaluate(ns: argparse.Namespace) -> int:
    """``artisynth-rl evaluate`` (:mod:`artisynth_rl.evaluate`)."""
    from .evaluate import run_cli

    return run_cli(ns)


#: Subcommands: name -> (add its parser to the subparsers, run it). ``evaluate`` and ``imitate`` go here too.
COMMANDS: dict[str, tuple[Callable[[Any], argparse.ArgumentParser], Callable[[argparse.Namespace], int]]] = {
    "train": (_build_train, run_train),
    "evaluate": (_build_evaluate, run_evaluate),
    "imitate": (_build_imitate, run_imitate),
}


def build_parser() -> argparse.ArgumentParser:
    """The ``artisynth-rl`` parser with every subcommand of :data:`COMMANDS`."""
    from . import __version__

    parser = argparse.ArgumentParser(prog="artisynth-rl", description="ArtiSynth-RL: training and tools.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (build, run) in COMMANDS.items():
        build(sub).set_defaults(func=run, command=name)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``artisynth-rl`` console script."""
    ns = build_parser().parse_args(argv)
    func: Callable[[argparse.Namespace], int] = ns.func
    return func(ns)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
