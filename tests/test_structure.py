"""The package's import structure: no circle, no private name across modules, one loop, one experiment.

Every import counts, the lazy ones inside functions too: a circle through a lazy import is still a
circle a reader has to hold in their head.
"""

from __future__ import annotations

import ast
from pathlib import Path

import asvctl

ROOT = Path(asvctl.__file__).parent


def _modules() -> dict[str, Path]:
    out = {}
    for p in ROOT.rglob("*.py"):
        parts = list(p.relative_to(ROOT.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


def _imports(mods: dict[str, Path]) -> tuple[dict[str, set[str]], list[tuple[str, str, str]]]:
    """Module -> the asvctl modules it imports; and every ``from X import _name`` across modules."""
    graph: dict[str, set[str]] = {m: set() for m in mods}
    private = []
    for m, path in mods.items():
        is_pkg = path.name == "__init__.py"
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = m.split(".") if is_pkg else m.split(".")[:-1]
                    base = base[:len(base) - (node.level - 1)]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                if not target.startswith("asvctl"):
                    continue
                for alias in node.names:
                    full = f"{target}.{alias.name}"
                    dst = full if full in mods else target
                    if dst in mods and dst != m:
                        graph[m].add(dst)
                    if (alias.name.startswith("_") and not alias.name.startswith("__") and dst == target
                            and target != m):
                        private.append((m, target, alias.name))
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name in mods and alias.name != m:
                        graph[m].add(alias.name)
    return graph, private


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_circle():
    """The checker itself: a circle through three modules is found, a chain is not."""
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_no_import_circle_and_no_private_name_crosses_a_module():
    graph, private = _imports(_modules())
    assert _cycles(graph) == []
    assert private == []


#: lower layers never import higher ones (lazy imports included)
LAYERS = [
    {"asvctl.errors", "asvctl.checks", "asvctl.fileio", "asvctl.registry", "asvctl.stats", "asvctl.interrupts",
     "asvctl.compiled"},
    {"asvctl.model", "asvctl.disturbances", "asvctl.trajectories", "asvctl.observation", "asvctl.logs",
     "asvctl.randomize", "asvctl.policyfile"},
    {"asvctl.sim", "asvctl.estimators", "asvctl.metrics", "asvctl.ingest", "asvctl.messages"},
    {"asvctl.loop", "asvctl.folders"},
    {"asvctl.experiment"},
    {"asvctl.rl.env", "asvctl.rl.reward", "asvctl.rl.export"},
    {"asvctl.rl.train", "asvctl.evaluate", "asvctl.identify", "asvctl.report", "asvctl.live"},
    {"asvctl.sweep", "asvctl.tune"},
    {"asvctl.cli", "asvctl.__main__"},
]


def test_the_middle_layer_imports_downwards_only():
    graph, _ = _imports(_modules())
    layer = {m: k for k, members in enumerate(LAYERS) for m in members}
    upward = [(m, dst) for m, dsts in graph.items() if m in layer for dst in dsts
              if dst in layer and layer[dst] > layer[m]]
    assert upward == []


def test_one_loop_steps_the_plant_for_every_controller():
    """Only the loop (and the simulator's own helpers) step a Simulator: the env and run_tracking share it."""
    steppers = []
    for m, path in _modules().items():
        text = path.read_text()
        if "Simulator(" in text and m not in ("asvctl.sim", "asvctl.loop", "asvctl.identify"):
            steppers.append(m)
    assert steppers == []
    from asvctl.loop import Loop
    from asvctl.rl.env import TrackingEnv

    env = TrackingEnv(scenario="calm")
    env.reset(seed=0)
    assert isinstance(env.loop, Loop)
