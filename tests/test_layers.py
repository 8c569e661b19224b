"""The package's layers (``bayesarm/__init__``'s docstring) hold: a module imports only from its
own layer and the layers before it, deferred imports included (an AST walk, no import)."""

import ast
import pathlib

SRC = pathlib.Path(__file__).resolve().parents[1] / "src"
#: The layers, first to last: the top-level modules, then the folders.
ORDER = [
    "errors",
    "files",
    "compilation",
    "_arviz",
    "arms",
    "measurements",
    "model",
    "inference",
    "analysis",
    "datasets",
    "workflows",
    "validation",
    "plots",
    "report",
    "cli",
]


def _layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in ORDER else None


def _imported(tree) -> list[str]:
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append(node.module)
            if node.module == "bayesarm":  # from bayesarm import validation
                out += [f"bayesarm.{a.name}" for a in node.names]
    return out


def test_every_module_belongs_to_a_layer():
    top = {p.stem for p in (SRC / "bayesarm").glob("*.py")} - {"__init__"}
    folders = {p.name for p in (SRC / "bayesarm").iterdir() if (p / "__init__.py").exists()}
    assert top | folders == set(ORDER)


def test_imports_flow_from_earlier_layers():
    upward = []
    for path in (SRC / "bayesarm").rglob("*.py"):
        module = ".".join(path.relative_to(SRC).with_suffix("").parts)
        own = _layer(module)
        if own is None:
            continue
        for name in _imported(ast.parse(path.read_text())):
            other = _layer(name) if name.startswith("bayesarm.") else None
            if other is not None and ORDER.index(other) > ORDER.index(own):
                upward.append(f"{module} imports {name}")
    assert not upward, upward
