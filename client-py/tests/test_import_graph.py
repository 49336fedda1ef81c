"""The package's import graph: layered, without cycles, ``cli`` on top, torch only where it must be.

The graph is read from the source (``ast``), so it holds every intra-package import wherever it
stands: at module level, under ``if TYPE_CHECKING:``, inside a function. A function-level import
of a module of the package is allowed only where the brief of that module documents it (the
optional heavy dependency it brings), and is listed in :data:`LAZY`.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import artisynth_rl

PACKAGE = Path(artisynth_rl.__file__).parent

#: Function-level imports of the package's own modules: (importer, imported) -> why.
LAZY = {
    # The plain client imports without stable-baselines3; ArtiSynthVecEnv is loaded on first use.
    ("artisynth_rl", "artisynth_rl.sb3"): "stable-baselines3 is optional",
    # A Policy needs torch; the policy file's metadata, RunningMeanStd and the model hash do not.
    ("artisynth_rl.policy", "artisynth_rl.agent"): "torch is optional for artisynth_rl.policy",
    # SB3's adapter (stable-baselines3) is needed by --algo sb3 alone.
    ("artisynth_rl.train_sb3", "artisynth_rl.sb3"): "stable-baselines3 is optional for artisynth-rl",
}

#: Modules that must import without torch: the plain client, the policy file, FDAT-only evaluation.
TORCH_FREE = (
    "artisynth_rl",
    "artisynth_rl.envs",
    "artisynth_rl.vector",
    "artisynth_rl.policy",
    "artisynth_rl.rundir",
    "artisynth_rl.evaluate",
    "artisynth_rl.evaluate.metrics",
    "artisynth_rl.evaluate.trials",
    "artisynth_rl.evaluate.cli",
)


def module_name(path: Path) -> str:
    parts = ["artisynth_rl", *path.relative_to(PACKAGE).with_suffix("").parts]
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def resolve(importer: str, is_package: bool, node: ast.ImportFrom | ast.Import, known: set[str]) -> list[str]:
    """The package's modules that ``node`` (in module ``importer``) imports."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name in known]
    if node.level:
        base = importer.split(".") if is_package else importer.split(".")[:-1]
        base = base[: len(base) - (node.level - 1)]
        target = ".".join([*base, *([node.module] if node.module else [])])
    else:
        target = node.module or ""
    if target not in known:
        return []
    out = []
    for a in node.names:
        sub = f"{target}.{a.name}"
        out.append(sub if sub in known else target)
    return out


def graph() -> tuple[dict[str, set[str]], set[tuple[str, str]]]:
    """Edges importer -> imported, and the edges made by imports inside functions."""
    mods = modules()
    known = set(mods)
    edges: dict[str, set[str]] = {m: set() for m in mods}
    lazy: set[tuple[str, str]] = set()
    for name, path in mods.items():
        tree = ast.parse(path.read_text(), str(path))
        in_function: set[int] = set()
        for fn in ast.walk(tree):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                in_function.update(id(n) for n in ast.walk(fn) if n is not fn)
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                for target in resolve(name, path.name == "__init__.py", node, known):
                    if target != name:
                        edges[name].add(target)
                        if id(node) in in_function:
                            lazy.add((name, target))
    return edges, lazy


def find_cycle(edges: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(edges[m]):
            if state.get(n) == 1:
                return [*stack[stack.index(n) :], n]
            if n not in state:
                found = visit(n)
                if found:
                    return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(edges):
        if m not in state:
            found = visit(m)
            if found:
                return found
    return None


def test_the_resolver_sees_relative_and_package_imports() -> None:
    edges, _ = graph()
    assert "artisynth_rl.agent" in edges["artisynth_rl.ppo"]
    assert "artisynth_rl.evaluate" in edges["artisynth_rl.cli"]  # from . import evaluate
    assert "artisynth_rl" in edges["artisynth_rl.cli"]  # from . import __version__
    assert "artisynth_rl.evaluate.metrics" in edges["artisynth_rl.evaluate.trials"]
    assert "artisynth_rl.envs" in edges["artisynth_rl.evaluate.trials"]  # from ..envs import
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_the_import_graph_has_no_cycle() -> None:
    edges, _ = graph()
    assert find_cycle(edges) is None, f"import cycle: {' -> '.join(find_cycle(edges) or [])}"


def test_cli_is_on_top() -> None:
    edges, _ = graph()
    importers = sorted(m for m, targets in edges.items() if "artisynth_rl.cli" in targets)
    assert importers == [], importers
    # It reaches every command's module.
    reach: set[str] = set()
    todo = ["artisynth_rl.cli"]
    while todo:
        for n in edges[todo.pop()]:
            if n not in reach:
                reach.add(n)
                todo.append(n)
    for m in ("artisynth_rl.train", "artisynth_rl.ppo", "artisynth_rl.train_sb3", "artisynth_rl.imitate"):
        assert m in reach, m
    assert "artisynth_rl.evaluate.cli" in reach


def test_the_training_modules_are_layered() -> None:
    """agent, rundir and the policy file below ppo; ppo below train_sb3 and train; nothing back up."""
    edges, _ = graph()
    assert edges["artisynth_rl.agent"] == set()
    assert "artisynth_rl.ppo" not in edges["artisynth_rl.policy"] | edges["artisynth_rl.rundir"]
    assert "artisynth_rl.ppo" in edges["artisynth_rl.train_sb3"]
    assert {"artisynth_rl.ppo", "artisynth_rl.train_sb3"} <= edges["artisynth_rl.train"]
    for low in ("artisynth_rl.evaluate", "artisynth_rl.policy", "artisynth_rl.agent", "artisynth_rl.rundir"):
        for high in ("artisynth_rl.ppo", "artisynth_rl.train", "artisynth_rl.train_sb3", "artisynth_rl.imitate"):
            assert high not in edges[low], (low, high)


def test_only_documented_imports_hide_in_functions() -> None:
    _, lazy = graph()
    assert lazy <= set(LAZY), sorted(lazy - set(LAZY))


def test_the_plain_client_and_evaluation_import_without_torch() -> None:
    code = (
        "import sys, importlib\n"
        "sys.modules['torch'] = None\n"  # import torch -> ImportError
        f"for m in {TORCH_FREE!r}: importlib.import_module(m)\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
        "print('ok')\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]
