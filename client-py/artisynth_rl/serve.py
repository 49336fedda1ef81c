"""``artisynth-rl serve [server options]``: run the server binary in the foreground.

The binary is the one :func:`artisynth_rl.find_server_binary` finds (the installed wheel's, or
``$ARTISYNTH_SERVER_BIN``, or a checkout's ``target/release``). Every argument after ``serve``
goes to the server unchanged (``artisynth-rl serve --help`` prints the server's options; e.g.
``artisynth-rl serve --bind 0.0.0.0:8080 --token SECRET``). On POSIX the server replaces this
process, so signals (Ctrl-C, ``SIGTERM``) and the exit status are the server's own.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from typing import Any

from .server import find_server_binary

__all__ = ["add_parser", "run_cli"]


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add the ``serve`` subcommand to ``sub`` (its arguments are the server's)."""
    p: argparse.ArgumentParser = sub.add_parser(
        "serve",
        help="run the artisynth-server binary (its options follow: serve --help)",
        description="Run the artisynth-server binary; every argument goes to it.",
        add_help=False,
        prefix_chars="\0",  # nothing here is an option of ours: all of it is the server's
    )
    p.add_argument("server_args", nargs=argparse.REMAINDER, help="the server's options")
    return p


def run_cli(ns: argparse.Namespace) -> int:
    """Run the server with ``ns.server_args``; returns its exit status (where it does not replace us)."""
    try:
        exe = str(find_server_binary())
    except FileNotFoundError as e:
        print(f"artisynth-rl serve: {e}", file=sys.stderr)
        return 2
    argv = [exe, *ns.server_args]
    sys.stdout.flush()
    sys.stderr.flush()
    if os.name == "posix":
        os.execv(exe, argv)  # does not return
    try:
        return subprocess.call(argv)
    except KeyboardInterrupt:
        return 130
