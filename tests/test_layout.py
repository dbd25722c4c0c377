"""The package's layers: data flows one way, params -> dynamics -> simulate -> (render | vision)
-> fit / sweep, the command line above them all, and no module imports back up or in a circle.
Read from the sources (the import statements that run; those for annotations alone do not),
without importing anything."""

import ast
import pathlib

GYROFIT = pathlib.Path(__file__).resolve().parent.parent / "gyrofit"

# Each part of the package, and the parts below it that it may import.
NAMES = {"_errors", "quantities", "_constants"}  # plain Python: names, units, errors
BELOW = {
    "_errors": set(),
    "quantities": {"_errors"},
    "_constants": {"_errors"},
    "_runtime": NAMES,
    "model": NAMES | {"_runtime"},
    "camera": NAMES | {"_runtime", "model"},
    "markers": NAMES | {"_runtime", "model"},
    "observations": NAMES | {"_runtime", "model", "camera", "markers"},
    "recording": NAMES | {"_runtime", "model", "camera", "markers"},
}
CORE = set(BELOW)
BELOW["render"] = CORE
BELOW["vision"] = CORE
BELOW["fit"] = CORE | {"vision"}
BELOW["sweep"] = NAMES | {"_runtime", "model"}
BELOW["cli"] = CORE | {"render", "vision", "fit", "sweep"}


def _runtime_nodes(tree: ast.AST):
    """Every node of ``tree`` but those under ``if TYPE_CHECKING:`` (imports for annotations
    alone, which never run)."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.If) and getattr(node.test, "id", None) == "TYPE_CHECKING":
            continue
        yield node
        yield from _runtime_nodes(node)


def _modules() -> dict[str, set[str]]:
    """Every module of the package (dotted) and the package modules it imports."""
    found = {}
    for path in GYROFIT.rglob("*.py"):
        parts = path.relative_to(GYROFIT.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        imported = set()
        for node in _runtime_nodes(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
                imported |= {target, *(f"{target}.{alias.name}" for alias in node.names)}
            elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("gyrofit"):
                imported.add(node.module)
            elif isinstance(node, ast.Import):
                imported |= {a.name for a in node.names if a.name.startswith("gyrofit")}
        found[name] = imported
    return {
        name: {m for m in imported if m in found and m != name} for name, imported in found.items()
    }


def _part(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "gyrofit"


def test_every_part_imports_only_what_lies_below_it():
    upward = []
    for module, imported in _modules().items():
        part = _part(module)
        if part in ("gyrofit", "__main__"):  # the package's lazy name table, and `python -m`
            continue
        for target in imported:
            other = _part(target)
            if other not in (part, "gyrofit") and other not in BELOW[part]:
                upward.append(f"{module} imports {target}")
    assert upward == []


def test_no_module_imports_another_in_a_circle():
    graph = _modules()
    circles, state = [], {}

    def visit(module, path):
        state[module] = "open"
        for target in sorted(graph[module]):
            if state.get(target) == "open":
                circles.append(path[path.index(target) :] + [target])
            elif target not in state:
                visit(target, [*path, target])
        state[module] = "done"

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    assert circles == []
