"""The package's import graph has no circles (module-level and function-level imports alike)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "pursuit"


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + [base])
                    base = base.rstrip(".")
                targets = [base] + [f"{base}.{a.name}" for a in node.names]
            for target in targets:
                if target in modules and target != name:
                    graph[name].add(target)
    return graph


def test_no_import_circles():
    graph = import_graph()
    assert "pursuit.env.pursuit_env" in graph and graph["pursuit.env.pursuit_env"]  # the walk saw imports
    circles, state = [], {}

    def visit(node, stack):
        state[node] = "open"
        for nxt in sorted(graph[node]):
            # a package's __init__ re-exporting its own modules is not a circle of the layers
            if nxt == node.rpartition(".")[0] or node == nxt.rpartition(".")[0]:
                continue
            if state.get(nxt) == "open":
                circles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = "done"

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    assert not circles, "import circles: " + "; ".join(" -> ".join(c) for c in circles)


# The pipeline, bottom to top: a module may import its own layer and the layers below it, never one
# above. Root modules (errors, the front door, argument and device helpers, extras) import nothing
# of the pipeline; the `pursuit.config` package is the Hydra schema over the env's config, its
# range checks and the named choices.
LAYERS = {
    "pursuit": 0, "pursuit.errors": 0, "pursuit.front_door": 0, "pursuit.cli_args": 0,
    "pursuit.devices": 0, "pursuit.extras": 0,
    "pursuit.world": 1,
    "pursuit.env": 2, "pursuit.transforms": 2, "pursuit.baselines": 2,
    "pursuit.config": 3, "pursuit.config_checks": 3, "pursuit.choices": 3,  # the latter two: re-exports
    "pursuit.training": 4,
    "pursuit.evaluation": 5,  # loads checkpoints through pursuit.training
    "pursuit.reporting": 6,
    "pursuit.integrations": 6,  # the game for other libraries, over the evaluation's env stack
}  # fmt: skip
# One module per command, named after it; nothing imports a command module.
COMMANDS = {
    "pursuit-map": "pursuit.world.map", "pursuit-train": "pursuit.training.train",
    "pursuit-export": "pursuit.training.export", "pursuit-release": "pursuit.training.release",
    "pursuit-eval": "pursuit.evaluation.eval",
    "pursuit-report": "pursuit.reporting.report", "pursuit-render": "pursuit.reporting.render",
    "pursuit-sweep": "pursuit.reporting.sweep",
}  # fmt: skip


def layer_of(module: str) -> int:
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        if ".".join(parts[:n]) in LAYERS:
            return LAYERS[".".join(parts[:n])]
    raise AssertionError(f"{module} is in no layer of LAYERS")


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    return sorted(f"{m} -> {t}" for m, targets in graph.items() for t in targets
                  if layer_of(t) > layer_of(m) and t != m.rpartition(".")[0])


def test_every_module_has_a_layer_and_imports_only_down_the_pipeline():
    upward = upward_imports(import_graph())
    assert not upward, "imports up the pipeline: " + "; ".join(upward)


def test_no_module_imports_a_command_module_and_the_scripts_name_them():
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11

    graph = import_graph()
    importers = [f"{m} -> {t}" for m, targets in graph.items() for t in targets if t in COMMANDS.values()]
    assert not importers, "command modules imported: " + "; ".join(importers)
    scripts = tomllib.loads((PACKAGE.parent / "pyproject.toml").read_text())["project"]["scripts"]
    assert {k: v.split(":")[0] for k, v in scripts.items()} == COMMANDS


def test_the_layer_check_can_fail():
    """The check sees an upward import when there is one (hand-made graphs)."""
    assert upward_imports({"pursuit.world.planner": {"pursuit.env.game"}}) == [
        "pursuit.world.planner -> pursuit.env.game"]
    assert upward_imports({"pursuit.training.train": {"pursuit.evaluation.metrics"}})
    down = {"pursuit.reporting.video": {"pursuit.evaluation.evaluate", "pursuit.world.maps"}}
    assert not upward_imports(down)
